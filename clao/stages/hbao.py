"""`ao.hbao`: horizon-based ambient occlusion (Bavoil and Sainz 2008), `kernels/hbao.cl`.

Elevations are measured from the plane perpendicular to each pixel's view vector, and the
directions are uniform in azimuth about it, so with `falloff: false`, `angle_bias: 0` and
fine sampling HBAO is the unweighted occluded solid angle of a height field (`ao.rtao` with
`weighting: uniform`). Presets (directions x steps; taps per pixel = directions x steps):

    low 4x2 (8 taps), medium 4x4 (16), high 8x4 (32), ultra 8x8 (64)
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np

from ..reference.noise import slice_directions, step_jitter
from . import register
from .base import (ROLE_AO_RADIUS, ROLE_SEED, Image, Port, RunContext, Stage, StageParams,
                   View, param, run_stage)
from .gtao import rotation

KERNEL_FILE = "hbao.cl"
PRESETS = {"low": (4, 2), "medium": (4, 4), "high": (8, 4), "ultra": (8, 8)}


def taps_per_pixel(directions: int, steps: int) -> int:
    return int(directions) * int(steps)


class HBAOParams(StageParams):
    quality: Literal["low", "medium", "high", "ultra"] = param(
        "medium", tune=list(PRESETS),
        description="directions x steps: low 4x2, medium 4x4, high 8x4, ultra 8x8")
    directions: int | None = param(None, ge=1, le=64, description="overrides the preset")
    steps: int | None = param(None, ge=1, le=256, description="overrides the preset")
    radius: float = param(0.5, role=ROLE_AO_RADIUS, gt=0, allow_inf_nan=False,
                          description="occluders farther than this from p are ignored, world units")
    angle_bias: float = param(0.1, tune=(0.0, 0.6), ge=0, lt=math.pi / 2,
                              description="added to the tangent angle, radians")
    falloff: bool = param(True, tune=[True, False],
                          description="W = 1 - r^2/R^2; false: W = 1 (a hard cut at radius)")
    seed: int | None = param(None, role=ROLE_SEED, ge=0,
                             description="own noise seed; default derives from the run's")

    def directions_steps(self) -> tuple[int, int]:
        d, s = PRESETS[self.quality]
        return (self.directions or d, self.steps or s)


def noise_tables(directions: int, seed: int, frame: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(dirs (64, 64, directions, 2) over the full circle, jitter (64, 64)), float32."""
    return (slice_directions(directions, seed, full_circle=True, frame=frame),
            step_jitter(seed, frame))


@register
class HBAO(Stage):
    # finitely many directions and steps over a depth buffer make an open plane's AO 1
    # only on average, not at every pixel: the hard-case suite allows a mean 1 - AO of 0.02
    open_plane_tolerance = 0.02
    name = "ao.hbao"
    doc = "horizon-based AO (Bavoil and Sainz 2008), obscurance, background 1"
    inputs = {
        "position": Port("vec3", doc="view-space position, world units"),
        "normal": Port("vec3", doc="view-space unit normal"),
        "depth": Port("scalar", doc="-z of position; +inf at background"),
    }
    outputs = {"ao": Port("scalar", doc="accessibility in [0, 1]; 1 at background")}
    Params = HBAOParams

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: HBAOParams):
        view = ctx.require_view()
        depth = inputs["depth"]
        height, width = depth.shape[:2]
        ndir, steps = params.directions_steps()
        dirs, jitter = noise_tables(ndir, ctx.seed_for(params), ctx.frame)
        # the kernel reads slice 0 and rotates it by the step between slices
        dbuf = Image.from_host(np.ascontiguousarray(dirs[:, :, 0, :])).device_buffer(ctx)
        jbuf = Image.from_host(jitter).device_buffer(ctx)
        out = ctx.alloc((height, width))
        kern = ctx.device.kernel(KERNEL_FILE, "hbao", {
            "DIRECTIONS": ndir, "STEPS": steps, "FALLOFF": int(params.falloff)})
        _, _, at, t = view.kernel_args()
        ctx.launch_image(kern, width, height,
                         inputs["position"].device_buffer(ctx),
                         inputs["normal"].device_buffer(ctx), depth.device_buffer(ctx),
                         dbuf, jbuf, out.buf, np.int32(width), np.int32(height), at, t,
                         np.float32(params.radius), *rotation(ndir, 2.0 * math.pi),
                         np.float32(math.cos(params.angle_bias)),
                         np.float32(math.sin(params.angle_bias)))
        return {"ao": out}


def hbao(position: np.ndarray, normal: np.ndarray, depth: np.ndarray, view: View, *,
         device=None, **params) -> np.ndarray:
    """HBAO of a G-buffer: view-space position/normal (H, W, 3), depth (H, W); `HBAOParams`
    fields as keywords. Returns accessibility in [0, 1], float32 (H, W), 1 at background."""
    out = run_stage(HBAO.name, {"position": position, "normal": normal, "depth": depth},
                    view, device, params=HBAOParams(**params), node="hbao")
    return out["ao"]
