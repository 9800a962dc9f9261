"""`filter.temporal`: temporal accumulation of AO across frames (`kernels/temporal.cl`).

The previous frame's result is reprojected with the G-buffer's motion vectors, rejected at
disocclusions (the previous depth at the reprojected position against the expected depth,
relative `depth_tolerance`, and a normal test), clamped to this frame's neighbourhood
range, and blended with weight 1/n for the new frame, n the per-pixel history length
capped at `max_frames`. The stage declares its `state` (the history it keeps from frame
to frame), so the plan lists it and counts its memory; the frame runner hands it back.
On a single frame, or the first of a sequence, `out` is `src`.
"""
from __future__ import annotations

import numpy as np

from . import register
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import StageParams, param
from ..core.ports import Port
from ..core.stage import Stage
from ..core.work import per_pixel_work
from ..core.runner import run_stage_class

KERNEL_FILE = "temporal.cl"


class TemporalParams(StageParams):
    max_frames: int = param(32, ge=1, le=4096, tune=(4, 64), log=True,
                            description="history length cap: the new frame's weight is "
                            "1/(n+1) up to this many frames, then 1/max_frames")
    depth_tolerance: float = param(0.02, gt=0, le=1, allow_inf_nan=False,
                                   description="relative depth difference beyond which the "
                                   "history is a disocclusion (rejected)")
    normal_threshold: float = param(0.9, ge=-1, le=1, allow_inf_nan=False,
                                    description="least cosine between the history's normal and "
                                    "this frame's (rotated into the previous view)")
    clamp_radius: int = param(1, ge=0, le=3, description="history clamped to the AO range of "
                              "this (2r+1)^2 neighbourhood; 0: no clamp")


STATE = {"ao": Port("scalar", doc="the accumulated AO of the previous frame"),
         "length": Port("scalar", doc="its per-pixel history length"),
         "depth": Port("scalar", doc="the previous frame's depth"),
         "normal": Port("vec3", doc="the previous frame's view-space normal")}


def _f4(row) -> np.ndarray:
    import pyopencl.cltypes as cltypes
    return cltypes.make_float4(*(float(x) for x in row[:4]))


def reprojection_matrix(ctx: RunContext) -> np.ndarray:
    """M = V_prev · V_cur⁻¹ of this frame; the identity where a camera is unknown."""
    from ..reference.motion import previous_from_current
    if ctx.view_matrix is None or ctx.previous_view_matrix is None:
        return np.eye(4)
    return previous_from_current(ctx.view_matrix, ctx.previous_view_matrix)


@register
class Temporal(Stage):
    name = "filter.temporal"
    doc = "temporal accumulation with reprojection, disocclusion tests and clamping"
    inputs = {"src": Port("scalar", doc="this frame's AO"),
              "position": Port("vec3", doc="view-space position"),
              "normal": Port("vec3", doc="view-space unit normal"),
              "depth": Port("scalar", doc="-z of position; +inf at background"),
              "motion": Port("vec2", doc="previous minus current pixel position")}
    outputs = {"out": Port("scalar", doc="accumulated AO; background unchanged"),
               "history_length": Port("scalar", encoding="range",
                                      doc="frames in each pixel's history (0 at background)")}
    Params = TemporalParams
    state = STATE

    @classmethod
    def work(cls, params, width, height, scene=None, inputs=None):
        """Inputs src, position, normal, depth, motion (40 B) and outputs out,
        history_length (8 B) streamed, the new state (ao, length, depth, normal: 24 B)
        written; the history read at its 2x2 bilinear footprint (4 taps of 24 B). The
        neighbourhood clamp's (2r+1)^2 reads of src are coherent (not taps). FLOPs estimated
        from temporal.cl: reprojection ~30, four taps' tests and weights ~15 each, blend and
        clamp ~4 a neighbour."""
        r = int(params.clamp_radius)
        return per_pixel_work(width, height, streamed=40 + 8 + 24, taps=4, tap_bytes=24,
                              flops_per_tap=15, flops_per_pixel=30 + 4 * (2 * r + 1) ** 2,
                              note=f"{(2 * r + 1) ** 2} coherent clamp reads (not taps)")

    @classmethod
    def scratch_bytes(cls, params, width: int, height: int) -> int:
        # this frame's new state beside the previous frame's (both alive in the kernel)
        return 2 * sum(p.nbytes(width, height) for p in STATE.values())

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: TemporalParams):
        src = inputs["src"]
        height, width = src.shape[:2]
        prev = ctx.previous_state()
        has = prev is not None and all(prev.get(k) is not None for k in STATE) and \
            tuple(prev["ao"].shape) == (height, width)
        out, length = ctx.alloc((height, width)), ctx.alloc((height, width))
        state = {"ao": ctx.alloc((height, width)), "length": ctx.alloc((height, width)),
                 "depth": ctx.alloc((height, width)), "normal": ctx.alloc((height, width, 3))}
        m = reprojection_matrix(ctx)
        hist = [prev[k] if has else src for k in ("ao", "length", "depth")] + \
            [prev["normal"] if has else inputs["normal"]]
        kern = ctx.device.kernel(KERNEL_FILE, "temporal_accumulate",
                                 {"CLAMP_RADIUS": params.clamp_radius})
        ctx.launch_image(kern, width, height, src.device_buffer(ctx),
                         inputs["position"].device_buffer(ctx),
                         inputs["normal"].device_buffer(ctx), inputs["depth"].device_buffer(ctx),
                         inputs["motion"].device_buffer(ctx),
                         *(h.device_buffer(ctx) for h in hist), out.buf, length.buf,
                         *(state[k].buf for k in ("ao", "length", "depth", "normal")),
                         np.int32(width), np.int32(height), np.int32(1 if has else 0),
                         np.float32(params.max_frames), np.float32(params.depth_tolerance),
                         np.float32(params.normal_threshold), *(_f4(r) for r in m[:3]))
        ctx.keep_state(state)
        return {"out": out, "history_length": length}


def temporal(src, position, normal, depth, motion, *, history: dict | None = None,
             view_matrix=None, previous_view_matrix=None, device=None, **params):
    """One frame of `filter.temporal` on arrays, without a graph.

    Args:
        src, depth: (H, W); position, normal: (H, W, 3) view space; motion: (H, W, 2).
        history: None (a first frame), or {"ao", "length", "depth", "normal"} arrays of the
            previous frame (its `out`, `history_length`, depth and normal).
        view_matrix, previous_view_matrix: world-to-view 4x4 of this and the previous frame
            (None: the identity reprojection, a still camera).
        **params: `TemporalParams` fields.

    Returns:
        (out, history_length), float32 (H, W) each.
    """
    from ..device import get_device
    from ..core.view import View
    from ..core.checks import check_stage_inputs
    model = TemporalParams(**params)
    arrays = {"src": src, "position": position, "normal": normal, "depth": depth,
              "motion": motion}
    if history is None:
        r = run_stage_class(Temporal, arrays, None, device, params=model)
        return r["out"], r["history_length"]
    dev = get_device(device)
    h, w = np.shape(src)[:2]
    check_stage_inputs(Temporal, arrays, model)
    ctx = RunContext(device=dev, view=View(w, h, 60.0), node="temporal",
                     view_matrix=view_matrix, previous_view_matrix=previous_view_matrix)
    ctx.states["temporal"] = {k: Image.from_host(np.asarray(history[k], np.float32))
                              for k in STATE}
    images = {k: Image.from_host(v) for k, v in arrays.items()}
    res = Temporal().run(ctx, images, model)
    out = {k: v.value(ctx).copy() for k, v in res.items()}
    dev.queue.finish()
    for img in [*images.values(), *res.values(), *ctx.states["temporal"].values()]:
        img.release()
    return out["out"], out["history_length"]
