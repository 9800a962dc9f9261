"""The slice methods' far-step and thickness options against `ao.rtao` (cosine-weighted,
max_distance = radius), raw AO (no denoiser), with device times side by side: GTAO high,
HBAO medium and VBAO high, each as they are, with the depth MIP for far taps (`mip_offset`:
XeGTAO's 3.3 and 1.0, the node building its own `reduce: xegtao` chain, whose time is
counted), with the thin-occluder distance (`thin_occluder` 0.5 and 1.0), and GTAO with the
second depth layer (`depth2`, from gbuffer.embree `layers: 2`); and GTAO with its falloff
off (`gtao-hard`: a hard cut at the radius, as rtao's max_distance) with depth2, the
thin-occluder distance and the MIP.

Scenes: the demo (radius 0.5), bench_accuracy's `thin` (sheets and poles before a wall,
0.5), `poles` (tests/test_slice_options.py's thin poles and rail over a floor, 0.5) and the
dragon (3.0) from ../shared/scenes when present. For every variant the table gives the
median device ms of --runs (after one warm-up), the mean absolute error and the bias (mean
signed error) over the geometry pixels.

    python bench/bench_slice_options.py [--scenes demo,thin,poles,dragon] [--size 320x180]
        [--samples 256] [--runs 5] [--device cpu] [--json FILE]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import thin_scene  # noqa: E402
from scenes import scene_file  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from helpers import POLES  # noqa: E402  (the tests' scene: one thing measured)
from slicebench import median, metrics  # noqa: E402

import clao  # noqa: E402
from clao.device import get_device  # noqa: E402
from clao.graph.spec import graph_from_text  # noqa: E402
from clao.scene import load_scene, scene_from_dict  # noqa: E402
from clao.stages import run_stage  # noqa: E402

RADII = {"demo": 0.5, "thin": 0.5, "poles": 0.5, "dragon": 3.0}
TECHNIQUES = {"gtao": ("ao.gtao", {"quality": "high"}), "hbao": ("ao.hbao", {}),
              "vbao": ("ao.vbao", {"quality": "high"})}
VARIANTS = [("", {}), ("mip3.3", {"mip_offset": 3.3}), ("mip1", {"mip_offset": 1.0}),
            ("thin0.5", {"thin_occluder": 0.5}), ("thin1", {"thin_occluder": 1.0})]
GBUFFER = """
nodes:
  gbuffer: {stage: gbuffer.embree, params: {layers: 2}}
outputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth,
          depth2: gbuffer.depth2, mask: gbuffer.mask}
"""


def layered_gbuffer(scene, size, dev):
    scene = dataclasses.replace(scene, width=size[0], height=size[1])
    res = clao.render(scene, graph_from_text(GBUFFER, "<gbuffer>"), device=dev, seed=0)
    return scene, res.view, dict(res.outputs)


def scene_of(name):
    if name == "thin":
        return thin_scene()
    if name == "poles":
        return scene_from_dict(POLES)
    if name == "demo":
        return load_scene("demo")
    path = scene_file(name)
    return None if path is None else load_scene(path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="demo,thin,poles,dragon")
    ap.add_argument("--size", default="320x180")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    size = tuple(int(x) for x in a.size.lower().split("x"))
    dev = get_device(a.device)
    print(f"device: {dev.describe()}; size {a.size}; rtao {a.samples} spp cosine; raw AO")
    report = {"device": dev.info(), "size": a.size, "scenes": {}}
    for name in a.scenes.split(","):
        src = scene_of(name)
        if src is None:
            print(f"{name}: skipped (../shared/scenes absent)")
            continue
        radius = RADII[name]
        scene, view, gb = layered_gbuffer(src, size, dev)
        base = {k: gb[k] for k in ("position", "normal", "depth")}
        ref = run_stage("ao.rtao", base, view, dev, scene=scene, samples=a.samples,
                        max_distance=radius, seed=1)["ao"]
        todo = []
        for tech, (stage, params) in TECHNIQUES.items():
            for label, extra in VARIANTS:
                todo.append((f"{tech}{'+' + label if label else ''}", stage,
                             {**params, **extra}, base))
            if tech == "gtao":
                deep = {**base, "depth2": gb["depth2"]}
                hard = {**params, "falloff": False}
                todo += [("gtao+depth2", stage, params, deep),
                         ("gtao+depth2+mip3.3", stage, {**params, "mip_offset": 3.3}, deep),
                         # the hard cut: rtao's max_distance, the like-for-like estimator
                         ("gtao-hard", stage, hard, base),
                         ("gtao-hard+depth2", stage, hard, deep),
                         ("gtao-hard+thin1", stage, {**hard, "thin_occluder": 1.0}, base),
                         ("gtao-hard+mip3.3", stage, {**hard, "mip_offset": 3.3}, base)]
        times = {t[0]: [] for t in todo}
        errs = {}
        for r in range(a.runs + 1):
            for label, stage, params, inputs in todo:
                out = run_stage(stage, inputs, view, dev, radius=radius, seed=0, **params)
                if r:
                    times[label].append(out["_device_ms"])
                else:
                    errs[label] = metrics(out["ao"], ref, gb["mask"])
        print(f"\n{name} (radius {radius})")
        print(f"{'variant':<20} {'ms':>8} {'MAE':>8} {'bias':>8}")
        rows = []
        for label, *_ in todo:
            ms = median(times[label])
            e = errs[label]
            rows.append({"variant": label, "ms": ms, **e})
            print(f"{label:<20} {ms:>8.2f} {e['mae']:>8.4f} {e['bias']:>+8.4f}")
        report["scenes"][name] = {"radius": radius, "rows": rows}
    if a.json:
        Path(a.json).write_text(json.dumps(report, indent=1, default=float))
    return report


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
