"""Temporal evidence: a technique over a frame sequence against per-frame ray-traced
references (each from the reference cache, `reference.get_reference`).

Metrics, all over mask pixels (`docs/outputs.md` names the row columns):
- `mae_frames`: the MAE of every frame, the convergence curve; the row's `mae` etc. are the
  last frame's.
- `flicker`: on a still camera, each pixel's standard deviation of AO over the second half
  of the frames (from frame N // 2 on, once an accumulation has settled; every frame when
  N < 4), averaged over the pixels in the mask of every frame (`flicker_reference`: the
  same of the references, their own Monte Carlo noise, the floor a technique is held
  against).
- `temporal_instability`: on a moving camera, the mean |AO_t − warp(AO_{t−1})| over the
  pixels visible in both frames, warp by the true motion (nearest pixel), minus the same for
  the references: how much more the technique changes from frame to frame than truth does.
- `ghosting`: the MAE over pixels disoccluded within the last `GHOST_FRAMES` frames,
  disocclusion decided from the true G-buffers: a pixel is disoccluded at frame t when its
  point, carried into frame t−1 by the true motion, meets no pixel of its bilinear footprint
  there that is foreground and within `DISOCCLUSION_TOLERANCE` (relative) of its expected
  depth (`visible_in_both`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..reference.motion import previous_from_current

GHOST_FRAMES = 4                 # "disoccluded within the last 4 frames"
DISOCCLUSION_TOLERANCE = 0.02    # relative depth difference, as filter.temporal's default


def flicker_start(frames: int) -> int:
    """The first frame flicker is measured over: N // 2 (the settled half), 0 when N < 4."""
    return frames // 2 if frames >= 4 else 0


def visible_in_both(frame: dict, previous: dict, matrix: np.ndarray,
                    tolerance: float = DISOCCLUSION_TOLERANCE):
    """(rows, columns, visible): where each pixel's point lies in the previous frame and
    whether it was visible there, from the true G-buffers (`depth`, `position`, `motion`,
    `mask`). Of the 2x2 previous pixels around the point (its bilinear footprint, as
    `filter.temporal` reads), those with a positive weight whose depth is within `tolerance`
    (relative) of the point's expected depth there pass; the point is visible when one does,
    at the passing pixel of largest weight (a single nearest pixel would call much of a
    grazing floor disoccluded, its depth changing by more than 2 % a pixel)."""
    mv = np.asarray(frame["motion"], np.float64)
    h, w = mv.shape[:2]
    ii, jj = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    x, y = jj + mv[..., 0], ii + mv[..., 1]             # among pixel centres k + 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    p = np.asarray(frame["position"], np.float64)
    expected = -(p @ matrix[2, :3] + matrix[2, 3])
    d_prev_all = np.asarray(previous["depth"], np.float64)
    m_prev_all = np.asarray(previous["mask"]) > 0.5
    here = (np.asarray(frame["mask"]) > 0.5) & (expected > 0)
    best = np.full((h, w), -1.0)
    ci, cj = np.clip(y0, 0, h - 1), np.clip(x0, 0, w - 1)
    for t in range(4):
        tx, ty = x0 + (t & 1), y0 + (t >> 1)
        wt = (fx if t & 1 else 1 - fx) * (fy if t >> 1 else 1 - fy)
        inside = (tx >= 0) & (ty >= 0) & (tx < w) & (ty < h)
        cy, cx = np.clip(ty, 0, h - 1), np.clip(tx, 0, w - 1)
        with np.errstate(invalid="ignore"):
            ok = here & inside & (wt > 0) & m_prev_all[cy, cx] & \
                (np.abs(d_prev_all[cy, cx] - expected) <= tolerance * np.abs(expected))
        take = ok & (wt > best)
        best = np.where(take, wt, best)
        ci, cj = np.where(take, cy, ci), np.where(take, cx, cj)
    return ci, cj, best > 0


def _mae(a, b, m) -> float:
    return float(np.abs(np.asarray(a, np.float64) - b)[m].mean()) if m.any() else float("nan")


@dataclass
class TemporalMetrics:
    mae_frames: list
    flicker: float | None
    flicker_reference: float | None
    temporal_instability: float | None
    ghosting: float | None
    ghost_pixels: int
    still: bool

    def columns(self) -> dict:
        def j(v):
            return None if v is None or not np.isfinite(v) else float(v)
        return {"mae_frames": [j(v) for v in self.mae_frames], "flicker": j(self.flicker),
                "flicker_reference": j(self.flicker_reference),
                "temporal_instability": j(self.temporal_instability),
                "ghosting": j(self.ghosting), "ghost_pixels": int(self.ghost_pixels),
                "camera_still": bool(self.still)}


def temporal_metrics(ao: list, references: list, gbuffers: list, view_matrices: list
                     ) -> TemporalMetrics:
    """The metrics of the module over frames: `ao` and `references` (H, W) per frame,
    `gbuffers` the true {depth, position, motion, mask} per frame, `view_matrices` the
    world-to-view 4x4 of each frame's camera."""
    n = len(ao)
    masks = [np.asarray(g["mask"]) > 0.5 for g in gbuffers]
    mae_frames = [_mae(a, r, m) for a, r, m in zip(ao, references, masks)]
    still = all(np.array_equal(view_matrices[0], v) for v in view_matrices[1:])
    flicker = flicker_ref = instability = None
    if n >= 2 and still:
        common = np.logical_and.reduce(masks)
        first = flicker_start(n)
        if common.any():
            flicker = float(np.std(np.stack(ao[first:]).astype(np.float64),
                                   axis=0)[common].mean())
            flicker_ref = float(np.std(np.stack(references[first:]).astype(np.float64),
                                       axis=0)[common].mean())
    diffs, ghost_err, ghost_px = [], 0.0, 0
    age = np.full(np.shape(ao[0]), GHOST_FRAMES, np.int64)     # frames since disoccluded
    for t in range(1, n):
        m = previous_from_current(view_matrices[t], view_matrices[t - 1])
        ci, cj, ok = visible_in_both(gbuffers[t], gbuffers[t - 1], m)
        age = np.where(ok, age[ci, cj] + 1, 0)
        if not still and ok.any():
            a_t = np.asarray(ao[t], np.float64)
            r_t = np.asarray(references[t], np.float64)
            d_tech = np.abs(a_t - np.asarray(ao[t - 1], np.float64)[ci, cj])[ok].mean()
            d_ref = np.abs(r_t - np.asarray(references[t - 1], np.float64)[ci, cj])[ok].mean()
            diffs.append(d_tech - d_ref)
        ghost = (age < GHOST_FRAMES) & masks[t]
        if ghost.any():
            ghost_err += float(np.abs(np.asarray(ao[t], np.float64) - references[t])[ghost].sum())
            ghost_px += int(ghost.sum())
    if diffs:
        instability = float(np.mean(diffs))
    ghosting = ghost_err / ghost_px if ghost_px else None
    return TemporalMetrics(mae_frames, flicker, flicker_ref, instability, ghosting, ghost_px,
                           still)


# ---- one sweep job over frames ------------------------------------------------------------
@dataclass
class SequenceMeasurement:
    timing: dict                   # the row's timing columns (per-frame device time)
    ao: np.ndarray                 # the last frame's AO
    result: object                 # an `api.Result` of the last frame (its outputs, view)
    scene: object                  # the scene seen through the last frame's camera
    reference: object              # the last frame's `Reference`
    columns: dict                  # the temporal columns of the row
    playback: np.ndarray           # (N, H, 2W) uint8: technique | truth, frame by frame


def frame_request(req, k: int, scene_k):
    """The reference request of frame k: `req` (the sequence's last frame's) at frame k,
    keyed on frame k's camera."""
    import dataclasses
    return dataclasses.replace(req, key="", frame=int(k)).with_key(scene_k)


def measure_sequence(job, scene, graph, dev, last_reference) -> SequenceMeasurement:
    """Render `job.frames` frames of `job` (after one warm-up frame), with each frame's
    reference from the cache (computed and stored where missing; the last frame's is
    `last_reference`, which the sweep looked up), and measure them. The row's time is the
    median over frames 1.. of the device time of every node after the G-buffer (frame 0 has
    no history), with its 95 % interval."""
    from ..rendering import Result, prepare_run, render
    from ..frames import run_frames
    from .intervals import timing_fields
    from .intervals import seed_of
    from ..graph.roles import shading_outputs
    from ..graph.roles import gbuffer_node
    from .reference import ReferenceCache, get_reference
    from ..output import to_png_pixels

    frames = int(job.frames)
    gnode = gbuffer_node(graph)
    gports = [f"{gnode}.{p}" for p in ("depth", "position", "motion", "mask")]
    outputs = list(dict.fromkeys(["ao", *shading_outputs(graph), *gports]))
    overrides = dict(job.overrides)
    render(scene, graph, device=dev, size=job.size, overrides=overrides, outputs=["ao"],
           seed=job.seed)                                  # warm-up: builds, BVH, caches
    prepared = prepare_run(scene, graph, size=job.size, overrides=overrides, outputs=outputs)
    run = run_frames(prepared, dev, seed=job.seed, frames=frames)
    cache = ReferenceCache()
    refs, cached, ref_ms = [], 0, 0.0
    for k, fr in enumerate(run.frames):
        scene_k = prepared.scene.with_frame(k, frames)
        if k == frames - 1:
            refs.append(last_reference)
        else:
            ref, hit = get_reference(frame_request(job.reference, k, scene_k), cache,
                                     scene=scene_k)
            cached += int(hit)
            ref_ms += 0.0 if hit else float(ref.meta.get("ms", 0.0))
            refs.append(ref)
    totals, nodes = [], {}
    for fr in run.frames[1:] if frames > 1 else run.frames:
        total = 0.0
        for s in fr.report["stages"]:
            if s["node"] == gnode:
                continue
            ms = s["device_ms"] if s["device_ms"] is not None else s["host_ms"]
            total += ms
            nodes.setdefault(s["node"], []).append(ms)
        totals.append(total)
    timing = timing_fields(totals, nodes, seed_of(job.id))
    gb = [{p: fr.outputs[f"{gnode}.{p}"] for p in ("depth", "position", "motion", "mask")}
          for fr in run.frames]
    metrics = temporal_metrics([fr.outputs["ao"] for fr in run.frames], [r.ao for r in refs],
                               gb, [fr.camera.view_matrix for fr in run.frames])
    playback = np.stack([np.concatenate([to_png_pixels(fr.outputs["ao"], "unit")[0],
                                         to_png_pixels(r.ao, "unit")[0]], axis=1)
                         for fr, r in zip(run.frames, refs)])
    last = run.frames[-1]
    result = Result(last.outputs, last.report, prepared.plan, last.view)
    columns = {"frames": frames, **metrics.columns(),
               "reference_keys": [r.key for r in refs],
               "frame_references_cached": cached, "frame_references_ms": ref_ms}
    return SequenceMeasurement(timing, np.asarray(last.outputs["ao"], np.float32), result,
                               prepared.scene.with_frame(frames - 1, frames), refs[-1],
                               columns, playback)
