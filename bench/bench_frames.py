"""Frames, temporal accumulation and half resolution against their targets, on scenes the
graphs were not tuned on (bench/scenes.py: the Cornell box, the dragon, Sponza, from
../shared/scenes; skipped when absent), each seen through its still camera.

- temporal: `gtao_temporal` (GTAO 1 slice a frame, XeGTAO-high steps, + filter.temporal +
  denoise) after `--frames` still frames, against single-frame GTAO at 8 slices and the same
  3 steps (+ denoise): MAE of `ao` against the cached ray-traced reference over the mask,
  and the per-frame device time of every node after the G-buffer (the temporal graph's
  median over frames 1.., the single frame's median over `--runs`). Target: MAE ratio <= 1.1
  at a time ratio <= 0.3.
- half: `gtao_half` against `gtao` at `--half-size`: the time of every node after the
  G-buffer (downsample and upsample included), median of `--runs`, and MAE. Target: time
  ratio <= 0.35, MAE ratio <= 1.15.
- Each node's median time is printed beside the ratios (only the nodes `ao` needs run:
  no shading).
- flicker: on the still camera, `--flicker-frames` frames of `gtao_temporal` and of the same
  GTAO (1 slice, per-frame noise) + denoise without accumulation: each pixel's temporal
  standard deviation of `ao`, averaged over the mask, over the second half of the frames
  (the sweep's `flicker`: once the accumulation has settled) and, for comparison, over all
  frames (convergence from the first frame included). Target: ratio <= 0.25.

    python bench/bench_frames.py [--scenes cornell,dragon,sponza] [--size 640x360]
        [--half-size 1280x720] [--frames 8] [--flicker-frames 16] [--samples 256]
        [--runs 5] [--device pthread] [--only temporal,half,flicker] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenes import scene_file  # noqa: E402

import clao  # noqa: E402
from clao.device import get_device  # noqa: E402
from clao.evidence.reference import ReferenceCache, ReferenceRequest, get_reference  # noqa: E402
from clao.scene import load_scene  # noqa: E402

RADII = {"cornell": 0.5, "dragon": 3.0, "sponza": 1.5}
GNODE = "gbuffer"


def stage_ms(report: dict) -> dict:
    return {s["node"]: (s["device_ms"] if s["device_ms"] is not None else s["host_ms"])
            for s in report["stages"] if s["node"] != GNODE}


def after_gbuffer_ms(report: dict) -> float:
    return sum(stage_ms(report).values())


def median_stages(reports) -> dict:
    per = [stage_ms(r) for r in reports]
    return {k: float(np.median([p[k] for p in per])) for k in per[0]}


def reference(path: Path, scene, size, radius: float, samples: int, dev):
    req = ReferenceRequest(str(path), 0, tuple(size), "gbuffer.embree", (), radius, samples)
    ref, cached = get_reference(req.with_key(scene), ReferenceCache(), scene=scene)
    return ref, cached


def mae(ao, ref) -> float:
    m = np.asarray(ref.mask) > 0.5
    return float(np.abs(np.asarray(ao, np.float64) - ref.ao)[m].mean())


def timed(scene, graph, dev, size, overrides, runs: int):
    """(median ms after the G-buffer over `runs` renders after a warm-up, last result,
    median ms of each node)."""
    clao.render(scene, graph, device=dev, size=size, overrides=overrides, outputs=["ao"])
    reports, result = [], None
    for _ in range(runs):
        result = clao.render(scene, graph, device=dev, size=size, overrides=overrides,
                             outputs=["ao"])
        reports.append(result.report)
    return (float(np.median([after_gbuffer_ms(r) for r in reports])), result,
            median_stages(reports))


def flicker(frames, mask, start: int = 0) -> float:
    stack = np.stack([np.asarray(f, np.float64) for f in frames[start:]])
    return float(stack.std(0)[mask].mean())


def bench_temporal(name, path, scene, dev, a):
    size = a.size
    r = {"gtao.radius": RADII[name]}
    ref, cached = reference(path, scene, size, RADII[name], a.samples, dev)
    clao.render(scene, "gtao_temporal", device=dev, size=size, overrides=r, outputs=["ao"])
    seq = clao.render(scene, "gtao_temporal", device=dev, size=size, overrides=r,
                      outputs=["ao"], frames=a.frames)
    t_seq = float(np.median([after_gbuffer_ms(f.report) for f in seq.frames[1:]]))
    seq_stages = median_stages([f.report for f in seq.frames[1:]])
    t8, single, single_stages = timed(scene, "gtao", dev, size,
                                      {**r, "gtao.slices": 8, "gtao.steps": 3}, a.runs)
    m_seq, m8 = mae(seq.frames[-1].outputs["ao"], ref), mae(single.outputs["ao"], ref)
    return {"scene": name, "size": f"{size[0]}x{size[1]}", "frames": a.frames,
            "mae_temporal": m_seq, "mae_8_slices": m8, "mae_ratio": m_seq / m8,
            "mae_per_frame": [mae(f.outputs["ao"], ref) for f in seq.frames],
            "ms_temporal_per_frame": t_seq, "ms_8_slices": t8, "time_ratio": t_seq / t8,
            "temporal_stage_ms": seq_stages, "single_stage_ms": single_stages,
            "reference_cached": cached, "reference_samples": a.samples,
            "target_met": m_seq <= 1.1 * m8 and t_seq <= 0.3 * t8}


def bench_half(name, path, scene, dev, a):
    size = a.half_size
    r = {"gtao.radius": RADII[name]}
    ref, cached = reference(path, scene, size, RADII[name], a.samples, dev)
    t_full, full, full_stages = timed(scene, "gtao", dev, size, r, a.runs)
    t_half, half, half_stages = timed(scene, "gtao_half", dev, size, r, a.runs)
    m_full, m_half = mae(full.outputs["ao"], ref), mae(half.outputs["ao"], ref)
    return {"scene": name, "size": f"{size[0]}x{size[1]}", "ms_full": t_full,
            "ms_half": t_half, "time_ratio": t_half / t_full, "mae_full": m_full,
            "mae_half": m_half, "mae_ratio": m_half / m_full, "half_stage_ms": half_stages,
            "full_stage_ms": full_stages,
            "reference_cached": cached, "reference_samples": a.samples,
            "target_met": t_half <= 0.35 * t_full and m_half <= 1.15 * m_full}


def bench_flicker(name, path, scene, dev, a):
    size = a.size
    r = {"gtao.radius": RADII[name]}
    n = a.flicker_frames
    acc = clao.render(scene, "gtao_temporal", device=dev, size=size, overrides=r,
                      outputs=["ao", "gbuffer.mask"], frames=n)
    # the same GTAO without the accumulation: gtao_temporal's estimator (1 slice of 3
    # steps, the plain mean, not normalised), clamped for display as the packaged graph does
    raw = clao.render(scene, "gtao", device=dev, size=size, outputs=["ao"], frames=n,
                      overrides={**r, "gtao.slices": 1, "gtao.steps": 3,
                                 "gtao.normalize": False})
    mask = acc.frames[0].outputs["gbuffer.mask"] > 0
    fa = [f.outputs["ao"] for f in acc.frames]
    fr = [f.outputs["ao"] for f in raw.frames]
    out = {"scene": name, "size": f"{size[0]}x{size[1]}", "frames": n,
           "flicker_temporal": flicker(fa, mask), "flicker_no_accumulation": flicker(fr, mask),
           "flicker_temporal_2nd_half": flicker(fa, mask, n // 2),
           "flicker_no_accumulation_2nd_half": flicker(fr, mask, n // 2)}
    out["ratio"] = out["flicker_temporal"] / out["flicker_no_accumulation"]
    out["ratio_2nd_half"] = out["flicker_temporal_2nd_half"] / \
        out["flicker_no_accumulation_2nd_half"]
    out["target_met"] = out["ratio_2nd_half"] <= 0.25
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", default="cornell,dragon,sponza")
    p.add_argument("--size", default="640x360")
    p.add_argument("--half-size", default="1280x720")
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--flicker-frames", type=int, default=16)
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--device", default=None)
    p.add_argument("--only", default="temporal,half,flicker")
    p.add_argument("--json", default=None)
    a = p.parse_args()
    a.size = tuple(int(x) for x in a.size.split("x"))
    a.half_size = tuple(int(x) for x in a.half_size.split("x"))
    dev = get_device(a.device)
    info = dev.info()
    print(f"device: {info['name']} ({info['platform']}, driver {info['driver']})")
    results = {"device": info, "temporal": [], "half": [], "flicker": []}
    for name in a.scenes.split(","):
        path = scene_file(name)
        if path is None:
            print(f"{name}: skipped (../shared/scenes absent)")
            continue
        scene = load_scene(path)
        for what, fn in (("temporal", bench_temporal), ("half", bench_half),
                         ("flicker", bench_flicker)):
            if what not in a.only.split(","):
                continue
            row = fn(name, path, scene, dev, a)
            results[what].append(row)
            print(what, json.dumps({k: (round(v, 5) if isinstance(v, float) else v)
                                    for k, v in row.items()
                                    if not isinstance(v, list)}), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
