"""The CPU filters written in float8 lanes (`filter.xegtao_denoise`, `filter.hbao_blur`,
`filter.sao_blur`, `filter.upsample`) against one pixel per work-item, side by side on each
device: each stage alone through `run_stage_class` on fixed random inputs (seed 5) with
`pixels_per_item` forced to 8 and to 1, the two forms interleaved run by run after a
warm-up of each, so that load from other processes falls on both alike; the median of the
kernels' profiling-event times per form and the ratio.

    PYTHONPATH=. python bench/bench_lanes_filters.py [--devices cpu] [--size 1280x720]
        [--runs 15] [--seed-stages]

`--seed-stages` adds the seed pipeline's stages written in lanes, `ao.ssao` (32 taps) and
`shade.blinn_phong`, on the demo scene's G-buffer at the same size.

`cpu` is every CPU device; any P:D spec works.
"""
from __future__ import annotations

import argparse
import statistics

import numpy as np

from clao.core.runner import run_stage_class
from clao.device import all_devices, get_device
from clao.reference.downsample import downsample_reference
from clao.stages.hbao_blur import HBAOBlur
from clao.stages.sao import SAOBlur
from clao.stages.upsample import Upsample
from clao.stages.xegtao_denoise import XeGTAODenoise


def inputs(w: int, h: int) -> dict:
    rng = np.random.default_rng(5)
    depth = rng.uniform(1.0, 4.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.05] = np.inf
    src = rng.random((h, w)).astype(np.float32)
    normal = rng.normal(size=(h, w, 3))
    normal[..., 2] = np.abs(normal[..., 2]) + 1.0
    normal = (normal / np.linalg.norm(normal, axis=-1, keepdims=True)).astype(np.float32)
    g = {"position": np.zeros((h, w, 3), np.float32), "normal": normal, "depth": depth,
         "mask": np.isfinite(depth).astype(np.float32)}
    low = downsample_reference(g)
    low_src = rng.random(low["depth"].shape).astype(np.float32)
    plain = {"src": src, "depth": depth}
    return {
        "xegtao_denoise": (XeGTAODenoise, plain, {}),
        "hbao_blur x": (HBAOBlur, plain, {"axis": "x"}),
        "hbao_blur y": (HBAOBlur, plain, {"axis": "y"}),
        "sao_blur x": (SAOBlur, plain, {"axis": "x"}),
        "sao_blur y": (SAOBlur, plain, {"axis": "y"}),
        "upsample": (Upsample, {"src": low_src, "depth_low": low["depth"].astype(np.float32),
                                "normal_low": low["normal"].astype(np.float32),
                                "depth": depth, "normal": normal}, {}),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--devices", default="cpu")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--seed-stages", action="store_true")
    a = ap.parse_args(argv)
    w, h = (int(v) for v in a.size.lower().split("x"))
    specs = [s.strip() for s in a.devices.split(",")]
    devices = []
    for spec in specs:
        if spec == "cpu":
            devices += [get_device(f"{p}:{d}") for p, d, _, dv in all_devices() if dv.type & 2]
        else:
            devices.append(get_device(spec))
    cases = inputs(w, h)
    view = None
    if a.seed_stages:
        import clao
        from clao.stages.blinn_phong import BlinnPhong
        from clao.stages.ssao import SSAO
        r = clao.render("demo", size=(w, h), device=devices[0],
                        outputs=[f"gbuffer.{p}" for p in ("position", "normal", "albedo",
                                                           "depth", "mask")] + ["ssao.ao"])
        g = {k.split(".")[1]: np.ascontiguousarray(v, np.float32) for k, v in r.outputs.items()}
        view = r.view
        cases["ssao"] = (SSAO, {k: g[k] for k in ("position", "normal", "depth")}, {})
        cases["blinn_phong"] = (BlinnPhong, {**{k: g[k] for k in ("position", "normal",
                                                                  "albedo", "mask")},
                                             "ao": g["ao"]}, {})
    print(f"{w}x{h}, median of {a.runs} runs a form, interleaved after a warm-up")
    print("| device | stage | 8 lanes ms | 1 pixel ms | 1 pixel / 8 lanes |")
    print("|---|---|---:|---:|---:|")
    for dev in devices:
        for name, (cls, ins, params) in cases.items():
            times = {8: [], 1: []}
            for ppi in (8, 1):                                       # warm-up: the builds
                run_stage_class(cls, ins, view, dev, pixels_per_item=ppi, **params)
            for _ in range(a.runs):
                for ppi in (8, 1):
                    out = run_stage_class(cls, ins, view, dev, pixels_per_item=ppi, **params)
                    times[ppi].append(out["_device_ms"])
            m8, m1 = statistics.median(times[8]), statistics.median(times[1])
            print(f"| {dev.info()['name']} ({dev.info()['platform'].split()[0]}) | {name} | "
                  f"{m8:.2f} | {m1:.2f} | {m1 / m8:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
