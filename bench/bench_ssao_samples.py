"""SSAO's time against its sample count on every OpenCL device: the check for a cliff past
64 samples (seen once on PyPI's PoCL 3.0 on a Rocket Lake host). SSAO alone on the demo's
G-buffer at 640x360, device ms (profiling events), median of 5 after one warm-up launch.

    python bench/bench_ssao_samples.py [--samples 32,64,100,128] [--size 640x360]
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics

from clao.core.runner import run_stage_class
from clao.device import all_devices, get_device
from clao.evidence.provenance import cpu_model
from clao.graph.spec import load_graph
from clao.rendering import parse_size, render
from clao.scene import load_scene
from clao.stages.ssao import SSAO


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", default="32,64,100,128")
    ap.add_argument("--size", default="640x360")
    a = ap.parse_args()
    w, h = parse_size(a.size)
    scene = dataclasses.replace(load_scene("demo"), width=w, height=h)
    res = render(scene, load_graph("ssao"),
                 outputs=["gbuffer.position", "gbuffer.normal", "gbuffer.depth"])
    inp = {p: res.outputs[f"gbuffer.{p}"] for p in ("position", "normal", "depth")}
    print(f"CPU {cpu_model()}; demo {w}x{h}")
    for p, d, _, _ in all_devices():
        dev = get_device(f"{p}:{d}")
        for n in (int(s) for s in a.samples.split(",")):
            ts = [run_stage_class(SSAO, inp, res.view, dev, samples=n)["_device_ms"]
                  for _ in range(6)]
            print(f"{dev.describe()}: samples {n:4d}  {statistics.median(ts[1:]):8.2f} ms")


if __name__ == "__main__":
    main()
