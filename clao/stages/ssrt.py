"""`ao.ssrt`: screen-space ray-traced ambient occlusion (`kernels/ssrt.cl`).

Per pixel, `rays` cosine-distributed rays of length `radius` are marched in screen space
against the depth buffer: each texel stands for its tangent plane with `thickness` of solid
behind it (or, where a second depth layer `depth2` is connected, up to the surface behind it,
if that is nearer: a deep G-buffer's true thickness). The march is hierarchical over a
min-depth MIP chain (`march: hiz`; connect `filter.depth_mip` with `reduce: min` as `mip`,
else the node builds the chain itself, in its own device time), so that a ray's cost grows
with the log of its length in pixels; `march: linear` walks every texel the ray crosses
(steps of at most one pixel). Converged (many rays, `linear`, thickness = radius, one
layer) it is the screen-space reference: what an exact ray tracer sees of the depth buffer
under that thickness model (`clao.evidence.reference.screen_reference`).

Quality presets are rays per pixel: low 8, medium 16, high 32, ultra 64; `rays` overrides.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from ..core.context import RunContext
from ..core.image import Image
from ..core.params import ROLE_AO_RADIUS, ROLE_LENGTH, ROLE_SEED, StageParams, param
from ..core.ports import Port
from ..core.runner import run_stage_class
from ..core.stage import Stage
from ..core.work import per_pixel_work
from ..core.view import View
from ..reference.ssrt import HIZ_MAX_STEPS, default_max_steps
from . import register
from .depth_mip import build_depth_mip

KERNEL_FILE = "ssrt.cl"
PRESETS = {"low": 8, "medium": 16, "high": 32, "ultra": 64}
class SSRTParams(StageParams):
    quality: Literal["low", "medium", "high", "ultra"] = param(
        "medium", tune=list(PRESETS), description="rays per pixel: low 8, medium 16, "
        "high 32, ultra 64")
    rays: int | None = param(None, ge=1, le=4096, description="rays per pixel; overrides "
                             "the preset")
    radius: float = param(0.5, role=ROLE_AO_RADIUS, gt=0, allow_inf_nan=False,
                          description="ray length: occluders farther than this from p are "
                          "ignored, world units")
    thickness: float | None = param(None, role=ROLE_LENGTH, gt=0,
                                    description="solid assumed behind each depth texel, world "
                                    "units (a connected depth2 bounds it); default: radius")
    march: Literal["hiz", "linear"] = param(
        "hiz", tune=["hiz", "linear"], description="hiz: hierarchical over a min-depth MIP "
        "(cost ~ log of the ray's pixels); linear: every texel the ray crosses")
    max_level: int = param(5, ge=1, le=15, description="highest MIP level the hiz march "
                           "climbs to (the chain's own levels bound it)")
    max_steps: int | None = param(None, ge=1, le=1 << 16,
                                  description="march iterations per ray before it counts as "
                                  f"unoccluded; default {HIZ_MAX_STEPS} (hiz), W + H + 4 "
                                  "(linear)")
    seed: int | None = param(None, role=ROLE_SEED, ge=0,
                             description="own ray seed; default derives from the run's")

    def ray_count(self) -> int:
        return self.rays or PRESETS[self.quality]


@register
class SSRT(Stage):
    name = "ao.ssrt"
    doc = ("screen-space ray-traced AO: cosine rays marched against the depth buffer "
           "(Hi-Z), tangent-plane texels with a thickness or a second layer")
    inputs = {
        "position": Port("vec3", doc="view-space position, world units"),
        "normal": Port("vec3", doc="view-space unit normal"),
        "depth": Port("scalar", doc="-z of position; +inf at background"),
        "mip": Port("mip", optional=True, doc="min-depth MIP chain (filter.depth_mip, "
                    "reduce: min) for march: hiz; built by the node when absent"),
        "depth2": Port("scalar", optional=True, doc="second depth layer (+inf where none): "
                       "bounds each texel's thickness by the surface behind it"),
    }
    outputs = {"ao": Port("scalar", doc="accessibility in [0, 1]; 1 at background")}
    Params = SSRTParams
    # an open plane: every ray leaves above the plane, and the tangent-plane test never
    # blocks a ray above a texel's own plane; exact but for the float32 rounding of the
    # plane's depth at grazing rays
    open_plane_tolerance = 0.005

    @classmethod
    def scratch_bytes(cls, params: SSRTParams, width: int, height: int) -> int:
        # the texel planes (float4 a pixel), a chain the node builds itself (at most 4/3
        # of the depth) and the level table
        chain = (16 * width * height) // 3 + 4 if params.march == "hiz" else 0
        return 16 * width * height + chain + 64

    # work (kernels/ssrt.cl, "Work"): the planes pass (depth and its 4 neighbours read,
    # coherent; a float4 written: 20 B, 40 FLOPs) and the march's per-pixel inputs and
    # output (position, normal, depth, ao: 32 B; + 4 with depth2); per ray one tap (its
    # first step's texel plane, 16 B) and 60 FLOPs (direction, reflection, projection, one
    # step). The further steps depend on the depth buffer, not on the parameters, and are
    # not counted: the bound is a lower bound.
    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        layers2 = inputs is not None and "depth2" in inputs
        return per_pixel_work(width, height, streamed=20 + 32 + 4 * layers2,
                              taps=params.ray_count(), tap_bytes=16, flops_per_tap=60,
                              flops_per_pixel=40 + 10,
                              note="march steps past each ray's first not counted")

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: SSRTParams):
        view = ctx.require_view()
        depth = inputs["depth"]
        height, width = depth.shape[:2]
        own_chain = None
        if params.march == "hiz":
            chain = inputs.get("mip")
            if chain is None:
                own_chain = chain = build_depth_mip(ctx, depth, params.max_level + 1, "min")
            max_level = min(params.max_level, chain.levels - 1)
        else:
            chain, max_level = None, 0
        if chain is not None and max_level > 0:
            offsets, shapes = chain.level_offsets, chain.level_shapes
            mip_buf = chain.device_buffer(ctx)
        else:
            offsets, shapes, mip_buf = [0], [(height, width)], depth.device_buffer(ctx)
        table = np.array([[o, w, h] for o, (h, w) in zip(offsets, shapes)][:max_level + 1],
                         np.int32).ravel()
        tbuf, event = ctx.device.upload(table)         # int32: not an Image (float32)
        ctx.record_transfer(event)
        depth2 = inputs.get("depth2")
        out = ctx.alloc((height, width))
        kern = ctx.device.kernel(KERNEL_FILE, "ssrt", {
            "RAYS": params.ray_count(), "MAX_LEVEL": max_level,
            "LAYERS": 2 if depth2 is not None else 1})
        steps = params.max_steps or default_max_steps(max_level, width, height)
        _, _, at, t, shx, shy = view.kernel_args()
        planes = ctx.alloc((height, width, 4))
        ctx.launch_image(ctx.device.kernel(KERNEL_FILE, "ssrt_planes"), width, height,
                         inputs["position"].device_buffer(ctx), depth.device_buffer(ctx),
                         planes.buf, np.int32(width), np.int32(height), at, t, shx, shy)
        thickness = params.thickness if params.thickness is not None else params.radius
        ctx.launch_image(kern, width, height,
                         inputs["position"].device_buffer(ctx),
                         inputs["normal"].device_buffer(ctx), depth.device_buffer(ctx),
                         planes.buf, mip_buf, tbuf, (depth2 or depth).device_buffer(ctx), out.buf,
                         np.int32(width), np.int32(height), at, t, shx, shy,
                         np.float32(params.radius), np.float32(thickness), np.int32(steps),
                         np.uint32(ctx.seed_for(params) & 0xFFFFFFFF))
        ctx.device.queue.finish()
        tbuf.release()
        planes.release()
        if own_chain is not None:
            own_chain.release()
        return {"ao": out}


def ssrt(position: np.ndarray, normal: np.ndarray, depth: np.ndarray, view: View, *,
         mip=None, depth2: np.ndarray | None = None, device=None, **params) -> np.ndarray:
    """Screen-space ray-traced AO of a G-buffer.

    Args:
        position, normal: view-space (H, W, 3); depth: -z, +inf at background, (H, W).
        view: the camera (`clao.stages.View`).
        mip: a min-depth MIP chain (list of levels, `depth_mip(..., reduce="min")`); None:
            built by the stage when `march` is "hiz".
        depth2: (H, W) second depth layer, +inf where none; None: one layer.
        device: a `Device`, spec string or None.
        **params: `SSRTParams` fields (quality, rays, radius, thickness, march, seed, ...).

    Returns:
        Accessibility in [0, 1], float32 (H, W); exactly 1 at background.
    """
    out = run_stage_class(SSRT, {"position": position, "normal": normal, "depth": depth,
                                 "mip": mip, "depth2": depth2}, view, device, node="ssrt",
                          **params)
    return out["ao"]
