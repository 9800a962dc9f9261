"""The scene's BVH, built once per scene and layout and uploaded once per device, shared by
every stage that traces rays (`ao.rtao`, `gbuffer.raycast`), and the per-device choice of
layout (binary, kernels/bvh.h, or 4-wide, kernels/bvh4.h)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: SIMD width (native float vector width) from which the 4-wide BVH pays: its slab and
#: triangle tests are float4 operations inside one work-item.
WIDE_MIN_VECTOR_WIDTH = 4


@dataclass(frozen=True)
class LayoutChoice:
    layout: str          # "binary" | "wide"
    reason: str

    @property
    def defines(self) -> dict:
        return {"BVH_WIDE": 1 if self.layout == "wide" else 0}

    def report(self) -> dict:
        return {"bvh": self.layout, "bvh_reason": self.reason}


def auto_layout(cl_device) -> LayoutChoice:
    """The BVH layout for a device, from its reported properties (never its name).

    A device whose work-items have SIMD lanes of their own (CPUs: PoCL reports a native
    float vector width of 4-16) runs bvh4.h's float4 tests as one vector instruction per
    node, so the 4-wide tree wins (measured on PoCL: bench/bench_rtao.py). A device whose
    work-item is a scalar lane of a SIMT warp (GPUs report width 1) gains nothing from
    float4 and pays 128-byte node reads: the binary tree there, Aila & Laine's traversal.
    (Not yet measured on a GPU: bench_rtao.py prints both layouts for that.)"""
    width = int(getattr(cl_device, "native_vector_width_float", 1) or 1)
    if width >= WIDE_MIN_VECTOR_WIDTH:
        return LayoutChoice("wide", f"native float vector width {width} >= "
                            f"{WIDE_MIN_VECTOR_WIDTH}: float4 node tests are SIMD per work-item")
    return LayoutChoice("binary", f"native float vector width {width} < "
                        f"{WIDE_MIN_VECTOR_WIDTH}: scalar work-items, binary traversal")


def choose_layout(device, requested: str = "auto") -> LayoutChoice:
    if requested in ("binary", "wide"):
        return LayoutChoice(requested, "forced by the stage's bvh parameter")
    return auto_layout(device.cl_device)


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


def bvh_buffers(ctx, layout: str = "auto"):
    """(choice, tri_index, device buffers) of ctx.scene's BVH in the layout for ctx.device
    (`layout`: auto, binary or wide). The buffers go to the kernels' BVH_PARAMS and
    `choice.defines` to their build; `tri_index` maps slots to original triangle ids.

    The upload is recorded as a transfer the first time a device needs it."""
    scene = ctx.scene
    choice = choose_layout(ctx.device, layout)
    bvh = None
    if choice.layout == "wide":
        bvh = scene_wide_bvh(scene)
        if bvh is None:
            choice = LayoutChoice("binary", "the 4-wide tree would overflow bvh4.h's stack")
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
    from ..device import LOCAL_2D, global_2d

    local = _local_shape(ctx.device, kernel, LOCAL_2D)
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
