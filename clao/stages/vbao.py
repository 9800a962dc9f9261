"""`ao.vbao`: visibility-bitmask AO (Therrien, Levesque and Gilet 2023), `kernels/vbao.cl`.

GTAO's slices with a 32-sector occlusion mask each; every depth sample is a slab of
`thickness`, so thin objects do not hide what is behind them. Sectors are equal steps of
the slice's cosine measure and slices are weighted by |n_p|, so as thickness grows VBAO
becomes GTAO (hard cut) and, on height fields, `ao.rtao`. Presets are GTAO's
(slices x steps per side; taps per pixel = 2 x slices x steps):

    low 1x2 (4 taps), medium 2x2 (8), high 3x3 (18), ultra 9x3 (54)
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np

from . import register
from .base import (ROLE_AO_RADIUS, ROLE_LENGTH, ROLE_SEED, Image, Port, RunContext, Stage,
                   StageParams, View, param, run_stage)
from .gtao import PRESETS, noise_tables, rotation, taps_per_pixel  # noqa: F401

KERNEL_FILE = "vbao.cl"
DEFAULT_THICKNESS = 0.25


class VBAOParams(StageParams):
    quality: Literal["low", "medium", "high", "ultra"] = param(
        "high", tune=list(PRESETS), description="GTAO's presets: slices x steps per side")
    slices: int | None = param(None, ge=1, le=64, description="overrides the preset")
    steps: int | None = param(None, ge=1, le=256, description="overrides the preset")
    radius: float = param(0.5, role=ROLE_AO_RADIUS, gt=0, allow_inf_nan=False,
                          description="occluders farther than this from p are ignored, world units")
    thickness: float = param(DEFAULT_THICKNESS, role=ROLE_LENGTH, tune=(0.01, 2.0), log=True,
                             gt=0, description="assumed depth of every sample, world units "
                             "(inf: GTAO)")
    seed: int | None = param(None, role=ROLE_SEED, ge=0,
                             description="own noise seed; default derives from the run's")

    def slice_steps(self) -> tuple[int, int]:
        s, k = PRESETS[self.quality]
        return (self.slices or s, self.steps or k)


@register
class VBAO(Stage):
    # finitely many directions and steps over a depth buffer make an open plane's AO 1
    # only on average, not at every pixel: the hard-case suite allows a mean 1 - AO of 0.02
    open_plane_tolerance = 0.02
    name = "ao.vbao"
    doc = "visibility-bitmask AO (Therrien 2023; cosine sectors), background 1"
    inputs = {
        "position": Port("vec3", doc="view-space position, world units"),
        "normal": Port("vec3", doc="view-space unit normal"),
        "depth": Port("scalar", doc="-z of position; +inf at background"),
    }
    outputs = {"ao": Port("scalar", doc="accessibility in [0, 1]; 1 at background")}
    Params = VBAOParams

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: VBAOParams):
        view = ctx.require_view()
        depth = inputs["depth"]
        height, width = depth.shape[:2]
        slices, steps = params.slice_steps()
        dirs, jitter = noise_tables(slices, ctx.seed_for(params), ctx.frame)
        # the kernel reads slice 0 and rotates it by the step between slices
        dbuf = Image.from_host(np.ascontiguousarray(dirs[:, :, 0, :])).device_buffer(ctx)
        jbuf = Image.from_host(jitter).device_buffer(ctx)
        out = ctx.alloc((height, width))
        kern = ctx.device.kernel(KERNEL_FILE, "vbao", {"SLICES": slices, "STEPS": steps})
        _, _, at, t = view.kernel_args()
        ctx.launch_image(kern, width, height,
                         inputs["position"].device_buffer(ctx),
                         inputs["normal"].device_buffer(ctx), depth.device_buffer(ctx),
                         dbuf, jbuf, out.buf, np.int32(width), np.int32(height), at, t,
                         np.float32(params.radius), *rotation(slices, math.pi),
                         np.float32(1.0 / params.thickness))
        return {"ao": out}


def vbao(position: np.ndarray, normal: np.ndarray, depth: np.ndarray, view: View, *,
         device=None, **params) -> np.ndarray:
    """VBAO of a G-buffer: view-space position/normal (H, W, 3), depth (H, W); `VBAOParams`
    fields as keywords. Returns accessibility in [0, 1], float32 (H, W), 1 at background."""
    out = run_stage(VBAO.name, {"position": position, "normal": normal, "depth": depth},
                    view, device, params=VBAOParams(**params), node="vbao")
    return out["ao"]
