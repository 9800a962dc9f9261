"""`gbuffer.downsample`: the G-buffer at half resolution (`kernels/downsample.cl`), each
half pixel a copy of one pixel of its 2x2 chosen by depth, never an average across an
edge: by default the top-left pixel on a smooth surface and, across a depth edge, the
nearest and the farthest in a checkerboard, so both sides of the edge survive. An AO node fed from it runs at half resolution
(the runner gives it the camera at its inputs' size), and `filter.upsample` brings its
result back to full resolution."""
from __future__ import annotations

from typing import Literal

import numpy as np

from ..reference.downsample import PICKS, half_size
from . import register
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import StageParams, param
from ..core.ports import Port
from ..core.stage import Stage
from ..core.work import per_pixel_work
from ..core.runner import run_stage_class
from .gbuffer_embree import GBUFFER_PORTS, MOTION_PORT

KERNEL_FILE = "downsample.cl"


class DownsampleParams(StageParams):
    pick: Literal["auto", "checkerboard", "nearest", "farthest"] = param(
        "auto", tune=list(PICKS), description="which pixel of each 2x2 a half pixel copies: "
        "auto (the top-left on one smooth surface, else as checkerboard), the nearest and the "
        "farthest in a checkerboard, the nearest, or the farthest")
    edge_tolerance: float = param(0.02, gt=0, le=1, allow_inf_nan=False,
                                  description="auto: a tap farther than this (relative to "
                                  "depth) from the top-left tap's tangent plane makes an edge")


def _optional(port: Port, why: str) -> Port:
    return Port(port.kind, optional=True, doc=f"{port.doc} ({why})", encoding=port.encoding)


@register
class Downsample(Stage):
    name = "gbuffer.downsample"
    doc = "the G-buffer at half resolution by a depth-aware pick of each 2x2"
    inputs = {"position": GBUFFER_PORTS["position"], "normal": GBUFFER_PORTS["normal"],
              "depth": GBUFFER_PORTS["depth"], "mask": GBUFFER_PORTS["mask"],
              "albedo": _optional(GBUFFER_PORTS["albedo"], "optional"),
              "motion": _optional(MOTION_PORT, "optional")}
    outputs = {"position": GBUFFER_PORTS["position"], "normal": GBUFFER_PORTS["normal"],
               "depth": GBUFFER_PORTS["depth"], "mask": GBUFFER_PORTS["mask"],
               "albedo": _optional(GBUFFER_PORTS["albedo"], "where the input has it"),
               "motion": _optional(MOTION_PORT, "half-resolution pixels; where the input "
                                                "has it")}
    Params = DownsampleParams

    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        """Per full-resolution pixel: its position, normal, depth, mask (32 B; albedo 12 B
        and motion 8 B where connected) read once, a quarter of that written. FLOPs
        estimated from downsample.cl's pick (~10 a 2x2, per input pixel ~3)."""
        inputs = set(inputs or ())
        per = 32 + 12 * ("albedo" in inputs) + 8 * ("motion" in inputs)
        return per_pixel_work(width, height, streamed=per * 1.25, flops_per_pixel=3)

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: DownsampleParams):
        depth = inputs["depth"]
        height, width = depth.shape[:2]
        hw, hh = half_size(width, height)
        albedo, motion = inputs.get("albedo"), inputs.get("motion")
        out = {"position": ctx.alloc((hh, hw, 3)), "normal": ctx.alloc((hh, hw, 3)),
               "depth": ctx.alloc((hh, hw)), "mask": ctx.alloc((hh, hw))}
        if albedo is not None:
            out["albedo"] = ctx.alloc((hh, hw, 3))
        if motion is not None:
            out["motion"] = ctx.alloc((hh, hw, 2))
        kern = ctx.device.kernel(KERNEL_FILE, "downsample_gbuffer", {"PICK": PICKS[params.pick]})
        ctx.launch_image(kern, hw, hh, inputs["position"].device_buffer(ctx),
                         inputs["normal"].device_buffer(ctx),
                         (albedo or inputs["normal"]).device_buffer(ctx),
                         depth.device_buffer(ctx), inputs["mask"].device_buffer(ctx),
                         (motion or depth).device_buffer(ctx),
                         out["position"].buf, out["normal"].buf,
                         out.get("albedo", out["normal"]).buf, out["depth"].buf,
                         out["mask"].buf, out.get("motion", out["depth"]).buf,
                         np.int32(width), np.int32(height), np.int32(hw), np.int32(hh),
                         np.int32(albedo is not None), np.int32(motion is not None),
                         np.float32(params.edge_tolerance))
        return out


def downsample(position, normal, depth, mask, *, albedo=None, motion=None, device=None,
               **params) -> dict:
    """The half-resolution G-buffer: {position, normal, depth, mask[, albedo, motion]} as
    float32 arrays of ceil(H/2) x ceil(W/2) (see `gbuffer.downsample`)."""
    out = run_stage_class(Downsample, {"position": position, "normal": normal, "depth": depth,
                                      "mask": mask, "albedo": albedo, "motion": motion},
                    None, device, params=DownsampleParams(**params))
    return {k: v for k, v in out.items() if not k.startswith("_")}
