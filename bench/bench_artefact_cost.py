"""The device time the artefact fixes cost, side by side in one run: SSAO's depth tests
`nearest` (the seed's) and `gradient` (the default), GTAO-high and VBAO-high with and without
`normalize`, on the demo G-buffer at 640x360, every device; medians of --runs after a
warm-up, the cases interleaved (forwards and backwards in turn).

    python bench/bench_artefact_cost.py [--runs 7] [--devices 0:0,1:0]
"""
from __future__ import annotations

import argparse
import statistics

import clao
from clao.device import all_devices, select_device
from clao.scene import load_scene
from clao.stages import run_stage

CASES = [("ssao-32 nearest", "ao.ssao", {"depth_test": "nearest"}),
         ("ssao-32 gradient", "ao.ssao", {"depth_test": "gradient"}),
         ("gtao-high plain mean", "ao.gtao", {"quality": "high", "normalize": False}),
         ("gtao-high normalize", "ao.gtao", {"quality": "high"}),
         ("vbao-high plain mean", "ao.vbao", {"quality": "high", "normalize": False}),
         ("vbao-high normalize", "ao.vbao", {"quality": "high"})]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--devices", default="")
    a = ap.parse_args(argv)
    specs = a.devices.split(",") if a.devices else [f"{p}:{d}" for p, d, _, _ in all_devices()]
    ports = ("position", "normal", "depth")
    res = clao.render("demo", "ssao", outputs=[f"gbuffer.{p}" for p in ports], seed=0)
    gb = {p: res.outputs[f"gbuffer.{p}"] for p in ports}
    view = load_scene("demo").view
    for spec in specs:
        dev = select_device(spec)
        times = {label: [] for label, _, _ in CASES}
        for _, stage, params in CASES:                       # warm-up (and the build)
            run_stage(stage, gb, view, dev, seed=0, **params)
        for r in range(a.runs):
            for label, stage, params in (CASES if r % 2 == 0 else CASES[::-1]):
                times[label].append(run_stage(stage, gb, view, dev, seed=0,
                                              **params)["_device_ms"])
        print(f"{spec} {dev.info()['platform']} / {dev.name}")
        for label, t in times.items():
            print(f"  {label}: median {statistics.median(t):.1f} ms "
                  f"(rounds {min(t):.1f}-{max(t):.1f})")


if __name__ == "__main__":
    main()
