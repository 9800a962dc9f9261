"""`ao.hbao`: horizon-based ambient occlusion (Bavoil and Sainz 2008), `kernels/hbao.cl`.

Elevations are measured from the plane perpendicular to each pixel's view vector, and the
directions are uniform in azimuth about it, so with `falloff: false`, `angle_bias: 0` and
fine sampling HBAO is the unweighted occluded solid angle of a height field (`ao.rtao` with
`weighting: uniform`). Presets (directions x steps; taps per pixel = directions x steps):

    low 2x4 (8 taps), medium 2x8 (16), high 2x16 (32), ultra 4x16 (64)

They are HBAO's front of MAE against PoCL device time over the tune scenes of
bench/suite.yaml (bench/bench_suite.py; bench/RESULTS.md, "Presets on the suite's fronts"),
each the front's best setting within the time of the preset it replaced (NVIDIA's 4x2,
4x4, 8x4, 8x8, which were all off it): at a fixed tap count, reaching further along fewer
directions wins, since the per-pixel rotated directions and the cross-bilateral blur
already average the azimuth, while short marches miss the occluders between 4 and 16
steps out. Taps per pixel are unchanged (8, 16, 32, 64).
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np

from .. import constants
from ..core.params import param
from ..core.view import View
from . import register
from .slice_family import SliceParams, SliceStage, preset_doc, run_slice

# (directions, steps); derived from the suite's front (the module docstring)
PRESETS = {"low": (2, 4), "medium": (2, 8), "high": (2, 16), "ultra": (4, 16)}


class HBAOParams(SliceParams):
    PRESETS = PRESETS
    COUNT = "directions"
    quality: Literal["low", "medium", "high", "ultra"] = param(
        "medium", tune=list(PRESETS), description=preset_doc(PRESETS, "directions", "steps"))
    directions: int | None = param(None, ge=1, le=64, tune=(2, 16), log=True,
                                    description="overrides the preset")
    steps: int | None = param(None, ge=1, le=256, tune=(1, 32), log=True,
                               description="overrides the preset")
    angle_bias: float = param(0.1, tune=(0.0, 0.6), ge=0, lt=math.pi / 2,
                              description="added to the tangent angle, radians")
    falloff: bool = param(True, tune=[True, False],
                          description="W = 1 - r^2/R^2; false: W = 1 (a hard cut at radius)")


@register
class HBAO(SliceStage):
    name = "ao.hbao"
    FLOPS_PER_TAP = 48      # slice_tap 35, sine of the elevation and attenuation 13
    FLOPS_PER_SLICE = 20    # direction frame and the sine difference
    doc = "horizon-based AO (Bavoil and Sainz 2008), obscurance, background 1"
    KERNEL_FILE, KERNEL = "hbao.cl", "hbao"
    # (depth, normal) packed a texel on SIMT GPUs: 2 x 2 at 1920x1080 on an H200 0.107 ->
    # 0.092 ms, packing pass included (GTAO and VBAO measured slower so: bench/RESULTS.md)
    simt_taps = "packed"
    SIDES = 1                 # a direction is one side of a slice ...
    SPAN = 2.0 * math.pi      # ... so the directions cover the full circle
    Params = HBAOParams

    def technique_defines(self, params: HBAOParams) -> dict:
        return {"FALLOFF": int(params.falloff), **constants.kernel_defines("HBAO_MIN_PX")}

    def technique_args(self, ctx, inputs, params: HBAOParams, outputs) -> list:
        return [np.float32(math.cos(params.angle_bias)), np.float32(math.sin(params.angle_bias))]


def hbao(position: np.ndarray, normal: np.ndarray, depth: np.ndarray, view: View, *,
         device=None, **params) -> np.ndarray:
    """HBAO of a G-buffer: view-space position/normal (H, W, 3), depth (H, W); `HBAOParams`
    fields as keywords. Returns accessibility in [0, 1], float32 (H, W), 1 at background."""
    return run_slice(HBAO, position, normal, depth, view, device=device, **params)["ao"]
