"""`filter.xegtao_denoise`: one pass of XeGTAO's edge-aware 3x3 denoiser, the one GTAO and
VBAO ship with (`kernels/xegtao_denoise.cl`). A graph chains passes as nodes; every pass but
the last sets `final: false` (XeGTAO blurs those harder: beta / 5)."""
from __future__ import annotations

import numpy as np

from . import register
from .lane_probe import probe_images, time_forms
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import StageParams, param
from ..core.ports import Port
from ..core.stage import Stage
from ..core.work import per_pixel_work
from ..core.runner import run_stage_class

KERNEL_FILE = "xegtao_denoise.cl"


class XeGTAODenoiseParams(StageParams):
    blur_beta: float = param(1.2, tune=(0.2, 5.0), log=True, gt=0, allow_inf_nan=False,
                             description="weight of the centre pixel (XeGTAO DenoiseBlurBeta)")
    final: bool = param(True, description="the last pass (beta); earlier passes use beta / 5")

    def beta(self) -> float:
        return self.blur_beta if self.final else self.blur_beta / 5.0


@register
class XeGTAODenoise(Stage):
    name = "filter.xegtao_denoise"
    doc = "XeGTAO's edge-aware 3x3 AO denoise pass"
    inputs = {"src": Port("scalar", doc="AO to denoise"),
              "depth": Port("scalar", doc="-z of the view-space position; +inf at background")}
    outputs = {"out": Port("scalar", doc="denoised AO; background unchanged")}
    Params = XeGTAODenoiseParams
    # xegtao_denoise.cl is written in float8 lanes: XE_PIXELS_PER_ITEM pixels a work-item
    schedule_knobs = ("local", "pixels_per_item")

    @classmethod
    def pixels_per_item_probe(cls):
        """What `pixels_per_item: auto` times on a CPU (clao/core/schedule_probe.py)."""
        im = probe_images()
        return {"src": im["src"], "depth": im["depth"]}, [{}]

    time_pixels_per_item = classmethod(time_forms)

    # work (kernels/xegtao_denoise.cl, "Work"): 12 B streamed; no taps (its 12 depth reads,
    # the radius-2 diamond the neighbours' edges need, and 8 AO reads, the 3x3 ring, are
    # coherent neighbours the cache serves); 150 FLOPs a pixel (five pixels' edges, the
    # weights, the weighted sum)
    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        return per_pixel_work(width, height, streamed=12, taps=0,
                              note="20 coherent neighbour reads a pixel (cache-served, not taps)",
                              flops_per_pixel=150)

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: XeGTAODenoiseParams):
        src, depth = inputs["src"], inputs["depth"]
        height, width = src.shape[:2]
        out = ctx.alloc((height, width))
        kern = ctx.device.kernel(KERNEL_FILE, "xegtao_denoise",
                                 {"XE_PIXELS_PER_ITEM": ctx.schedule.pixels_per_item})
        ctx.launch_image(kern, width, height, src.device_buffer(ctx), depth.device_buffer(ctx),
                         out.buf, np.int32(width), np.int32(height), np.float32(params.beta()))
        return {"out": out}


def xegtao_denoise(src: np.ndarray, depth: np.ndarray, *, blur_beta: float = 1.2,
                   final: bool = True, device=None) -> np.ndarray:
    """One XeGTAO denoise pass of `src` (H, W) guided by `depth` (H, W); float32 (H, W)."""
    out = run_stage_class(XeGTAODenoise, {"src": src, "depth": depth}, None, device,
                    params=XeGTAODenoiseParams(blur_beta=blur_beta, final=final))
    return out["out"]
