"""`filter.bilateral`: one axis of a separable depth-aware Gaussian blur (`kernels/bilateral.cl`).

A graph blurs AO with two nodes, `axis: x` then `axis: y`. Taps across a depth edge
(relative depth difference above `depth_threshold`), on background, outside the image or
with non-finite values are dropped and the weights renormalised; background pixels pass
through unchanged. `radius: 0` is an exact copy.
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from .. import constants
from . import register
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import StageParams, param
from ..core.ports import Port
from ..core.stage import Stage
from ..core.work import per_pixel_work
from ..core.view import View
from ..core.runner import run_stage_class

KERNEL_FILE = "bilateral.cl"


def gaussian_weights(radius: int, sigma: float) -> np.ndarray:
    """Unnormalised Gaussian taps `exp(-k^2 / (2 sigma^2))`, k = 0..radius, float32 (radius+1,).

    w[0] = 1; the kernel renormalises over the taps it keeps.
    """
    k = np.arange(int(radius) + 1, dtype=np.float64)
    return np.exp(-(k * k) / (2.0 * float(sigma) ** 2)).astype(np.float32)


class BilateralParams(StageParams):
    axis: Literal["x", "y"] = Field("x", description="x: along rows; y: along columns")
    radius: int = param(4, tune=(0, 8), ge=0, le=256,
                        description="half-width in pixels; 0 = copy")
    sigma: float = param(2.0, tune=(0.5, 6.0), gt=0, allow_inf_nan=False,
                         description="Gaussian sigma, pixels")
    depth_threshold: float = param(0.05, tune=(0.005, 0.5), log=True, ge=0,
                                   description="max |depth change| / depth kept")


@register
class Bilateral(Stage):
    name = "filter.bilateral"
    doc = "one axis of a separable depth-aware Gaussian blur (pixels)"
    inputs = {
        "src": Port("scalar", doc="image to blur (e.g. AO)"),
        "depth": Port("scalar", doc="-z of the view-space position; +inf at background"),
    }
    outputs = {"out": Port("scalar", doc="blurred image; background unchanged")}
    Params = BilateralParams
    schedule_knobs = ("local", "padded")

    # work (kernels/bilateral.cl, "Work"): 12 B streamed (src, depth, out); no taps (the
    # 2 radius neighbours are consecutive across work-items: vector loads the cache
    # serves); 10 FLOPs a neighbour, 4 a pixel
    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        return per_pixel_work(width, height, streamed=12, taps=0,
                              note=f"{2 * params.radius} coherent neighbour reads a pixel "
                                   "(cache-served, not taps)",
                              flops_per_pixel=4 + 2 * params.radius * 10)

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: BilateralParams):
        src, depth = inputs["src"], inputs["depth"]
        height, width = src.shape[:2]
        out = ctx.alloc((height, width))
        if params.radius == 0:                      # pass-through: a device-side copy
            event = ctx.device.cl.enqueue_copy(ctx.device.queue, out.buf,
                                               src.device_buffer(ctx), byte_count=out.nbytes)
            ctx.events.append(event)
            return {"out": out}
        wbuf = Image.from_host(gaussian_weights(params.radius, params.sigma)).device_buffer(ctx)
        # RADIUS is compile-time (one program per radius): the tap loop unrolls, so PoCL
        # vectorises across work-items.
        # an exact grid (no bounds test) where the work-group tiles the image: the kernel
        # then has no masked loads, whose speed varies by an order of magnitude between
        # x86 cores (PoCL turns loads of one address behind a mask into gathers)
        grid, padded = ctx.schedule.grid(width, height)
        kern = ctx.device.kernel(KERNEL_FILE, f"bilateral_{params.axis}",
                                 {"RADIUS": params.radius, "CLAO_PADDED_GRID": int(padded),
                                  **constants.kernel_defines("CLAO_EPS")})
        ctx.launch(kern, grid, ctx.schedule.local, src.device_buffer(ctx), depth.device_buffer(ctx),
                         wbuf, out.buf, np.int32(width), np.int32(height),
                         np.float32(params.depth_threshold))
        return {"out": out}


def bilateral(src: np.ndarray, depth: np.ndarray, *, axis: str = "x", radius: int = 4,
              sigma: float = 2.0, depth_threshold: float = 0.05, view: View | None = None,
              device=None, **schedule) -> np.ndarray:
    """One pass of a depth-aware Gaussian blur along `axis`.

    Args:
        src: image to blur, (H, W). Non-finite values are skipped as taps (not spread).
        depth: view depth (-z), world units, +inf at background, (H, W).
        axis: "x" (along rows) or "y" (along columns).
        radius: half-width in pixels (0 = copy).
        sigma: Gaussian standard deviation in pixels.
        depth_threshold: a tap is kept where |depth(tap) - depth(c)| <= this * depth(c).
        view: unused by the filter; accepted for symmetry with the other stages.
        device: a `Device`, a device spec string, or None for the default device.
        **schedule: schedule knobs (`clao.core.schedule`: `local`, `padded`).

    Returns:
        The filtered image, float32 (H, W); background pixels equal `src`.
    """
    out = run_stage_class(Bilateral, {"src": src, "depth": depth}, view, device=device,
                          axis=axis, radius=radius, sigma=sigma,
                          depth_threshold=depth_threshold, schedule=schedule)
    return out["out"]


def bilateral_2d(src: np.ndarray, depth: np.ndarray, *, radius: int = 4, sigma: float = 2.0,
                 depth_threshold: float = 0.05, device=None) -> np.ndarray:
    """The usual two-pass blur: `bilateral` along x, then along y, (H, W) -> (H, W)."""
    kw = {"radius": radius, "sigma": sigma, "depth_threshold": depth_threshold, "device": device}
    return bilateral(bilateral(src, depth, axis="x", **kw), depth, axis="y", **kw)
