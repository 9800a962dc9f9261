"""The slice methods' one base: presets, the parameters they share, noise, shape checks and
argument binding for the kernel skeleton `kernels/slice_kernel.h`.

A slice method samples, per pixel, a few slices (planes through the view vector, uniform in
azimuth about it) and a few taps along each, and turns the taps into the slice's
visibility with its own estimator (GTAO's cosine integral, HBAO's sine difference, VBAO's
sector bitmask). A new one is a header with its estimator, a kernel that calls it from the
skeleton's slice loop, a short `SliceStage` subclass naming its presets and extra kernel
arguments, its numpy twin, a graph and a test.

Every kernel of the family takes SLICE_KERNEL_PARAMS first (slice_kernel.h says which),
then the technique's own arguments (`SliceStage.technique_args`). Loop counts are
compile-time defines or runtime arguments as the schedule says (`loops`).
"""
from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np

from ..core.context import RunContext
from ..core.image import Image
from ..core.params import ROLE_AO_RADIUS, ROLE_SEED, StageParams, param
from ..core.ports import Port
from ..core.runner import run_stage_class
from ..core.stage import Stage
from ..core.view import View
from ..core.work import Work, per_pixel_work
from ..reference.noise import slice_directions, step_jitter

QUALITIES = ("low", "medium", "high", "ultra")


class SliceParams(StageParams):
    """What every slice method takes. A subclass sets `PRESETS` ({quality: (count, steps)}),
    `COUNT` (the name of its count parameter: `slices`, or HBAO's `directions`), declares
    that parameter and its `quality` default."""
    PRESETS: ClassVar[dict[str, tuple[int, int]]] = {}
    COUNT: ClassVar[str] = "slices"
    # the search sets the count and steps directly, so a preset beside them would be ignored
    # in every trial; a sweep still steps through the presets (its default grid)
    TUNE_SUPERSEDED: ClassVar[tuple[str, ...]] = ("quality",)

    quality: Literal["low", "medium", "high", "ultra"] = "high"
    # searched on a log scale (taps, and so time, grow with the product count x steps);
    # the bound lies past every front of bench/suite.yaml
    steps: int | None = param(None, ge=1, le=256, tune=(1, 32), log=True,
                              description="taps per side of a slice; overrides the preset")
    radius: float = param(0.5, role=ROLE_AO_RADIUS, gt=0, allow_inf_nan=False,
                          description="occluders farther than this from p are ignored, world units")
    seed: int | None = param(None, role=ROLE_SEED, ge=0,
                             description="own noise seed; default derives from the run's")

    def slice_steps(self) -> tuple[int, int]:
        """(slices or directions, steps): the preset's, each overridden where given."""
        count, steps = self.PRESETS[self.quality]
        return (getattr(self, self.COUNT) or count, self.steps or steps)

    def effective_value(self, name: str):
        if name in (self.COUNT, "steps"):
            return self.slice_steps()[0 if name == self.COUNT else 1]
        return super().effective_value(name)


def preset_doc(presets: dict[str, tuple[int, int]], count: str = "slices",
               steps: str = "steps per side") -> str:
    return f"{count} x {steps}: " + ", ".join(f"{q} {c}x{s}" for q, (c, s) in presets.items())


class SliceStage(Stage):
    """A slice method: the stage's shared `run`. A subclass sets `name`, `doc`, `Params` (a
    `SliceParams`), `KERNEL_FILE`, `KERNEL`, and where they differ `SIDES` (2: a slice has
    two sides; 1: HBAO's directions), `SPAN` (the azimuth the slices cover: pi, or 2 pi for
    one-sided directions), and `technique_defines` / `technique_args`."""
    KERNEL_FILE: ClassVar[str] = ""
    KERNEL: ClassVar[str] = ""
    SIDES: ClassVar[int] = 2
    SPAN: ClassVar[float] = math.pi

    # no tap occludes an open plane (the taps rebuild it exactly, horizon.h), and GTAO and
    # VBAO normalise by the slices' unoccluded measure: 1 up to float32 rounding at full
    # resolution; gtao_half's upsampling leaves a mean 1 - AO of 8e-4 at the image's edges
    open_plane_tolerance = 2e-3
    schedule_knobs = ("local", "loops")
    inputs = {
        "position": Port("vec3", doc="view-space position, world units"),
        "normal": Port("vec3", doc="view-space unit normal"),
        "depth": Port("scalar", doc="-z of position; +inf at background"),
    }
    outputs = {"ao": Port("scalar", doc="accessibility in [0, 1]; 1 at background")}

    # Work (slice_kernel.h, "Work"): 32 B streamed a pixel (position, normal, depth in; ao
    # out); SIDES x count x steps taps, each the tap pixel's depth and normal (16 B: the
    # position is rebuilt from depth, horizon.h); FLOPs counted from the estimator's step
    # body (per tap), its per-slice part (frame, visibility) and the pixel's set-up
    FLOPS_PER_TAP: ClassVar[int] = 0
    FLOPS_PER_SLICE: ClassVar[int] = 0
    FLOPS_PER_PIXEL: ClassVar[int] = 40
    STREAMED_BYTES: ClassVar[int] = 32

    @classmethod
    def taps_per_pixel(cls, count: int, steps: int) -> int:
        return cls.SIDES * int(count) * int(steps)

    @classmethod
    def streamed_bytes(cls, params) -> int:
        """Bytes a pixel streams: STREAMED_BYTES, plus what the technique's options add."""
        return cls.STREAMED_BYTES

    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None) -> Work:
        count, steps = params.slice_steps()
        taps = cls.taps_per_pixel(count, steps)
        return per_pixel_work(width, height, streamed=cls.streamed_bytes(params), taps=taps,
                              tap_bytes=16, flops_per_tap=cls.FLOPS_PER_TAP,
                              flops_per_pixel=cls.FLOPS_PER_PIXEL
                              + cls.FLOPS_PER_SLICE * int(count))

    @classmethod
    def noise_tables(cls, count: int, seed: int,
                     frame: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(dirs (64, 64, count, 2), jitter (64, 64)), float32, as a node with `seed`
        uploads at frame `frame` of a sequence (`clao.reference.noise`: frame 0 is the still
        noise; the kernel reads slice 0 and rotates it: `rotation`)."""
        return (slice_directions(count, seed, full_circle=cls.SPAN > math.pi, frame=frame),
                step_jitter(seed, frame))

    @classmethod
    def rotation(cls, count: int) -> tuple[np.float32, np.float32]:
        """(cos, sin) of the azimuth step between consecutive slices, SPAN / count."""
        a = cls.SPAN / int(count)
        return np.float32(math.cos(a)), np.float32(math.sin(a))

    @classmethod
    def loop_trips(cls, params: SliceParams) -> dict[str, int]:
        count, steps = params.slice_steps()
        return {"slices": count, "steps": steps}

    def technique_defines(self, params) -> dict[str, Any]:
        """Compile-time defines of the technique's own options."""
        return {}

    def technique_args(self, ctx: RunContext, inputs: dict[str, Image], params,
                       outputs: dict[str, Image]) -> list:
        """The kernel arguments after SLICE_KERNEL_PARAMS; may add outputs."""
        return []

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: SliceParams):
        view = ctx.require_view()
        depth = inputs["depth"]
        height, width = depth.shape[:2]
        count, steps = params.slice_steps()
        dirs, jitter = self.noise_tables(count, ctx.seed_for(params), ctx.frame)
        dbuf = Image.from_host(np.ascontiguousarray(dirs[:, :, 0, :])).device_buffer(ctx)
        jbuf = Image.from_host(jitter).device_buffer(ctx)
        out = ctx.alloc((height, width))
        outputs = {"ao": out}
        runtime = not ctx.schedule.unrolled
        defines = ({"SLICE_RUNTIME_LOOPS": 1} if runtime else
                   {"SLICES": count, "STEPS": steps})
        kern = ctx.device.kernel(self.KERNEL_FILE, self.KERNEL,
                                 {**defines, **self.technique_defines(params)})
        _, _, at, t, shx, shy = view.kernel_args()
        extra = self.technique_args(ctx, inputs, params, outputs)
        ctx.launch_image(kern, width, height,
                         inputs["position"].device_buffer(ctx),
                         inputs["normal"].device_buffer(ctx), depth.device_buffer(ctx),
                         dbuf, jbuf, out.buf, np.int32(width), np.int32(height), at, t,
                         shx, shy, np.float32(params.radius), *self.rotation(count),
                         np.int32(count), np.int32(steps), *extra)
        return outputs


def run_slice(cls: type[SliceStage], position: np.ndarray, normal: np.ndarray,
              depth: np.ndarray, view: View, *, device=None, albedo=None, **params) -> dict:
    """A slice stage on numpy arrays: `{port: array}` (see `run_stage_class`)."""
    inputs = {"position": position, "normal": normal, "depth": depth}
    if albedo is not None:
        inputs["albedo"] = albedo
    return run_stage_class(cls, inputs, view, device, node=cls.name.split(".")[-1],
                           **params)
