"""`ao.gtao`: ground-truth ambient occlusion (Jimenez et al. 2016), the XeGTAO way.

Per pixel, `slices` slices through the view vector, uniform in azimuth about it; along each,
`steps` taps per side find the two horizons, and the cosine-weighted visibility between them
is integrated in closed form (see `kernels/gtao.cl`). Quality presets (slices x steps per
side; taps per pixel = 2 x slices x steps):

    low 1x2 (4 taps), medium 1x3 (6), high 2x4 (16), ultra 3x8 (48)

Each preset is the best setting on GTAO's front of MAE against PoCL device time over the
tune scenes of bench/suite.yaml at no more than the time of the one it replaced
(bench/bench_suite.py; bench/RESULTS.md, "Presets on the suite's fronts"). XeGTAO's own
(low 1x2, medium 2x2, high 3x3, ultra 9x3) were on that front while one slice's estimate
was the plain mean; with the normalised estimate (below) an open surface reads 1 at any
slice count, so the error left is the horizons', and fewer slices reaching further along
each (more steps) win: 2x4 beats 3x3 in both time and error, 3x8 beats 6x4.

`slices` / `steps` override the preset. AO is the slices' visible measure over their
unoccluded measure (`normalize`, exactly 1 on an open surface at any preset; false: the
mean over slices, which at 1-2 slices spreads around 1 on obliquely seen surfaces and,
clamped, reads them as occluded). `bent_normal: true` also computes the optional
output `bent_normal` (compiled in with -DBENT_NORMAL=1 only then: the plan does not tell a
stage which of its outputs are requested, so the parameter chooses; off, the kernel and
`ao` are exactly as without it). The noise tables come from
`clao.reference.noise` with the node's seed; `GTAO.noise_tables` returns exactly what is
uploaded.

A connected `depth2` (the second layer of a deep G-buffer: gbuffer.embree / raycast
`layers: 2`, or a loaded `depth2` channel) is read as true thickness (Mara et al. 2016,
"Deep G-Buffers for Stable Global Illumination Approximation"): a tap's occluder is the slab
from its front point Q to its back point B on the second layer along Q's view ray, and it
raises the side's horizon only where the horizon so far meets that slab (B at or below it);
where the horizon ray passes behind B, the tap is a floating occluder with free space
beneath, which a single horizon cannot represent, and is not counted. Not connected, the
kernel is today's. Measured (bench/RESULTS.md): it removes the extruded halo of thin poles
and rails, but with a few taps a side it also drops parts of bulky closed bodies whose
nearer, solid base no tap saw (the dragon gets brighter than truth), so no packaged graph
connects it. See `clao.stages.slice_family` for `mip_offset` and `thin_occluder`.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from .. import constants
from ..core.params import param
from ..core.ports import Port
from ..core.view import View
from ..reference.gtao import falloff_coefficients
from . import register
from .slice_family import SliceParams, SliceStage, preset_doc, run_slice

# (slices, steps per side); derived from the suite's front (the module docstring)
PRESETS = {"low": (1, 2), "medium": (1, 3), "high": (2, 4), "ultra": (3, 8)}


class GTAOParams(SliceParams):
    PRESETS = PRESETS
    quality: Literal["low", "medium", "high", "ultra"] = param(
        "high", tune=list(PRESETS), description="preset (from the suite's front): "
        + preset_doc(PRESETS))
    slices: int | None = param(None, ge=1, le=64, tune=(1, 16), log=True,
                                description="slices; overrides the preset")
    falloff: bool = param(True, tune=[True, False],
                          description="XeGTAO's distance falloff; false: a hard cut at radius")
    falloff_range: float = param(0.615, tune=(0.05, 1.0), gt=0, le=1,
                                 description="fraction of radius over which the falloff fades")
    multibounce: bool = param(False, description="Jimenez's multi-bounce fit from albedo "
                              "(needs the albedo input)")
    bent_normal: bool = param(False, description="also output bent_normal (XeGTAO's bent "
                              "normals); off costs nothing")
    normalize: bool = param(True, description="divide by the slices' unoccluded measure, "
                            "so that an open surface reads 1 at any slice count; false: "
                            "XeGTAO's mean over slices (unbiased unclamped, for filter.temporal)")
    clamp_above: bool = param(True, description="clamp AO at 1 (normalize: false); false keeps "
                              "a few slices' estimate above 1 (unbiased), for filter.temporal "
                              "to average")


@register
class GTAO(SliceStage):
    name = "ao.gtao"
    FLOPS_PER_TAP = 50      # slice_tap 35, horizon cosine and falloff 15
    FLOPS_PER_SLICE = 95    # frame 25, two acos and slice arcs 50, the open arc 20

    @classmethod
    def streamed_bytes(cls, params) -> int:
        # + the albedo read (multibounce) and the bent normal written (bent_normal)
        return cls.STREAMED_BYTES + 12 * int(params.multibounce) + 12 * int(params.bent_normal)
    doc = "ground-truth AO (Jimenez 2016; XeGTAO presets), cosine-weighted, background 1"
    KERNEL_FILE, KERNEL = "gtao.cl", "gtao"
    READS_DEPTH2 = True
    inputs = {**SliceStage.inputs,
              "albedo": Port("vec3", optional=True, doc="linear albedo, for multibounce"),
              "depth2": Port("scalar", optional=True, doc="second depth layer (+inf where "
                             "none): a tap counts only where the horizon meets its slab")}
    outputs = {**SliceStage.outputs,
               "bent_normal": Port("vec3", optional=True, encoding="normal",
                                   doc="view-space unit bent normal; 0 at background; "
                                   "only with bent_normal: true")}
    Params = GTAOParams

    @classmethod
    def required_inputs(cls, params: GTAOParams) -> dict[str, str]:
        return {"albedo": "multibounce"} if params.multibounce else {}

    def technique_defines(self, params: GTAOParams) -> dict:
        return {"FALLOFF": int(params.falloff), "NORMALIZE": int(params.normalize),
                "MULTIBOUNCE": int(params.multibounce),
                "BENT_NORMAL": int(params.bent_normal),
                **constants.kernel_defines("GTAO_MIN_PX"),
                **({} if params.clamp_above else {"CLAMP_ABOVE": 0})}

    def technique_args(self, ctx, inputs, params: GTAOParams, outputs) -> list:
        ao = outputs["ao"]
        if params.bent_normal:
            outputs["bent_normal"] = ctx.alloc(ao.shape + (3,))
        albedo = inputs.get("albedo") if params.multibounce else None
        mul, add = falloff_coefficients(params.radius, params.falloff, params.falloff_range)
        return [(albedo or inputs["normal"]).device_buffer(ctx),
                outputs.get("bent_normal", ao).buf, np.float32(mul), np.float32(add)]


def gtao(position: np.ndarray, normal: np.ndarray, depth: np.ndarray, view: View, *,
         albedo: np.ndarray | None = None, device=None, **params):
    """GTAO of a G-buffer.

    Args:
        position, normal: view-space (H, W, 3); depth: -z, +inf at background, (H, W).
        view: the camera (`clao.stages.View`).
        albedo: (H, W, 3), used with `multibounce=True`.
        device: a `Device`, spec string or None.
        **params: `GTAOParams` fields (quality, slices, steps, radius, falloff, seed, ...),
            and schedule knobs (`loops="runtime"`).

    Returns:
        Accessibility in [0, 1], float32 (H, W); exactly 1 at background. With
        `bent_normal=True`, (ao, bent normal (H, W, 3)).
    """
    out = run_slice(GTAO, position, normal, depth, view, device=device, albedo=albedo,
                    **params)
    if params.get("bent_normal"):
        return out["ao"], out["bent_normal"]
    return out["ao"]
