"""`ao.rtao`: the ray-traced AO reference, on the device, through the scene's BVH.

A(p) = (1/π)∫ V(p, ω)(n·ω) dω, cosine-distributed Owen-scrambled Sobol directions per pixel
(`weighting: uniform` for the unweighted hemisphere average). Samples are traced in batches,
so thousands per pixel neither exceed a GPU's kernel time limit nor hide progress; the
batches together use exactly the points of one pass. Also outputs the per-pixel standard
error of the estimate (`stderr`). `falloff: true` weighs each closest hit by GTAO's distance
falloff instead of the hard cut at `max_distance` (slower: closest hits, not any hit).
"""
from __future__ import annotations

import math
from typing import Literal, Optional

import numpy as np
from pydantic import Field, model_validator

from ..accel.upload import (bvh_buffers, face_normal_buffer, launch_traced,
                            view_to_world_rows)
from . import register
from ..core.context import RunContext
from ..core.params import ROLE_AO_RADIUS, ROLE_SEED, StageParams, param
from ..core.ports import Port
from ..core.stage import Stage
from ..core.work import per_pixel_work

# Ray origins move off the surface by ORIGIN_OFFSET times the largest magnitude that went
# into the position (see rtao.cl); shared with ao.rtao_embree. 2^-21 is 4-8 float32 ulps of
# that magnitude: since directions below the facet are reflected above it (docs/conventions.md), the offset
# only has to clear the rounding of p across the facet's plane, not the neighbourhood a
# below-plane ray would reach; far from the origin (1e6) it halves the offset's bias.
ORIGIN_OFFSET = 2.0 ** -21
RAYS_PER_LAUNCH = 1 << 23     # ~8 M rays a launch: well under a second on any GPU


class RTAOParams(StageParams):
    samples: int = Field(256, ge=1, le=1 << 20, description="rays per pixel")
    max_distance: float = param(float("inf"), role=ROLE_AO_RADIUS, gt=0,
                                description="occluder range, world units")
    weighting: Literal["cosine", "uniform"] = Field(
        "cosine", description="cosine: the cosine-weighted accessibility (1/π)∫V(n·ω)dω; "
        "uniform: the unweighted hemisphere average of V")
    falloff: bool = Field(False, description="weigh a hit at distance t by GTAO's falloff "
                          "(counts 1 - w(t) unoccluded) instead of the hard cut at "
                          "max_distance; needs closest hits, so slower")
    falloff_range: float = Field(0.615, gt=0, le=1, description="with falloff: the "
                                 "fraction of max_distance over which w fades to 0 (GTAO's)")
    batch: int = Field(0, ge=0, description="samples per launch; 0 chooses")
    seed: Optional[int] = param(None, role=ROLE_SEED, ge=0,
                                description="own seed of the sample points; default derives "
                                "from the run's")


    @model_validator(mode="after")
    def _falloff_needs_a_range(self):
        if self.falloff and not math.isfinite(self.max_distance):
            raise ValueError("falloff: true needs a finite max_distance (the falloff fades "
                             "to 0 there); give max_distance or the scene's ao_radius")
        return self

    def falloff_coefficients(self) -> tuple[float, float]:
        """(mul, add) of w(t) = clamp01(t mul + add); (0, 1) without falloff (unused)."""
        from ..reference.gtao import falloff_coefficients
        return falloff_coefficients(self.max_distance, self.falloff, self.falloff_range)


def batch_size(params: RTAOParams, pixels: int) -> int:
    if params.batch:
        return min(params.batch, params.samples)
    return max(1, min(params.samples, RAYS_PER_LAUNCH // max(pixels, 1)))


@register
class RTAO(Stage):
    name = "ao.rtao"
    doc = "ray-traced AO reference on the device (BVH in OpenCL)"
    inputs = {"position": Port("vec3", doc="view-space position, world units"),
              "normal": Port("vec3", doc="view-space unit shading normal"),
              "depth": Port("scalar", doc="-z of position; +inf at background")}
    outputs = {"ao": Port("scalar", doc="accessibility in [0, 1]; 1 at background"),
               "stderr": Port("scalar", doc="standard error of ao per pixel; 0 at background",
                              encoding="range")}
    Params = RTAOParams
    needs_scene = True
    schedule_knobs = ("local", "bvh")     # the BVH width: bvh.h or bvh4.h
    scratch_bytes_per_pixel = 36      # origin and world normal (float4 each), visible count

    # work (kernels/rtao.cl, "Work"): the origins pass (28 B in, 32 B out), every batch
    # re-reads origin and normal (32 B) and updates the count (8 B), the finish pass 16 B;
    # per ray one tap (its first BVH node, 64 B) and 40 FLOPs (the sample's direction and
    # frame, the ray's set-up). The traversal beyond the root is the scene's, not counted:
    # the bound is a lower bound.
    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        batches = -(-params.samples // batch_size(params, int(width) * int(height)))
        return per_pixel_work(width, height, streamed=28 + 32 + 40 * batches + 16,
                              taps=params.samples, tap_bytes=64, flops_per_tap=40,
                              note="BVH traversal beyond the root not counted")

    def run(self, ctx: RunContext, inputs, params: RTAOParams):
        view = ctx.require_view()
        w, h = view.width, view.height
        choice, _, bvh_bufs = bvh_buffers(ctx)
        face_n = face_normal_buffer(ctx)
        defines = {"COSINE": 1 if params.weighting == "cosine" else 0,
                   "FALLOFF": int(params.falloff),
                   "ORIGIN_OFFSET": float(ORIGIN_OFFSET), **choice.defines}
        org_k = ctx.device.kernel("rtao.cl", "rtao_origins", defines)
        acc = ctx.device.kernel("rtao.cl", "rtao_accumulate", defines)
        fin = ctx.device.kernel("rtao.cl", "rtao_finish", defines)
        pos = inputs["position"].device_buffer(ctx)
        nrm = inputs["normal"].device_buffer(ctx)
        dep = inputs["depth"].device_buffer(ctx)
        origin = ctx.alloc((h, w, 4))
        world_n = ctx.alloc((h, w, 4))
        visible = ctx.alloc((h, w))
        ao = ctx.alloc((h, w))
        err = ctx.alloc((h, w))
        ctx.events.append(ctx.device.cl.enqueue_fill_buffer(
            ctx.device.queue, visible.buf, np.float32(0), 0, visible.nbytes))
        import pyopencl.cltypes as cltypes     # here: listing stages needs no OpenCL

        rows = view_to_world_rows(ctx.scene.camera.view_matrix)
        camera = cltypes.make_float4(rows[0]["w"], rows[1]["w"], rows[2]["w"], 0.0)
        launch_traced(ctx, org_k, w, h, pos, nrm, dep, *bvh_bufs, origin.buf, world_n.buf,
                         np.int32(w), np.int32(h), *rows)
        seed = np.uint32(ctx.seed_for(params) & 0xFFFFFFFF)
        max_d = np.float32(params.max_distance if math.isfinite(params.max_distance)
                           else np.inf)
        step = batch_size(params, w * h)
        fall = tuple(np.float32(c) for c in params.falloff_coefficients())
        bar = None
        if ctx.progress and params.samples * w * h >= 1 << 26:
            from tqdm import tqdm
            bar = tqdm(total=params.samples, unit="spp", desc="ao.rtao", leave=False)
        try:
            for begin in range(0, params.samples, step):
                count = min(step, params.samples - begin)
                launch_traced(ctx, acc, w, h, origin.buf, world_n.buf, *bvh_bufs, face_n,
                              visible.buf, np.int32(w), np.int32(h), max_d, np.uint32(begin),
                              np.uint32(count), seed, camera, *fall)
                if bar is not None:
                    ctx.device.queue.finish()
                    bar.update(count)
        finally:
            if bar is not None:
                bar.close()
        ctx.launch_image(fin, w, h, dep, visible.buf, ao.buf, err.buf, np.int32(w),
                         np.int32(h), np.float32(params.samples))
        for scratch in (visible, origin, world_n):
            scratch.release()
        return {"ao": ao, "stderr": err}
