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
compile-time defines or runtime arguments as the schedule says (`loops`), and a work-item
shades `pixels_per_item` pixels of a row (8 in float8 lanes on CPUs, 1 on GPUs; passed as
SLICE_PIXELS_PER_ITEM), so an estimator is written on kernels/lanes.h's vfloat / vint as
the skeleton is, and its kernel stores through SLICE_STORE.

Options every slice method shares, each off by default (and then compiled out: the kernel
is what it was without them), from XeGTAO (Intel's GTAO implementation):

* `mip_offset` (XeGTAO's DepthMIPSamplingOffset, 3.3 there): a tap `off` pixels out reads
  the depth MIP level round(log2(off) - mip_offset), up to `mip_levels` - 1, its position
  rebuilt on the tap's own view ray from that level's depth (no tangent plane: a coarse
  texel has no one normal); level 0 is the full-resolution tap. The chain is the optional
  `mip` input, or built by the node with `filter.depth_mip`'s `reduce: xegtao` (XeGTAO's
  prefilter: each texel a mean of its 2 x 2 weighted towards the farthest depth) at the
  node's radius. On a GPU the coarse levels keep far taps in cache; on these CPUs every tap
  is a gather either way, and the level is read beside level 0 (one more load a tap), so
  it is an accuracy trade, measured in bench/bench_slice_options.py.
* `thin_occluder` (XeGTAO's ThinOccluderCompensation, 0 there): a tap's distance for the
  falloff weight and the radius cut is |(Dx, Dy, (1 + thin_occluder) Dz)|, D = Q - P in view
  space, so taps far in front of (or behind) P along the view axis count less: thin
  occluders in front of P, which the height-field assumption extrudes backwards, darken
  less. GTAO: its falloff weight and cut; HBAO: its W(r) = 1 - r^2/R^2 and cut; VBAO: its
  radius cut only (VBAO's own `thickness`, the slab each sample stands for, is the physical
  form of the same idea: the heuristic shortens the reach of deep taps, the thickness
  bounds what each tap hides; both can be used together).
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
DEFAULT_MIP_LEVELS = 5      # XeGTAO's XE_GTAO_DEPTH_MIP_LEVELS
MIP_INPUT = Port("mip", optional=True, doc="depth MIP chain for far taps (filter.depth_mip, "
                 "read with mip_offset); missing: built by this node (reduce: xegtao)")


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
    thin_occluder: float = param(0.0, ge=0, le=16, allow_inf_nan=False,
                                 description="XeGTAO's ThinOccluderCompensation: a tap's "
                                 "falloff distance counts its view-axis part 1 + this times; "
                                 "0: off")
    mip_offset: float | None = param(None, ge=0, le=16, allow_inf_nan=False,
                                     description="XeGTAO's DepthMIPSamplingOffset: a tap "
                                     "`off` px out reads depth MIP level round(log2(off) - "
                                     "this); none: no MIP")
    mip_levels: int = param(DEFAULT_MIP_LEVELS, ge=2, le=16,
                            description="depth MIP levels read with mip_offset (XeGTAO 5)")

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
    READS_DEPTH2: ClassVar[bool] = False    # an optional `depth2` input (LAYERS 2)
    SIDES: ClassVar[int] = 2
    SPAN: ClassVar[float] = math.pi

    # no tap occludes an open plane (the taps rebuild it exactly, horizon.h), and GTAO and
    # VBAO normalise by the slices' unoccluded measure: 1 up to float32 rounding at full
    # resolution; gtao_half's upsampling leaves a mean 1 - AO of 8e-4 at the image's edges
    open_plane_tolerance = 2e-3
    # the kernels are written in float8 lanes (kernels/slice_kernel.h): SLICE_PIXELS_PER_ITEM
    # pixels of a row a work-item, 8 on CPUs, 1 on SIMT GPUs (clao.core.schedule)
    schedule_knobs = ("local", "loops", "pixels_per_item", "taps")
    inputs = {
        "position": Port("vec3", doc="view-space position, world units"),
        "normal": Port("vec3", doc="view-space unit normal"),
        "depth": Port("scalar", doc="-z of position; +inf at background"),
        "mip": MIP_INPUT,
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
    def tap_bytes(cls, params, inputs=None) -> int:
        """Bytes a tap reads: depth and normal (16), + 4 for the MIP level's depth
        (mip_offset; slice_tap reads it beside level 0) and 4 for depth2 (connected)."""
        return (16 + 4 * int(params.mip_offset is not None)
                + 4 * int(cls.READS_DEPTH2 and inputs is not None and "depth2" in inputs))

    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None) -> Work:
        count, steps = params.slice_steps()
        taps = cls.taps_per_pixel(count, steps)
        return per_pixel_work(width, height, streamed=cls.streamed_bytes(params), taps=taps,
                              tap_bytes=cls.tap_bytes(params, inputs),
                              flops_per_tap=cls.FLOPS_PER_TAP,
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
        defines["SLICE_PIXELS_PER_ITEM"] = ctx.schedule.pixels_per_item
        chain = own_chain = None
        if params.mip_offset is not None:
            chain = inputs.get("mip")
            if chain is None:
                # imported here: resolving a slice stage imports its own module alone
                from .depth_mip import build_depth_mip
                own_chain = chain = build_depth_mip(ctx, depth, params.mip_levels, "xegtao",
                                                    radius=params.radius)
            levels = min(params.mip_levels, chain.levels)
            shapes = chain.level_shapes[:levels]
            info = np.array([chain.level_offsets[:levels], [w for _, w in shapes],
                             [h for h, _ in shapes]], dtype=np.int32)
            defines.update(DEPTH_MIP=1, DEPTH_MIP_LEVELS=levels)
        else:
            info = np.zeros((3, 1), np.int32)
        ibuf, event = ctx.device.upload(info)
        ctx.record_transfer(event)
        depth2 = inputs.get("depth2") if self.READS_DEPTH2 else None
        if depth2 is not None:
            defines["LAYERS"] = 2
        if params.thin_occluder > 0:
            defines["THIN_OCCLUDER"] = 1
        dbuf_depth = depth.device_buffer(ctx)
        packed = None
        if ctx.schedule.taps == "packed":
            # (depth, normal) a texel in one float4: a tap is one 16-byte load
            packed = ctx.alloc((height, width, 4))
            ctx.launch_image(ctx.device.kernel("pack_taps.cl", "pack_taps"), width, height,
                             dbuf_depth, inputs["normal"].device_buffer(ctx), packed.buf,
                             np.int32(width), np.int32(height), one_pixel=True)
            defines["TAP_PACKED"] = 1
        kern = ctx.device.kernel(self.KERNEL_FILE, self.KERNEL,
                                 {**defines, **self.technique_defines(params)})
        _, _, at, t, shx, shy = view.kernel_args()
        extra = self.technique_args(ctx, inputs, params, outputs)
        try:
            ctx.launch_image(kern, width, height,
                             inputs["position"].device_buffer(ctx),
                             inputs["normal"].device_buffer(ctx), dbuf_depth,
                             dbuf, jbuf, out.buf, np.int32(width), np.int32(height), at, t,
                             shx, shy, np.float32(params.radius), *self.rotation(count),
                             np.int32(count), np.int32(steps),
                             chain.device_buffer(ctx) if chain is not None else dbuf_depth,
                             ibuf, mip_scale(params.mip_offset),
                             (depth2 or depth).device_buffer(ctx),
                             np.float32(1.0 + params.thin_occluder),
                             packed.buf if packed is not None else dbuf_depth, *extra)
        finally:
            if own_chain is not None:     # OpenCL keeps it until the kernel is done
                own_chain.release()
            if packed is not None:
                packed.release()
        return outputs


def mip_scale(mip_offset: float | None) -> np.float32:
    """2^(1/2 - mip_offset): floor(log2(off * this)) is round(log2(off) - mip_offset), the
    level XeGTAO's point-filtered MIP read takes (slice_kernel.h); 0 without a MIP."""
    return np.float32(0.0 if mip_offset is None else 2.0 ** (0.5 - mip_offset))


def run_slice(cls: type[SliceStage], position: np.ndarray, normal: np.ndarray,
              depth: np.ndarray, view: View, *, device=None, albedo=None, mip=None,
              depth2=None, **params) -> dict:
    """A slice stage on numpy arrays: `{port: array}` (see `run_stage_class`); `mip` a list
    of levels, `depth2` (H, W) for a stage that reads it."""
    inputs = {"position": position, "normal": normal, "depth": depth}
    if albedo is not None:
        inputs["albedo"] = albedo
    if mip is not None:
        inputs["mip"] = mip
    if depth2 is not None:
        inputs["depth2"] = depth2
    return run_stage_class(cls, inputs, view, device, node=cls.name.split(".")[-1],
                           **params)
