"""`filter.upsample`: a low-resolution AO back to full resolution by a joint bilateral
upsample guided by depth and normals (`kernels/upsample.cl`): the half-resolution
pipelines' last step (`gtao_half`)."""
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

KERNEL_FILE = "upsample.cl"


class UpsampleParams(StageParams):
    depth_sigma: float = param(0.05, gt=0, le=10, allow_inf_nan=False, tune=(0.005, 0.5),
                               log=True, description="relative depth difference at which a "
                               "low tap's weight halves")
    normal_power: int = param(8, ge=0, le=64, tune=[0, 4, 8, 16],
                              description="exponent of the normal weight max(0, n_low·n)")


@register
class Upsample(Stage):
    name = "filter.upsample"
    doc = "depth- and normal-aware (joint bilateral) upsample of a low-resolution AO"
    inputs = {"src": Port("scalar", resolution="low", doc="low-resolution AO"),
              "depth_low": Port("scalar", resolution="low",
                                doc="its depth (gbuffer.downsample's)"),
              "normal_low": Port("vec3", resolution="low", doc="its view-space normal"),
              "depth": Port("scalar", doc="full-resolution depth; +inf at background"),
              "normal": Port("vec3", doc="full-resolution view-space normal")}
    outputs = {"out": Port("scalar", doc="full-resolution AO; 1 at background")}
    Params = UpsampleParams

    # upsample.cl is written in float8 lanes: UP_PIXELS_PER_ITEM pixels a work-item
    schedule_knobs = ("local", "pixels_per_item")

    @classmethod
    def pixels_per_item_probe(cls):
        """What `pixels_per_item: auto` times on a CPU (clao/core/schedule_probe.py)."""
        im = probe_images()
        return {"src": im["src_low"], "depth_low": im["depth_low"],
                "normal_low": im["normal_low"], "depth": im["depth"],
                "normal": im["normal"]}, [{}]

    time_pixels_per_item = classmethod(time_forms)

    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        """Per full-resolution pixel: depth, normal in and out written (20 B); the 2x2
        low-resolution footprint read as 4 taps of src, depth_low, normal_low (20 B). FLOPs
        estimated from upsample.cl: ~20 a tap (depth and normal weights), ~10 a pixel."""
        return per_pixel_work(width, height, streamed=20, taps=4, tap_bytes=20,
                              flops_per_tap=20, flops_per_pixel=10)

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: UpsampleParams):
        src, depth = inputs["src"], inputs["depth"]
        lh, lw = src.shape[:2]
        height, width = depth.shape[:2]
        out = ctx.alloc((height, width))
        kern = ctx.device.kernel(KERNEL_FILE, "upsample_bilateral",
                                 {"NORMAL_POWER": params.normal_power,
                                  "UP_PIXELS_PER_ITEM": ctx.schedule.pixels_per_item})
        ctx.launch_image(kern, width, height, src.device_buffer(ctx),
                         inputs["depth_low"].device_buffer(ctx),
                         inputs["normal_low"].device_buffer(ctx), depth.device_buffer(ctx),
                         inputs["normal"].device_buffer(ctx), out.buf,
                         np.int32(width), np.int32(height), np.int32(lw), np.int32(lh),
                         np.float32(params.depth_sigma))
        return {"out": out}


def upsample(src, depth_low, normal_low, depth, normal, *, device=None, **params) -> np.ndarray:
    """Full-resolution float32 (H, W) from `src` (h, w) and its `depth_low`/`normal_low`,
    guided by `depth` (H, W) and `normal` (H, W, 3)."""
    out = run_stage_class(Upsample, {"src": src, "depth_low": depth_low,
                                    "normal_low": normal_low, "depth": depth,
                                    "normal": normal}, None, device,
                    params=UpsampleParams(**params))
    return out["out"]
