"""The scene's BVH, built once per scene and layout and uploaded once per device, shared by
every stage that traces rays (`ao.rtao`, `gbuffer.raycast`), in the width the stage's
schedule picks (`clao.core.schedule`: binary, kernels/bvh.h, or 4-wide, kernels/bvh4.h)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LayoutChoice:
    layout: str          # "binary" | "wide"

    @property
    def defines(self) -> dict:
        return {"BVH_WIDE": 1 if self.layout == "wide" else 0}


def scene_bvh(scene):
    from ..progress import task
    from .bvh import build_bvh
    with task(f"BVH build ({scene.triangle_count} triangles)"):
        return scene.cached("bvh", lambda: build_bvh(scene.triangles()))


def scene_wide_bvh(scene):
    """The 4-wide BVH, or None where the tree is too deep for bvh4.h's stack."""
    from .wide import build_wide_bvh

    def build():
        try:
            return build_wide_bvh(scene_bvh(scene))
        except ValueError:
            return None
    return scene.cached("bvh4", build)


def bvh_buffers(ctx):
    """(choice, tri_index, device buffers) of ctx.scene's BVH in the width the schedule
    says (`ctx.schedule.bvh`: binary or wide). The buffers go to the kernels' BVH_PARAMS and
    `choice.defines` to their build; `tri_index` maps slots to original triangle ids. Where
    the 4-wide tree would overflow bvh4.h's stack the binary one serves, and the schedule
    (recorded in report.json) says so.

    The upload is recorded as a transfer the first time a device needs it."""
    from dataclasses import replace
    scene = ctx.scene
    choice = LayoutChoice(ctx.schedule.bvh or "binary")
    bvh = None
    if choice.layout == "wide":
        bvh = scene_wide_bvh(scene)
        if bvh is None:
            choice = LayoutChoice("binary")
            ctx.schedule = replace(ctx.schedule, bvh="binary", why={
                **ctx.schedule.why, "bvh": "the 4-wide tree would overflow bvh4.h's stack"})
    if bvh is None:
        bvh = scene_bvh(scene)
    key = ("bvh_buffers", choice.layout, ctx.device.cl_device.int_ptr)

    def upload():
        ctx.device.check_memory(bvh.nbytes, f"the BVH of {scene.triangle_count} triangles")
        bufs = []
        for arr in bvh.device_arrays():
            buf, event = ctx.device.upload(np.ascontiguousarray(arr))
            ctx.record_transfer(event)
            bufs.append(buf)
        return bufs

    return choice, bvh.tri_index, scene.cached(key, upload)


def face_normal_buffer(ctx):
    """Device buffer float4[F]: each triangle's unit face normal, world space, computed in
    float64 from the scene's vertices (0 for degenerate triangles; one zero row if the
    scene has none), by original triangle id. Uploaded once per scene and device."""
    scene = ctx.scene
    key = ("face_normals", ctx.device.cl_device.int_ptr)

    def upload():
        out = np.zeros((max(scene.triangle_count, 1), 4), np.float32)
        if scene.objects and scene.triangle_count:
            tri = np.concatenate([o.vertices[o.faces] for o in scene.objects]).astype(np.float64)
            g = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            length = np.linalg.norm(g, axis=1, keepdims=True)
            ok = (length[:, 0] > 0) & np.isfinite(length[:, 0])
            out[ok, :3] = g[ok] / length[ok]
        buf, event = ctx.device.upload(out)
        ctx.record_transfer(event)
        return buf

    return scene.cached(key, upload)


def launch_traced(ctx, kernel, width: int, height: int, *args):
    """Launch a ray-tracing image kernel with the usual 16x8 work-groups, or fewer rows
    where the compiled kernel allows fewer work-items (CL_KERNEL_WORK_GROUP_SIZE: a GPU
    compiler may cap it for kernels with a large private BVH stack), so it never fails
    with an invalid work-group size."""
    from ..core.schedule import global_2d

    local = _local_shape(ctx.device, kernel, ctx.schedule.local)
    return ctx.launch(kernel, global_2d(width, height, local), local, *args)


_LOCAL_SHAPES: dict = {}      # (device, kernel) -> work-group shape; kernels live as long


def _local_shape(device, kernel, preferred):
    key = (device.cl_device.int_ptr, kernel.int_ptr)
    if key not in _LOCAL_SHAPES:
        cl = device.cl
        limit = int(kernel.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE,
                                               device.cl_device))
        _LOCAL_SHAPES[key] = fit_local_shape(preferred, limit)
    return _LOCAL_SHAPES[key]


def fit_local_shape(preferred, limit: int):
    """`preferred` (wx, wy), rows then columns halved until wx * wy <= limit."""
    wx, wy = preferred
    while wx * wy > limit and wy > 1:
        wy //= 2
    while wx * wy > limit and wx > 1:
        wx //= 2
    return wx, wy


def view_to_world_rows(view_matrix: np.ndarray):
    """Three float4 rows (rotation | translation) of the view → world transform."""
    inv = np.linalg.inv(np.asarray(view_matrix, np.float64))
    return tuple(_f4(inv[r]) for r in range(3))


def _f4(row):
    import pyopencl.cltypes as cltypes
    return cltypes.make_float4(*[float(x) for x in row[:4]])
