"""`ao.vbao`: visibility-bitmask AO (Therrien, Levesque and Gilet 2023), `kernels/vbao.cl`.

GTAO's slices with a 32-sector occlusion mask each; every depth sample is a slab of
`thickness`, so thin objects do not hide what is behind them. Sectors are equal steps of
the slice's cosine measure and slices are weighted by |n_p|, so as thickness grows VBAO
becomes GTAO (hard cut) and, on height fields, `ao.rtao`. Presets (slices x steps per side;
taps per pixel = 2 x slices x steps):

    low 1x2 (4 taps), medium 1x3 (6), high 1x8 (16), ultra 1x16 (32)

Each preset is the best setting on VBAO's own front of MAE against PoCL device time over the
tune scenes of bench/suite.yaml at no more than the time of the one it replaced
(bench/bench_suite.py; bench/RESULTS.md, "Presets on the suite's fronts"). With the
normalised estimate one slice no longer reads an open surface as occluded, and a bitmask
gains from reaching further along a slice more than from more slices: 1x8 beats 3x3 in
time and error, 1x16 beats 3x8. The noise rotates the slice per pixel (and per frame), and
the denoiser averages over neighbours' directions.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from .. import constants
from ..core.params import ROLE_LENGTH, param
from ..core.view import View
from . import register
from .slice_family import SliceParams, SliceStage, preset_doc, run_slice

DEFAULT_THICKNESS = 0.25
# (slices, steps per side); derived from the suite's front (the module docstring)
PRESETS = {"low": (1, 2), "medium": (1, 3), "high": (1, 8), "ultra": (1, 16)}


class VBAOParams(SliceParams):
    PRESETS = PRESETS
    quality: Literal["low", "medium", "high", "ultra"] = param(
        "high", tune=list(PRESETS), description="preset (from the suite's front): " + preset_doc(PRESETS))
    slices: int | None = param(None, ge=1, le=64, tune=(1, 16), log=True,
                                description="overrides the preset")
    steps: int | None = param(None, ge=1, le=256, tune=(1, 32), log=True,
                              description="overrides the preset")
    thickness: float = param(DEFAULT_THICKNESS, role=ROLE_LENGTH, tune=(0.01, 2.0), log=True,
                             gt=0, description="assumed depth of every sample, world units "
                             "(inf: GTAO)")
    normalize: bool = param(True, description="divide by the slices' unoccluded measure, "
                            "so that an open surface reads 1 at any slice count; false: the "
                            "mean over slices")


@register
class VBAO(SliceStage):
    name = "ao.vbao"
    FLOPS_PER_TAP = 62      # slice_tap 35, two angles to sectors and the bitmask 27
    FLOPS_PER_SLICE = 47    # frame 25, the bitmask's popcount-weighted arc 20, the open sum 2
    doc = "visibility-bitmask AO (Therrien 2023; cosine sectors), background 1"
    KERNEL_FILE, KERNEL = "vbao.cl", "vbao"
    Params = VBAOParams
    # Intel's CPU runtime (preferred float vector width 1) packs 16 one-pixel work-items
    # into AVX-512 itself; VBAO's float8 lanes (two acos and a bitmask a tap) measured
    # 0.72-0.80x its one-pixel speed there, where GTAO's and HBAO's were 1.0-1.26x
    # (bench/RESULTS.md, "Slice kernels in float8 lanes"); PoCL keeps the lanes (4-5x)
    pixels_per_item_implicit = 1

    def technique_defines(self, params: VBAOParams) -> dict:
        return {"NORMALIZE": int(params.normalize), **constants.kernel_defines("VBAO_MIN_PX")}

    def technique_args(self, ctx, inputs, params: VBAOParams, outputs) -> list:
        return [np.float32(1.0 / params.thickness)]


def vbao(position: np.ndarray, normal: np.ndarray, depth: np.ndarray, view: View, *,
         device=None, **params) -> np.ndarray:
    """VBAO of a G-buffer: view-space position/normal (H, W, 3), depth (H, W); `VBAOParams`
    fields as keywords. Returns accessibility in [0, 1], float32 (H, W), 1 at background."""
    return run_slice(VBAO, position, normal, depth, view, device=device, **params)["ao"]
