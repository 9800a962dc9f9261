"""`filter.depth_mip`: a depth MIP chain (`kernels/depth_mip.cl`), as SAO downsamples it or as
hierarchical-Z marching needs it.

Level 0 is the depth. With `reduce: pick` (SAO) each further level picks one texel of every
2 x 2 of the level above on a rotated grid (never averages: a mean depth across an edge
invents an occluder); with `reduce: min` each texel is the nearest depth of its 2 x 2 block
(the odd last row / column included), a conservative bound for a Hi-Z march (`ao.ssrt`). The
output is a "mip" port: one device buffer with the levels packed, a list of arrays on the
host. Screen-space AO stages read wide taps from coarser levels, so their cost stops
growing with the radius (`ao.sao`).
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from . import register
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import StageParams, param
from ..core.ports import Port
from ..core.stage import Stage
from ..core.work import Work
from ..core.view import View
from ..core.runner import run_stage_class

KERNEL_FILE = "depth_mip.cl"
DEFAULT_LEVELS = 6          # SAO's MAX_MIP_LEVEL 5, plus level 0


class DepthMipParams(StageParams):
    levels: int = param(DEFAULT_LEVELS, ge=1, le=16,
                        description="levels including level 0 (fewer where 1x1 comes first)")
    reduce: Literal["pick", "min", "xegtao"] = param(
        "pick", description="pick: one texel of each 2x2 on SAO's rotated grid; min: the "
        "nearest depth of each 2x2 (hierarchical-Z, for ao.ssrt's march); xegtao: XeGTAO's "
        "mean of each 2x2 weighted towards its farthest depth (the slice methods' far taps)")
    radius: float = param(0.5, gt=0, allow_inf_nan=False,
                          description="reduce xegtao: the AO radius its weights scale with")
    falloff_range: float = param(0.615, gt=0, le=1,
                                 description="reduce xegtao: XeGTAO's falloff range")


def xegtao_weights(radius: float, falloff_range: float = 0.615) -> tuple[float, float]:
    """(mul, add) of XeGTAO's depth-MIP weights clamp01((max - d) mul + add), its effect
    radius scaled by 0.75 (XeGTAO_DepthMIPFilter's depthRangeScaleFactor)."""
    r = 0.75 * radius
    rng = falloff_range * r
    return -1.0 / rng, r * (1.0 - falloff_range) / rng + 1.0


def build_depth_mip(ctx: RunContext, depth: Image, levels: int, reduce: str = "pick",
                    radius: float = 0.5, falloff_range: float = 0.615) -> Image:
    """Enqueue the chain of `depth` (an H x W device image) and return it (kernels and the
    level-0 copy are recorded as the running node's events); `reduce` "pick", "min" or
    "xegtao" (with `radius`, `falloff_range`)."""
    height, width = depth.shape[:2]
    chain = ctx.alloc_mip(height, width, levels)
    cl = ctx.device.cl
    ctx.events.append(cl.enqueue_copy(ctx.device.queue, chain.buf, depth.device_buffer(ctx),
                                      byte_count=4 * height * width))
    if chain.levels > 1:
        kern = ctx.device.kernel(KERNEL_FILE, {"min": "depth_mip_min_level",
                                               "xegtao": "depth_mip_xegtao_level"}.get(
                                                   reduce, "depth_mip_level"))
        extra = ([np.float32(v) for v in xegtao_weights(radius, falloff_range)]
                 if reduce == "xegtao" else [])
        offsets, shapes = chain.level_offsets, chain.level_shapes
        for k in range(1, chain.levels):
            (sh, sw), (dh, dw) = shapes[k - 1], shapes[k]
            # one texel a work-item, also inside a slice stage whose kernels run in lanes
            ctx.launch_image(kern, dw, dh, chain.buf,
                             np.int32(offsets[k - 1]), np.int32(sw), np.int32(sh),
                             np.int32(offsets[k]), np.int32(dw), np.int32(dh), *extra,
                             one_pixel=True)
    return chain


@register
class DepthMip(Stage):
    name = "filter.depth_mip"
    doc = ("depth MIP chain: one texel of each 2x2 picked on a rotated grid (SAO), or each "
           "2x2's minimum (hierarchical Z)")
    inputs = {"depth": Port("scalar", doc="-z of the view-space position; +inf at background")}
    outputs = {"mip": Port("mip", encoding="range",
                           doc="levels 0.. of the depth; level k is (H>>k) x (W>>k), at least 1")}
    Params = DepthMipParams

    # work (kernels/depth_mip.cl, "Work"): level 0 copied (8 B a pixel); level k >= 1
    # reads level k-1 once (its picks or 2 x 2 blocks are strided but coherent across
    # work-items: every cache line of the source is read, no scattered taps) and writes
    # its texels; no FLOPs for the picks, 3 a texel for the minimum of a 2 x 2
    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        from ..core.ports import mip_shapes
        shapes = mip_shapes(int(height), int(width), params.levels)
        src = sum(h * w for h, w in shapes[:-1]) if len(shapes) > 1 else 0
        dst = sum(h * w for h, w in shapes[1:])
        n = int(width) * int(height)
        flops = {"min": 3, "xegtao": 24}.get(params.reduce, 0)
        return Work(bytes_streamed=8 * n + 4 * (src + dst), taps=0, tap_bytes=0,
                    flops=flops * dst, pixels=n)

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: DepthMipParams):
        return {"mip": build_depth_mip(ctx, inputs["depth"], params.levels, params.reduce,
                                       params.radius, params.falloff_range)}


def depth_mip(depth: np.ndarray, *, levels: int = DEFAULT_LEVELS, reduce: str = "pick",
              view: View | None = None, device=None, **params) -> list[np.ndarray]:
    """The depth MIP chain of `depth`: SAO's rotated-grid picks, or with `reduce="min"` the
    nearest depth of each 2 x 2.

    Args:
        depth: view depth (-z), world units, +inf at background, (H, W).
        levels: levels including level 0 (the chain stops early at 1 x 1).
        reduce: "pick" (SAO), "min" (hierarchical Z) or "xegtao" (XeGTAO's weighted mean).
        view: unused; accepted for symmetry with the other stages.
        device: a `Device`, a device spec string, or None for the default device.
        **params: `radius`, `falloff_range` (reduce "xegtao").

    Returns:
        [level 0 (= depth), level 1, ...], float32, level k of shape
        (max(1, H >> k), max(1, W >> k)).
    """
    out = run_stage_class(DepthMip, {"depth": depth}, view, device, levels=levels,
                          reduce=reduce, **params)
    return out["mip"]
