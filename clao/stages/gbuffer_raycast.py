"""`gbuffer.raycast`: the G-buffer by primary rays through the BVH on the device, matching
`gbuffer.embree` (positions, normals, mask), so a whole pipeline can stay on the GPU. With
`layers: 2` a second kernel (`raycast_layer2`) traces the second layer as gbuffer.embree
does."""
from __future__ import annotations


import numpy as np

from ..accel.upload import bvh_buffers, launch_traced, view_to_world_rows
from . import register
from ..core.context import RunContext
from ..core.stage import Stage
from ..core.work import per_pixel_work
from .gbuffer_embree import (LAYER2_PORTS, TRACED_GBUFFER_PORTS, LayerParams, motion_matrix,
                             scene_geometry)


def cl_float4(v) -> np.ndarray:
    """A float4 kernel argument from 4 numbers."""
    import pyopencl.cltypes as cltypes
    return cltypes.make_float4(*(float(x) for x in v))


def _f4(a: np.ndarray) -> np.ndarray:
    out = np.zeros((len(a), 4), np.float32)
    out[:, :3] = a
    return out


@register
class RaycastGBuffer(Stage):
    name = "gbuffer.raycast"
    doc = "G-buffer by primary rays through the BVH on the device"
    inputs = {}
    outputs = {**TRACED_GBUFFER_PORTS, **LAYER2_PORTS}
    needs_scene = True
    schedule_knobs = ("local", "bvh")     # the BVH width: bvh.h or bvh4.h

    class Params(LayerParams):
        """The second layer's switch (its BVH width is a schedule knob)."""

    # work (kernels/raycast.cl, "Work"): 44 B streamed (position, normal, albedo, depth,
    # mask written; with layers 2 also position2, normal2, depth2: 28 more); one primary
    # ray a pixel (two with layers 2): one tap each (its first BVH node, 64 B), 20 FLOPs of
    # ray set-up and 60 of shading the hit. Traversal beyond the root is not counted.
    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        # the five ports (44 B) and motion (8 B) written; the motion pass (motion.cl) reads
        # position and depth again (16 B); a second layer writes its three ports (28 B)
        rays = int(params.layers)
        return per_pixel_work(width, height, streamed=44 + 8 + 16 + 28 * (rays - 1),
                              taps=rays, tap_bytes=64, flops_per_pixel=80 * rays + 40,
                              note="BVH traversal beyond the root not counted; motion.cl's "
                                   "reprojection ~40 FLOPs")

    def run(self, ctx: RunContext, inputs, params):
        scene = ctx.scene
        view = ctx.require_view()
        w, h = view.width, view.height
        choice, _, bvh_bufs = bvh_buffers(ctx)
        vm = scene.camera.view_matrix
        key = ("raycast_shading", ctx.device.cl_device.int_ptr, vm.tobytes())

        def upload():
            geo = scene_geometry(scene)
            bufs = []
            for arr in (geo.normal0, geo.normal_du, geo.normal_dv, geo.face_normals_view,
                        geo.triangle_albedo):
                # by original triangle id (the kernel maps BVH slots to ids); no triangles:
                # the BVH holds one unhittable dummy, and the buffer one row
                buf, event = ctx.device.upload(_f4(arr) if len(arr) else
                                               np.zeros((1, 4), np.float32))
                ctx.record_transfer(event)
                bufs.append(buf)
            return bufs

        shading = scene.cached(key, upload)
        out = {"position": ctx.alloc((h, w, 3)), "normal": ctx.alloc((h, w, 3)),
               "albedo": ctx.alloc((h, w, 3)), "depth": ctx.alloc((h, w)),
               "mask": ctx.alloc((h, w))}
        k = ctx.device.kernel("raycast.cl", "raycast_gbuffer", choice.defines)
        launch_traced(ctx, k, w, h, *bvh_bufs, *shading,
                         *(out[n].buf for n in ("position", "normal", "albedo", "depth", "mask")),
                         *view.kernel_args(), *view_to_world_rows(vm),
                         np.float32(max(view.near, 0.0)),
                         np.float32(view.far if np.isfinite(view.far) else np.inf))
        if params.layers == 2:
            out.update({"position2": ctx.alloc((h, w, 3)), "normal2": ctx.alloc((h, w, 3)),
                        "depth2": ctx.alloc((h, w))})
            k2 = ctx.device.kernel("raycast.cl", "raycast_layer2", choice.defines)
            launch_traced(ctx, k2, w, h, *bvh_bufs, *shading[:4], out["depth"].buf,
                          *(out[n].buf for n in ("position2", "normal2", "depth2")),
                          *view.kernel_args(), *view_to_world_rows(vm),
                          np.float32(view.far if np.isfinite(view.far) else np.inf),
                          np.float32(params.layer_separation))
        out["motion"] = ctx.alloc((h, w, 2))
        m = motion_matrix(ctx)
        m = np.eye(4) if m is None else m           # the identity gives exactly 0
        rows = [np.array(r, np.float32) for r in m[:3]]
        km = ctx.device.kernel("motion.cl", "gbuffer_motion")
        ctx.launch_image(km, w, h, out["position"].buf, out["depth"].buf, out["motion"].buf,
                         *view.kernel_args(), *(cl_float4(r) for r in rows))
        return out
