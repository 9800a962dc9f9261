"""`ao.gtao`: ground-truth ambient occlusion (Jimenez et al. 2016), the XeGTAO way.

Per pixel, `slices` slices through the view vector, uniform in azimuth about it; along each,
`steps` taps per side find the two horizons, and the cosine-weighted visibility between them
is integrated in closed form (see `kernels/gtao.cl`). Quality presets are XeGTAO's
(slices x steps per side; taps per pixel = 2 x slices x steps):

    low 1x2 (4 taps), medium 2x2 (8), high 3x3 (18), ultra 9x3 (54)

`slices` / `steps` override the preset. `bent_normal: true` also computes the optional
output `bent_normal` (compiled in with -DBENT_NORMAL=1 only then: the plan does not tell a
stage which of its outputs are requested, so the parameter chooses; off, the kernel and
`ao` are exactly as without it). The noise tables come from
`clao.reference.noise` with the node's seed; `noise_tables` returns exactly what is uploaded.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np

from ..reference.gtao import falloff_coefficients
from ..reference.noise import slice_directions, step_jitter
from . import register
from .base import (ROLE_AO_RADIUS, ROLE_SEED, Image, Port, RunContext, Stage, StageParams,
                   View, param, run_stage)

KERNEL_FILE = "gtao.cl"
PRESETS = {"low": (1, 2), "medium": (2, 2), "high": (3, 3), "ultra": (9, 3)}


def taps_per_pixel(slices: int, steps: int) -> int:
    return 2 * int(slices) * int(steps)


class GTAOParams(StageParams):
    quality: Literal["low", "medium", "high", "ultra"] = param(
        "high", tune=list(PRESETS), description="XeGTAO preset: slices x steps per side "
        "low 1x2, medium 2x2, high 3x3, ultra 9x3")
    slices: int | None = param(None, ge=1, le=64, description="slices; overrides the preset")
    steps: int | None = param(None, ge=1, le=256,
                              description="taps per side of a slice; overrides the preset")
    radius: float = param(0.5, role=ROLE_AO_RADIUS, gt=0, allow_inf_nan=False,
                          description="occluders farther than this from p are ignored, world units")
    falloff: bool = param(True, tune=[True, False],
                          description="XeGTAO's distance falloff; false: a hard cut at radius")
    falloff_range: float = param(0.615, tune=(0.05, 1.0), gt=0, le=1,
                                 description="fraction of radius over which the falloff fades")
    multibounce: bool = param(False, description="Jimenez's multi-bounce fit from albedo "
                              "(needs the albedo input)")
    bent_normal: bool = param(False, description="also output bent_normal (XeGTAO's bent "
                              "normals); off costs nothing")
    seed: int | None = param(None, role=ROLE_SEED, ge=0,
                             description="own noise seed; default derives from the run's")
    clamp_above: bool = param(True, description="clamp AO at 1; false keeps a few slices' "
                              "estimate above 1 (unbiased), for filter.temporal to average")

    def slice_steps(self) -> tuple[int, int]:
        s, k = PRESETS[self.quality]
        return (self.slices or s, self.steps or k)


def noise_tables(slices: int, seed: int, frame: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(dirs (64, 64, slices, 2), jitter (64, 64)), float32, as a node with `seed` uploads
    at frame `frame` of a sequence (`clao.reference.noise`: frame 0 is the still noise)."""
    return slice_directions(slices, seed, frame=frame), step_jitter(seed, frame)


@register
class GTAO(Stage):
    # finitely many directions and steps over a depth buffer make an open plane's AO 1
    # only on average, not at every pixel: the hard-case suite allows a mean 1 - AO of 0.02
    open_plane_tolerance = 0.02
    name = "ao.gtao"
    doc = "ground-truth AO (Jimenez 2016; XeGTAO presets), cosine-weighted, background 1"
    inputs = {
        "position": Port("vec3", doc="view-space position, world units"),
        "normal": Port("vec3", doc="view-space unit normal"),
        "depth": Port("scalar", doc="-z of position; +inf at background"),
        "albedo": Port("vec3", optional=True, doc="linear albedo, for multibounce"),
    }
    outputs = {"ao": Port("scalar", doc="accessibility in [0, 1]; 1 at background"),
               "bent_normal": Port("vec3", optional=True, encoding="normal",
                                   doc="view-space unit bent normal; 0 at background; "
                                   "only with bent_normal: true")}
    Params = GTAOParams

    @classmethod
    def required_inputs(cls, params: GTAOParams) -> dict[str, str]:
        return {"albedo": "multibounce"} if params.multibounce else {}

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: GTAOParams):
        view = ctx.require_view()
        depth = inputs["depth"]
        height, width = depth.shape[:2]
        slices, steps = params.slice_steps()
        dirs, jitter = noise_tables(slices, ctx.seed_for(params), ctx.frame)
        # the kernel reads slice 0 and rotates it by the step between slices
        dbuf = Image.from_host(np.ascontiguousarray(dirs[:, :, 0, :])).device_buffer(ctx)
        jbuf = Image.from_host(jitter).device_buffer(ctx)
        out = ctx.alloc((height, width))
        bent = ctx.alloc((height, width, 3)) if params.bent_normal else None
        kern = ctx.device.kernel(KERNEL_FILE, "gtao", {
            "SLICES": slices, "STEPS": steps, "FALLOFF": int(params.falloff),
            "MULTIBOUNCE": int(params.multibounce), "BENT_NORMAL": int(params.bent_normal),
            **({} if params.clamp_above else {"CLAMP_ABOVE": 0})})
        mul, add = falloff_coefficients(params.radius, params.falloff, params.falloff_range)
        albedo = inputs.get("albedo") if params.multibounce else None
        _, _, at, t = view.kernel_args()
        ctx.launch_image(kern, width, height,
                         inputs["position"].device_buffer(ctx),
                         inputs["normal"].device_buffer(ctx), depth.device_buffer(ctx),
                         (albedo or inputs["normal"]).device_buffer(ctx), dbuf, jbuf, out.buf,
                         (bent or out).buf,
                         np.int32(width), np.int32(height), at, t, np.float32(params.radius),
                         *rotation(slices, math.pi),
                         np.float32(mul), np.float32(add))
        return {"ao": out, "bent_normal": bent} if bent is not None else {"ao": out}


def rotation(count: int, span: float) -> tuple[np.float32, np.float32]:
    """(cos, sin) of the angle between consecutive slices, span / count, as kernel args."""
    a = span / int(count)
    return np.float32(math.cos(a)), np.float32(math.sin(a))


def gtao(position: np.ndarray, normal: np.ndarray, depth: np.ndarray, view: View, *,
         albedo: np.ndarray | None = None, device=None, **params) -> np.ndarray:
    """GTAO of a G-buffer.

    Args:
        position, normal: view-space (H, W, 3); depth: -z, +inf at background, (H, W).
        view: the camera (`clao.stages.View`).
        albedo: (H, W, 3), used with `multibounce=True`.
        device: a `Device`, spec string or None.
        **params: `GTAOParams` fields (quality, slices, steps, radius, falloff, seed, ...).

    Returns:
        Accessibility in [0, 1], float32 (H, W); exactly 1 at background. With
        `bent_normal=True`, (ao, bent normal (H, W, 3)).
    """
    out = run_stage(GTAO.name, {"position": position, "normal": normal, "depth": depth,
                                "albedo": albedo}, view, device,
                    params=GTAOParams(**params), node="gtao")
    if params.get("bent_normal"):
        return out["ao"], out["bent_normal"]
    return out["ao"]
