"""SAO (low / medium / high) against the seed's SSAO-32, side by side on one OpenCL device.

One G-buffer is rendered (Embree, on the host), then the packaged graphs' AO stages run on
it through `run_stage`, interleaved (SSAO, SAO low, medium, high, SSAO, ...) so that load
from other processes hits them alike. Device times are OpenCL profiling events, median of
--runs after a warm-up round (PoCL compiles each kernel at its first launch); uploads are
not counted. Printed per stage, and as ratios to SSAO-32:
  * AO alone: ssao vs depth_mip + sao (the MIP chain is part of SAO's cost);
  * AO with the packaged denoiser: ssao + bilateral x + y vs depth_mip + sao + sao_blur x + y.
Parameters are the packaged graphs' (graphs/ssao.yaml, graphs/sao.yaml), presets aside.

    python bench/bench_sao.py [--scene demo|sponza|dragon|cornell|PATH] [--size 1280x720]
                              [--runs 10] [--device cpu]
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenes import SCENES, scene_file  # noqa: E402

import clao  # noqa: E402
from clao.api import parse_size  # noqa: E402
from clao.device import get_device  # noqa: E402
from clao.graph.spec import load_graph  # noqa: E402
from clao.scene import load_scene  # noqa: E402
from clao.stages import run_stage  # noqa: E402

PRESETS = ("low", "medium", "high")


def load(name: str):
    if name in SCENES:
        path = scene_file(name)
        if path is None:
            sys.exit(f"scene {name} needs ../shared/scenes, which is absent")
        return load_scene(path)
    return load_scene(name)


def params_of(graph: str) -> dict:
    g = load_graph(graph)
    return {name: p.model_dump() for name, p in g.validated_params().items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--scene", default="demo")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    width, height = parse_size(args.size)
    scene = load(args.scene)
    dev = get_device(args.device)
    res = clao.render(scene, "ssao", device=dev, size=(width, height),
                      outputs=["gbuffer.position", "gbuffer.normal", "gbuffer.depth"])
    gb = {k.split(".")[1]: v for k, v in res.outputs.items()}
    view = dataclasses.replace(scene, width=width, height=height).view
    ssao_p, sao_p = params_of("ssao"), params_of("sao")

    def run_ssao():
        ms = {}
        out = run_stage("ao.ssao", {k: gb[k] for k in ("position", "normal", "depth")},
                        view, dev, node="ssao", **ssao_p["ssao"])
        ms["ao"] = out["_device_ms"]
        src = out["ao"]
        for node in ("blur_x", "blur_y"):
            o = run_stage("filter.bilateral", {"src": src, "depth": gb["depth"]}, view, dev,
                          **ssao_p[node])
            ms[node], src = o["_device_ms"], o["out"]
        return ms

    def run_sao(preset):
        ms = {}
        mip = run_stage("filter.depth_mip", {"depth": gb["depth"]}, view, dev,
                        **sao_p["depth_mip"])
        ms["depth_mip"] = mip["_device_ms"]
        params = dict(sao_p["sao"], preset=preset, samples=None)
        out = run_stage("ao.sao", {"depth": gb["depth"], "mip": mip["mip"]}, view, dev,
                        node="sao", **params)
        ms["ao"] = out["_device_ms"]
        src = out["ao"]
        for node in ("blur_x", "blur_y"):
            o = run_stage("filter.sao_blur", {"src": src, "depth": gb["depth"]}, view, dev,
                          **sao_p[node])
            ms[node], src = o["_device_ms"], o["out"]
        return ms

    variants = {"ssao-32": run_ssao, **{f"sao-{p}": (lambda p=p: run_sao(p)) for p in PRESETS}}
    for fn in variants.values():        # warm-up: program builds, PoCL's first-launch compile
        fn()
    times: dict[str, dict[str, list[float]]] = {v: {} for v in variants}
    for _ in range(args.runs):
        for name, fn in variants.items():
            for stage, ms in fn().items():
                times[name].setdefault(stage, []).append(ms)
    med = {v: {s: statistics.median(x) for s, x in st.items()} for v, st in times.items()}

    print(f"device: {dev.describe()}")
    print(f"scene {scene.name}, {width}x{height}, median of {args.runs} runs after warm-up "
          "(device ms, interleaved)")
    print(f"  {'variant':<12} {'taps':>4} {'depth_mip':>9} {'ao':>9} {'blur_x':>8} "
          f"{'blur_y':>8} {'ao total':>9} {'+denoise':>9}")
    base = med["ssao-32"]
    base_ao = base["ao"]
    base_all = base["ao"] + base["blur_x"] + base["blur_y"]
    for name, m in med.items():
        taps = 32 if name == "ssao-32" else {"low": 8, "medium": 16, "high": 32}[
            name.split("-")[1]]
        ao_total = m.get("depth_mip", 0.0) + m["ao"]
        full = ao_total + m["blur_x"] + m["blur_y"]
        print(f"  {name:<12} {taps:>4} {m.get('depth_mip', 0.0):>9.3f} {m['ao']:>9.3f} "
              f"{m['blur_x']:>8.3f} {m['blur_y']:>8.3f} {ao_total:>9.3f} {full:>9.3f}")
    med_sao = med["sao-medium"]
    ao_ratio = (med_sao["depth_mip"] + med_sao["ao"]) / base_ao
    full_ratio = (med_sao["depth_mip"] + med_sao["ao"] + med_sao["blur_x"]
                  + med_sao["blur_y"]) / base_all
    print(f"ratio SAO-medium / SSAO-32, AO stage (depth_mip + sao vs ssao): {ao_ratio:.3f}")
    print(f"ratio SAO-medium / SSAO-32, with packaged denoisers: {full_ratio:.3f}")
    print("target: both ratios <= 1 (SAO medium no slower than SSAO-32)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
