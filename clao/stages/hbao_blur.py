"""`filter.hbao_blur`: one axis of HBAO+'s cross-bilateral blur, the denoiser HBAO ships
with (`kernels/hbao_blur.cl`). A graph blurs with two nodes, `axis: x` then `axis: y`."""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from ..reference.hbao_blur import spatial_weights
from . import register
from .lane_probe import axis_blur_probe, time_forms
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import StageParams, param
from ..core.ports import Port
from ..core.stage import Stage
from ..core.work import per_pixel_work
from ..core.runner import run_stage_class

KERNEL_FILE = "hbao_blur.cl"


class HBAOBlurParams(StageParams):
    axis: Literal["x", "y"] = Field("x", description="x: along rows; y: along columns")
    radius: int = param(4, tune=[2, 4], ge=0, le=16,
                        description="half-width in pixels (HBAO+: 2 or 4); 0 = copy")
    sharpness: float = param(16.0, tune=(1.0, 128.0), log=True, ge=0, allow_inf_nan=False,
                             description="edge preservation: weight exp2(-(sharpness dz/z)^2)")


@register
class HBAOBlur(Stage):
    name = "filter.hbao_blur"
    doc = "one axis of HBAO+'s cross-bilateral blur (pixels)"
    inputs = {"src": Port("scalar", doc="AO to blur"),
              "depth": Port("scalar", doc="-z of the view-space position; +inf at background")}
    outputs = {"out": Port("scalar", doc="blurred AO; background unchanged")}
    Params = HBAOBlurParams

    # hbao_blur.cl is written in float8 lanes: HB_PIXELS_PER_ITEM pixels a work-item
    schedule_knobs = ("local", "pixels_per_item")

    # what `pixels_per_item: auto` times on a CPU (clao/core/schedule_probe.py)
    pixels_per_item_probe = classmethod(axis_blur_probe)
    time_pixels_per_item = classmethod(time_forms)

    # work (kernels/hbao_blur.cl, "Work"): 12 B streamed; no taps (the 2 radius neighbours
    # are coherent, as bilateral.cl's); 22 FLOPs a neighbour (the exp2 polynomial is most
    # of them), 4 a pixel
    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        return per_pixel_work(width, height, streamed=12, taps=0,
                              note=f"{2 * params.radius} coherent neighbour reads a pixel "
                                   "(cache-served, not taps)",
                              flops_per_pixel=4 + 2 * params.radius * 22)

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: HBAOBlurParams):
        src, depth = inputs["src"], inputs["depth"]
        height, width = src.shape[:2]
        out = ctx.alloc((height, width))
        if params.radius == 0:
            event = ctx.device.cl.enqueue_copy(ctx.device.queue, out.buf,
                                               src.device_buffer(ctx), byte_count=out.nbytes)
            ctx.events.append(event)
            return {"out": out}
        wbuf = Image.from_host(spatial_weights(params.radius)).device_buffer(ctx)
        kern = ctx.device.kernel(KERNEL_FILE, f"hbao_blur_{params.axis}",
                                 {"RADIUS": params.radius,
                                  "HB_PIXELS_PER_ITEM": ctx.schedule.pixels_per_item})
        ctx.launch_image(kern, width, height, src.device_buffer(ctx), depth.device_buffer(ctx),
                         wbuf, out.buf, np.int32(width), np.int32(height),
                         np.float32(params.sharpness))
        return {"out": out}


def hbao_blur(src: np.ndarray, depth: np.ndarray, *, axis: str = "x", radius: int = 4,
              sharpness: float = 16.0, device=None) -> np.ndarray:
    """One HBAO+ blur pass of `src` (H, W) along `axis`, guided by `depth`; float32 (H, W)."""
    out = run_stage_class(HBAOBlur, {"src": src, "depth": depth}, None, device,
                    params=HBAOBlurParams(axis=axis, radius=radius, sharpness=sharpness))
    return out["out"]
