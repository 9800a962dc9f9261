"""How a stage's kernels are launched on a device, apart from what they compute (Halide's
algorithm / schedule split): the work-group shape, pixels per work-item, whether the grid is
padded, whether loop counts are compiled in or passed at run time, and the BVH width.

One place picks: `choose_schedule(stage, params, device, forced)`, from the device's
reported properties (never its name) and the knobs the stage declares
(`Stage.schedule_knobs`). The runner calls it before the stage runs and records the result
in report.json (`schedule`); a stage reads `ctx.schedule`. Any knob can be forced without
touching a kernel: per node as a parameter (`--set ssao.pixels_per_item=1`, the old spelling,
kept), or for a whole run (`clao bench --schedule local=8x8`), so bench compares schedules
side by side.

Knobs:
    local            work-group shape (columns x rows), default 16x8: 128 work-items, a
                     multiple of a warp (32) and of a CPU vector (4-16 floats), and wide rows
                     so that a work-group reads contiguous memory; 32x8 on scalar (SIMT)
                     GPUs, where it measured faster (LOCAL_2D_SIMT), except for the BVH
                     tracers, not measured there.
    pixels_per_item  pixels of one row per work-item (kernels written in float8 lanes:
                     ssao.cl, blinn_phong.cl, and the slice methods' gtao.cl, vbao.cl,
                     hbao.cl through slice_kernel.h): 8 where work-items have SIMD lanes of their
                     own (CPUs: native float vector width >= 4), 1 on SIMT GPUs (width 1),
                     where a float8 is eight serial lanes and 8x fewer work-items. A
                     stage may name another count for SIMD devices whose compiler
                     vectorises across work-items itself (they report a preferred float
                     vector width of 1: Intel's CPU runtime), where its one-pixel form
                     measured faster (`Stage.pixels_per_item_implicit`: VBAO). Where the
                     better form hangs on the CPU model's compiler (the filters in lanes:
                     xegtao_denoise, hbao_blur, sao_blur, upsample), a stage declares
                     `time_pixels_per_item` and `auto` times both forms once per device
                     (clao/core/schedule_probe.py, cached).
    loops            "unrolled" (trip counts are compile-time defines: the loops unroll,
                     PoCL vectorises across work-items) or "runtime" (kernel arguments: one
                     program serves every count, and a large count does not cost a 10 s
                     build, but PoCL no longer vectorises across work-items). Unrolled up
                     to UNROLL_MAX_TRIPS, runtime beyond.
    bvh              the tracers' BVH width: "wide" (4-wide, bvh4.h: float4 node tests, for
                     SIMD work-items) or "binary" (bvh.h: Aila and Laine's traversal, for
                     scalar SIMT work-items); same threshold as pixels_per_item.
    taps             how the slice methods' taps read the G-buffer: "planar" (the depth and
                     normal arrays, four scalar loads a tap) or "packed" (the node first
                     packs each pixel's (depth, normal) into one float4, so a tap is one
                     16-byte load from one cache sector: what a SIMT GPU, bound by its
                     cache's sector rate on scattered taps, may want); auto: planar where
                     work-items have SIMD lanes (CPUs: the taps are scalar loads either
                     way and the packing pass would only add a stream), and on SIMT GPUs
                     the form the stage declares measured faster (`Stage.simt_taps`,
                     default planar): HBAO packed (0.107 -> 0.092 ms at 1080p on an H200,
                     packing included), GTAO and VBAO planar (packed 3 % and 7 % slower:
                     the packing pass costs more than their taps save).
    padded           "auto": the grid is padded up to the work-group where the image is not a
                     multiple of it, and only then do kernels compiled with CLAO_PADDED_GRID
                     bounds-check (an exact grid has no masked loads); "always" keeps the
                     bounds test on an exact grid too (to compare the two forms). Recorded in
                     every report (`padded`: whether the grid was padded).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable

LOCAL_2D = (16, 8)
#: Scalar (SIMT) GPUs: 32x8, a warp per row. Measured side by side at 1920x1080 on an NVIDIA
#: H200 (bench/gpu_session.sh PART=3): GTAO 3x3 0.302 ms against 16x8's 0.340, SSAO-32
#: 0.235 against 0.245, HBAO and VBAO unchanged; 8x8, 32x4 and 8x16 no better than 16x8.
LOCAL_2D_SIMT = (32, 8)
#: SIMD width (native float vector width) from which a work-item has lanes of its own.
SIMD_MIN_VECTOR_WIDTH = 4
SIMD_PIXELS_PER_ITEM = 8           # float8 lanes (kernels/lanes.h)
PIXELS_PER_ITEM_CHOICES = (1, SIMD_PIXELS_PER_ITEM)
#: Loops with at most this many trips compile unrolled; longer ones take runtime counts
#: (builds of 24 slices x 96 steps unrolled took 10-15 s on PoCL).
UNROLL_MAX_TRIPS = 16


def _parse_local(value) -> tuple[int, int]:
    if isinstance(value, str):
        parts = value.lower().split("x")
    elif isinstance(value, (list, tuple)):
        parts = list(value)
    else:
        parts = []
    try:
        wx, wy = (int(p) for p in parts)
    except (TypeError, ValueError):
        raise ValueError(f"local {value!r}: expected COLUMNSxROWS, e.g. 16x8") from None
    if not (1 <= wx <= 1024 and 1 <= wy <= 1024):
        raise ValueError(f"local {value!r}: each side in 1..1024")
    return wx, wy


def _parse_pixels(value):
    if value == "auto":
        return value
    if isinstance(value, bool) or not isinstance(value, int) or value not in \
            PIXELS_PER_ITEM_CHOICES:
        raise ValueError(f"pixels_per_item {value!r}: one of auto, "
                         f"{', '.join(map(str, PIXELS_PER_ITEM_CHOICES))}")
    return value


def _choice(name: str, choices: tuple[str, ...]) -> Callable[[Any], str]:
    def parse(value):
        if value not in choices:
            raise ValueError(f"{name} {value!r}: one of {', '.join(choices)}")
        return value
    return parse


#: knob -> (parser of a forced value, one line for docs and errors)
KNOBS: dict[str, tuple[Callable[[Any], Any], str]] = {
    "local": (_parse_local, "work-group shape COLUMNSxROWS (default 16x8)"),
    "pixels_per_item": (_parse_pixels, "pixels of one row per work-item: auto (8 where the "
                        f"device's native float vector width is >= {SIMD_MIN_VECTOR_WIDTH}, "
                        "CPUs; else 1, GPUs), 1 or 8"),
    "loops": (_choice("loops", ("auto", "unrolled", "runtime")),
              f"auto (unrolled up to {UNROLL_MAX_TRIPS} trips, runtime beyond), unrolled, "
              "or runtime"),
    "padded": (_choice("padded", ("auto", "always")),
               "auto (a bounds test only where the grid is padded) or always"),
    "bvh": (_choice("bvh", ("auto", "binary", "wide")),
            "BVH width: auto (wide on SIMD work-items, binary on SIMT), binary or wide"),
    "taps": (_choice("taps", ("auto", "planar", "packed")),
             "slice taps' reads: auto (planar on SIMD; on SIMT GPUs the stage's measured "
             "choice), planar (depth and normal arrays) or packed (one (depth, normal) "
             "float4 a texel)"),
}


@dataclass(frozen=True)
class Schedule:
    """One stage's launch on one device. Knobs the stage does not have are None (a host
    stage has none)."""
    local: tuple[int, int] | None = LOCAL_2D
    pixels_per_item: int | None = None
    loops: str | None = None
    bvh: str | None = None
    taps: str | None = None            # "planar" or "packed", for stages with the knob
    padded: str | None = None          # "auto" or "always", for stages with the knob
    why: dict[str, str] = field(default_factory=dict, compare=False)

    def grid(self, width: int, height: int) -> tuple[tuple[int, int], bool]:
        """(global size, padded) for a width x height image: one work-item per
        `pixels_per_item` pixels of a row, rounded up to the work-group."""
        lx, ly = self.local or LOCAL_2D
        cols = -(-int(width) // (self.pixels_per_item or 1))
        gx, gy = -(-cols // lx) * lx, -(-int(height) // ly) * ly
        padded = (gx, gy) != (cols, int(height)) or self.padded == "always"
        return (gx, gy), padded

    @property
    def unrolled(self) -> bool:
        return self.loops != "runtime"

    def report(self, width: int | None = None, height: int | None = None) -> dict:
        if self.local is None:
            return {}
        out: dict[str, Any] = {"local": list(self.local)}
        for knob in ("pixels_per_item", "loops", "bvh", "taps"):
            value = getattr(self, knob)
            if value is not None:
                out[knob] = value
        if width is not None and height is not None:
            out["padded"] = self.grid(width, height)[1]
        if self.why:
            out["why"] = dict(self.why)
        return out


def global_2d(width: int, height: int, local=LOCAL_2D) -> tuple[int, int]:
    """The global size of a 2-D launch over width x height: each side rounded up to the
    work-group's (at least 1)."""
    return (-(-max(int(width), 1) // local[0]) * local[0],
            -(-max(int(height), 1) // local[1]) * local[1])


def simd_lanes(cl_device) -> tuple[bool, str]:
    """(work-items have SIMD lanes of their own, why), from the native float vector width."""
    width = int(getattr(cl_device, "native_vector_width_float", 1) or 1)
    if width >= SIMD_MIN_VECTOR_WIDTH:
        return True, f"native float vector width {width} >= {SIMD_MIN_VECTOR_WIDTH}: SIMD " \
                     "work-items"
    return False, f"native float vector width {width} < {SIMD_MIN_VECTOR_WIDTH}: scalar " \
                  "(SIMT) work-items"


def implicit_vectoriser(cl_device) -> tuple[bool, str]:
    """(the device's compiler vectorises one-pixel work-items across work-items itself, why),
    from its preferred float vector width: 1 on a device with SIMD lanes says that scalar
    code per work-item is what it wants (Intel's CPU runtime packs 16 work-items into one
    AVX-512 register); PoCL reports its native width there."""
    width = getattr(cl_device, "preferred_vector_width_float", None)
    if width is None:
        return False, "no preferred float vector width reported"
    return int(width) == 1, f"preferred float vector width {int(width)}"


def parse_forced(values: dict[str, Any]) -> dict[str, Any]:
    """Forced knob values checked and normalised (ValueError naming the knob)."""
    out = {}
    for knob, value in values.items():
        if knob not in KNOBS:
            raise ValueError(f"no schedule knob {knob!r}; knobs: {', '.join(KNOBS)}")
        out[knob] = KNOBS[knob][0](value)
    return out


def split_schedule(stage_cls, values: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(parameters, forced schedule) of a node's raw parameter values: keys that are
    schedule knobs of the stage (`pixels_per_item`, `bvh`, ...) leave the parameters."""
    knobs = set(getattr(stage_cls, "schedule_knobs", ()))
    params = {k: v for k, v in values.items() if k not in knobs}
    forced = parse_forced({k: v for k, v in values.items() if k in knobs})
    return params, forced


def _fits(cl_device, local) -> bool:
    """Whether `cl_device` runs work-groups of shape `local` (x, y) at all."""
    try:
        dims = list(cl_device.max_work_item_sizes)
        return local[0] * local[1] <= int(cl_device.max_work_group_size) and \
            local[0] <= dims[0] and local[1] <= dims[1]
    except Exception:                          # a device object without the queries
        return False


def choose_schedule(stage_cls, params, device, forced: dict[str, Any] | None = None) -> Schedule:
    """The schedule of `stage_cls` with `params` on `device` (a clao Device; None: the
    defaults of a device with SIMD lanes). `forced` knobs the stage does not have are
    ignored (a run-wide `--schedule` applies where it can)."""
    knobs = tuple(getattr(stage_cls, "schedule_knobs", ()))
    forced = {k: v for k, v in (forced or {}).items() if k in knobs or k == "local"}
    cl_device = getattr(device, "cl_device", None)
    simd, simd_why = simd_lanes(cl_device) if cl_device is not None else (True, "no device")
    why: dict[str, str] = {}
    if "local" in forced:
        local = forced["local"]
        why["local"] = "forced"
    elif not simd and "bvh" not in knobs and _fits(cl_device, LOCAL_2D_SIMT):
        # (the tracers keep 16x8: their traversal's registers per work-item were not
        # measured at 256 work-items a group)
        local = LOCAL_2D_SIMT
        why["local"] = simd_why
    else:
        local = LOCAL_2D
    schedule = Schedule(local=tuple(local) if "local" in knobs else None)
    if "pixels_per_item" in knobs:
        want = forced.get("pixels_per_item", "auto")
        n = want if want != "auto" else (SIMD_PIXELS_PER_ITEM if simd else 1)
        why["pixels_per_item"] = "forced" if want != "auto" else simd_why
        own = getattr(stage_cls, "pixels_per_item_implicit", None)
        if want == "auto" and simd and own is not None and cl_device is not None:
            implicit, implicit_why = implicit_vectoriser(cl_device)
            if implicit:
                n = own
                why["pixels_per_item"] = f"{simd_why}; {implicit_why}: the compiler " \
                    f"vectorises across work-items, where this stage's {own}-pixel form " \
                    "measured faster"
        probe = getattr(stage_cls, "time_pixels_per_item", None)
        if want == "auto" and simd and probe is not None and cl_device is not None:
            # the better form hangs on the CPU's compiler cost model: timed once per device
            from .schedule_probe import measured_pixels_per_item
            n, probe_why = measured_pixels_per_item(stage_cls, device, SIMD_PIXELS_PER_ITEM)
            why["pixels_per_item"] = f"{simd_why}; {probe_why}"
        schedule = replace(schedule, pixels_per_item=int(n))
    if "bvh" in knobs:
        want = forced.get("bvh", "auto")
        why["bvh"] = "forced" if want != "auto" else simd_why
        schedule = replace(schedule, bvh=want if want != "auto" else ("wide" if simd else
                                                                       "binary"))
    if "taps" in knobs:
        want = forced.get("taps", "auto")
        if want != "auto":
            why["taps"] = "forced"
        elif simd:
            want, why["taps"] = "planar", simd_why
        else:
            want = getattr(stage_cls, "simt_taps", "planar")
            why["taps"] = f"{simd_why}; this stage's {want} taps measured faster there"
        schedule = replace(schedule, taps=want)
    if "padded" in knobs:
        want = forced.get("padded", "auto")
        if want != "auto":
            why["padded"] = "forced"
        schedule = replace(schedule, padded=want)
    if "loops" in knobs:
        want = forced.get("loops", "auto")
        trips = max(stage_cls.loop_trips(params).values(), default=0)
        if want == "auto":
            want = "unrolled" if trips <= UNROLL_MAX_TRIPS else "runtime"
            why["loops"] = f"longest loop {trips} trips " + \
                ("<=" if want == "unrolled" else ">") + f" {UNROLL_MAX_TRIPS}"
        else:
            why["loops"] = "forced"
        schedule = replace(schedule, loops=want)
    return replace(schedule, why=why)
