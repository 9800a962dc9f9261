"""The seed pipeline per stage (SSAO-32, bilateral x, bilateral y, Blinn-Phong) on every
OpenCL device, against the float64 numpy reference of the same stages, in one run.

Device times are OpenCL profiling events, median of --runs after a warm-up render (PoCL
compiles each kernel at its first launch). The numpy reference is timed on the same
G-buffer (median of --ref-runs). Uploads are reported apart (transfer ms).

    python bench/bench_seed.py [--scene demo|sponza|PATH] [--size 1280x720] [--runs 10]
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
import zlib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenes import SCENES, scene_file  # noqa: E402

import clao  # noqa: E402
from clao.device import all_devices, get_device  # noqa: E402
from clao.reference.bilateral import bilateral_reference  # noqa: E402
from clao.reference.blinn_phong import blinn_phong_reference  # noqa: E402
from clao.reference.ssao import ssao_reference  # noqa: E402
from clao.scene import load_scene  # noqa: E402
from clao.stages.bilateral import gaussian_weights  # noqa: E402
from clao.stages.blinn_phong import scene_lights  # noqa: E402
from clao.stages.ssao import sample_arrays  # noqa: E402

NODES = ("ssao", "blur_x", "blur_y", "shade")


def load(name: str):
    if name in SCENES:
        path = scene_file(name)
        if path is None:
            sys.exit(f"scene {name} needs ../shared/scenes, which is absent")
        return load_scene(path)
    return load_scene(name)


def time_reference(scene, view, runs):
    r = clao.render(scene, outputs=["gbuffer.position", "gbuffer.normal", "gbuffer.depth",
                                    "gbuffer.albedo", "gbuffer.mask"], device="cpu")
    gb = {k.split(".")[1]: v for k, v in r.outputs.items()}
    graph = clao.graph.spec.load_graph("ssao")
    params = graph.validated_params()
    seed = zlib.crc32(b"0:ssao") & 0x7FFFFFFF
    kernel, noise = sample_arrays(params["ssao"].samples, params["ssao"].noise_size, seed)
    bx, by, sh = params["blur_x"], params["blur_y"], params["shade"]
    lights = scene_lights(scene)
    times = {n: [] for n in NODES}
    for _ in range(runs):
        t = time.perf_counter()
        ao = ssao_reference(gb["position"], gb["normal"], gb["depth"], view, kernel, noise,
                            params["ssao"].radius, params["ssao"].bias)
        times["ssao"].append(time.perf_counter() - t)
        t = time.perf_counter()
        ax = bilateral_reference(ao, gb["depth"], "x", gaussian_weights(bx.radius, bx.sigma),
                                 bx.depth_threshold)
        times["blur_x"].append(time.perf_counter() - t)
        t = time.perf_counter()
        ay = bilateral_reference(ax, gb["depth"], "y", gaussian_weights(by.radius, by.sigma),
                                 by.depth_threshold)
        times["blur_y"].append(time.perf_counter() - t)
        t = time.perf_counter()
        blinn_phong_reference(gb["position"], gb["normal"], gb["albedo"], gb["mask"], ay,
                              lights, ambient=sh.ambient, shininess=sh.shininess,
                              ao_power=sh.ao_power, ao_ambient_only=sh.ao_ambient_only,
                              background=sh.background)
        times["shade"].append(time.perf_counter() - t)
    return {n: statistics.median(v) * 1e3 for n, v in times.items()}


def time_device(scene, dev, runs):
    clao.render(scene, device=dev, outputs=["image"])          # warm-up: builds, compiles
    per = {n: [] for n in NODES}
    transfer, gbuffer = [], []
    for _ in range(runs):
        rep = clao.render(scene, device=dev, outputs=["image"]).report
        for s in rep["stages"]:
            if s["node"] in per:
                per[s["node"]].append(s["device_ms"])
            elif s["node"] == "gbuffer":
                gbuffer.append(s["host_ms"])
        transfer.append(rep["transfer_ms"])
    out = {n: statistics.median(v) for n, v in per.items()}
    return out, statistics.median(transfer), statistics.median(gbuffer)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="demo")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--ref-runs", type=int, default=3)
    ap.add_argument("--no-reference", action="store_true")
    a = ap.parse_args()
    w, h = (int(x) for x in a.size.split("x"))
    scene = dataclasses.replace(load(a.scene), width=w, height=h)
    print(f"seed pipeline on {scene.name} at {w}x{h}; medians of {a.runs} runs after warm-up")
    ref = None if a.no_reference else time_reference(scene, scene.view, a.ref_runs)
    if ref:
        print("numpy float64 reference: " + ", ".join(f"{n} {v:.1f} ms" for n, v in ref.items())
              + f"; total {sum(ref.values()):.1f} ms")
    for pi, di, _, _ in all_devices():
        dev = get_device(f"{pi}:{di}")
        per, transfer, gb_ms = time_device(scene, dev, a.runs)
        total = sum(per.values())
        print(f"\n{dev.describe()}")
        print(f"  {'stage':8s} {'device ms':>10s} {'numpy ms':>10s} {'speed-up':>9s}")
        for n in NODES:
            r = f"{ref[n]:10.1f} {ref[n] / per[n]:8.1f}x" if ref else ""
            print(f"  {n:8s} {per[n]:10.3f} {r}")
        r = f"{sum(ref.values()):10.1f} {sum(ref.values()) / total:8.1f}x" if ref else ""
        print(f"  {'total':8s} {total:10.3f} {r}")
        print(f"  uploads/downloads (transfer ms, apart): {transfer:.3f}; Embree G-buffer "
              f"(host) {gb_ms:.1f} ms")


if __name__ == "__main__":
    main()
