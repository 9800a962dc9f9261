"""`ao.crease`: depth-only crease AO by unsharp masking of the depth buffer (Luft, Colditz
and Deussen 2006, "Image Enhancement by Unsharp Masking the Depth Buffer").

A pixel is darkened by how much nearer than it its neighbourhood is, on average: the
Gaussian-blurred depth minus the depth, counted only over neighbours within `radius`
(world units) in depth. It needs only depth, so it runs on any G-buffer. The kernel is
`crease.cl` beside this file (package data, found through `kernel_package`), and its
float64 twin is `clao_ao_example.reference.crease_reference`.
"""
from __future__ import annotations

import numpy as np

from clao.stages import (ROLE_AO_RADIUS, Image, Port, RunContext, Stage, StageParams, param,
                         register)

KERNEL_FILE = "crease.cl"
# float32 rounding of neighbouring depths, relative to depth; shared by kernel and twin
CREASE_REL_EPS = 1e-6


def gaussian_weights(half: int, sigma: float) -> np.ndarray:
    """(2·half+1)² Gaussian window, centre weight 1, float32 (what the kernel reads)."""
    offsets = np.arange(-half, half + 1, dtype=np.float64)
    r2 = offsets[:, None] ** 2 + offsets[None, :] ** 2
    return np.exp(-r2 / (2.0 * sigma * sigma)).astype(np.float32)


class CreaseParams(StageParams):
    radius: float = param(0.5, role=ROLE_AO_RADIUS, gt=0, allow_inf_nan=False,
                          description="depth range of occluders, world units")
    strength: float = param(1.0, tune=(0.25, 4.0), log=True, gt=0, allow_inf_nan=False,
                            description="darkening per radius of mean depth offset")
    half_window: int = param(4, tune=(1, 8), ge=1, le=32,
                             description="window half-size, pixels")
    sigma: float = param(2.0, tune=(0.5, 6.0), gt=0, allow_inf_nan=False,
                         description="Gaussian sigma of the window, pixels")


@register
class Crease(Stage):
    name = "ao.crease"
    doc = "depth-only crease AO: unsharp masking of the depth buffer (Luft et al. 2006)"
    kernel_package = "clao_ao_example"       # crease.cl ships in this package
    inputs = {"depth": Port("scalar", doc="-z of position; +inf at background")}
    outputs = {"ao": Port("scalar", doc="accessibility in [0, 1]; 1 at background")}
    Params = CreaseParams

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: CreaseParams):
        depth = inputs["depth"]
        height, width = depth.shape[:2]
        weights = Image.from_host(gaussian_weights(params.half_window, params.sigma))
        out = ctx.alloc((height, width))
        kern = ctx.device.kernel(KERNEL_FILE, "crease", {"CREASE_HALF": params.half_window,
                                                         "CREASE_REL_EPS": CREASE_REL_EPS})
        ctx.launch_image(kern, width, height, depth.device_buffer(ctx),
                         weights.device_buffer(ctx), out.buf, np.int32(width),
                         np.int32(height), np.float32(params.radius),
                         np.float32(params.strength))
        return {"ao": out}
