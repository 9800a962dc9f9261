"""The seed pipeline per stage (SSAO-32, bilateral x, bilateral y, Blinn-Phong) on every
OpenCL device, beside two yardsticks measured in the same run on the same device: the naive
kernel of the same stage (`bench/naive/`, written plainly, no vectoriser tuning) and the
float64 numpy reference of the same stage (`clao/reference/`).

The ratios tell a reader on any machine whether the kernels run as they should: on PoCL
the tuned kernels should be several times faster than the naive ones, and the whole
post-G-buffer pipeline at least 20x numpy. Every CPU row names the CPU model, the CPU
that PoCL's LLVM compiles for, and the PoCL version.

Device times are OpenCL profiling events, median of --runs after a warm-up render (PoCL
compiles each kernel at its first launch); the naive kernels are timed the same way on the
same G-buffer. numpy is timed on that G-buffer too (median of --ref-runs). Uploads are
reported apart (transfer ms).

SSAO and Blinn-Phong pick their pixels per work-item per device (1 or 8, the schedule:
clao/core/schedule.py);
the choice and its reason are printed per stage. `--pixels-per-item auto,1,8` times several
strategies side by side in one run (renders interleaved, run by run), e.g. on a GPU:

    python bench/bench_seed.py --devices gpu --size 1920x1080 --no-naive --no-reference \
                               --pixels-per-item 1,8

    python bench/bench_seed.py [--scene demo|sponza|PATH] [--size 1280x720] [--runs 10]
                               [--devices cpu,gpu] [--pixels-per-item auto|1|8[,...]]
                               [--json out.json]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import statistics
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from scenes import SCENES, scene_file  # noqa: E402

import clao  # noqa: E402
from clao.core.schedule import LOCAL_2D, global_2d  # noqa: E402
from clao.device import all_devices, get_device  # noqa: E402
from clao.evidence.provenance import cpu_model  # noqa: E402
from clao.reference.bilateral import bilateral_reference  # noqa: E402
from clao.reference.blinn_phong import blinn_phong_reference  # noqa: E402
from clao.reference.ssao import ssao_reference  # noqa: E402
from clao.scene import load_scene  # noqa: E402
from clao.stages.bilateral import gaussian_weights  # noqa: E402
from clao.stages.blinn_phong import scene_lights  # noqa: E402
from clao.stages.ssao import sample_arrays  # noqa: E402

NODES = ("ssao", "blur_x", "blur_y", "shade")
STRATEGY_NODES = ("ssao", "shade")          # the stages with a pixels_per_item parameter
NAIVE_DIR = HERE / "naive"
GBUFFER = ["gbuffer.position", "gbuffer.normal", "gbuffer.depth", "gbuffer.albedo",
           "gbuffer.mask"]

_LLVM_CPU_PROBE = r"""
import sys, pyopencl as cl
d = cl.get_platforms()[int(sys.argv[1])].get_devices()[int(sys.argv[2])]
cl.Program(cl.Context([d]), "__kernel void k(__global float* a) { a[0] = 1.0f; }").build()
"""


def pocl_llvm_cpu(pi: int, di: int) -> str:
    """The CPU name PoCL's LLVM compiles kernels for (`-target-cpu` in its debug log)."""
    env = dict(os.environ, POCL_DEBUG="llvm", POCL_KERNEL_CACHE="0")
    try:
        out = subprocess.run([sys.executable, "-c", _LLVM_CPU_PROBE, str(pi), str(di)], env=env,
                             capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    m = re.search(r"-target-cpu (\S+)", out.stdout + out.stderr)
    return m.group(1) if m else "unknown"


def device_facts(dev, pi: int, di: int) -> dict:
    d = dev.cl_device
    facts = {"device": dev.name, "type": dev.type, "platform": d.platform.name.strip(),
             "platform_version": d.platform.version.strip(),
             "driver": d.driver_version.strip(), "compute_units": int(d.max_compute_units)}
    if "pocl" in facts["platform"].lower() or "pocl" in facts["platform_version"].lower():
        facts["cpu_model"] = cpu_model()
        facts["llvm_cpu"] = pocl_llvm_cpu(pi, di)
        m = re.search(r"PoCL (\S+)", facts["platform_version"])
        facts["pocl_version"] = m.group(1) if m else facts["platform_version"]
    elif dev.type == "CPU":
        facts["cpu_model"] = cpu_model()
    return facts


def load(name: str):
    if name in SCENES:
        path = scene_file(name)
        if path is None:
            sys.exit(f"scene {name} needs ../shared/scenes, which is absent")
        return load_scene(path)
    return load_scene(name)


def pipeline_inputs(scene):
    """The G-buffer (host arrays), the graph's stage parameters, the SSAO arrays, lights."""
    r = clao.render(scene, outputs=GBUFFER, device="cpu")
    gb = {k.split(".")[1]: np.ascontiguousarray(v, np.float32) for k, v in r.outputs.items()}
    params = clao.graph.spec.load_graph("ssao").validated_params()
    seed = zlib.crc32(b"0:ssao") & 0x7FFFFFFF     # the seed `clao render` gives node ssao
    kernel, noise = sample_arrays(params["ssao"].samples, params["ssao"].noise_size, seed)
    return gb, params, kernel, noise, scene_lights(scene)


def time_reference(gb, params, kernel, noise, lights, view, runs):
    bx, by, sh, ss = params["blur_x"], params["blur_y"], params["shade"], params["ssao"]
    times = {n: [] for n in NODES}
    for _ in range(runs):
        t = time.perf_counter()
        ao = ssao_reference(gb["position"], gb["normal"], gb["depth"], view, kernel, noise,
                            ss.radius, ss.bias)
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


def strategy_overrides(pixels_per_item: str) -> dict:
    """Graph overrides forcing `pixels_per_item` ("auto", "1" or "8") on SSAO and shading."""
    if pixels_per_item == "auto":
        return {}
    return {f"{n}.pixels_per_item": int(pixels_per_item) for n in STRATEGY_NODES}


def time_device(scene, dev, runs, strategies=("auto",)):
    """Per strategy: (median device ms per stage, transfer ms, G-buffer host ms, the
    strategy each stage reported). The strategies' renders alternate run by run, so that
    a noisy machine slows them alike."""
    for st in strategies:                                       # warm-up: builds, compiles
        clao.render(scene, device=dev, outputs=["image"], overrides=strategy_overrides(st))
    per = {st: {n: [] for n in NODES} for st in strategies}
    transfer = {st: [] for st in strategies}
    gbuffer = {st: [] for st in strategies}
    notes = {}
    for _ in range(runs):
        for st in strategies:
            rep = clao.render(scene, device=dev, outputs=["image"],
                              overrides=strategy_overrides(st)).report
            for s in rep["stages"]:
                if s["node"] in per[st]:
                    per[st][s["node"]].append(s["device_ms"])
                elif s["node"] == "gbuffer":
                    gbuffer[st].append(s["host_ms"])
            notes[st] = {s["node"]: s["schedule"] for s in rep["stages"]
                         if "pixels_per_item" in s.get("schedule", {})}
            transfer[st].append(rep["transfer_ms"])
    return {st: ({n: statistics.median(v) for n, v in per[st].items()},
                 statistics.median(transfer[st]), statistics.median(gbuffer[st]), notes[st])
            for st in strategies}


def describe_strategy(notes: dict) -> str:
    return "; ".join(f"{node} {n['pixels_per_item']} px/item ({n['why']['pixels_per_item']})"
                     for node, n in notes.items() if "pixels_per_item" in n)


def time_naive(dev, gb, params, kernel, noise, lights, view, runs):
    """Median ms of each naive kernel (bench/naive/) on `dev`, the same inputs as the
    pipeline's stages; also the naive SSAO's AO, to check it computes the same thing."""
    cl = dev.cl
    mf = cl.mem_flags
    ctx, queue = dev.context, dev.queue

    def buf(a):
        a = np.ascontiguousarray(a, np.float32)
        return cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a)

    def build(name):
        src = (NAIVE_DIR / f"{name}.cl").read_text()
        return cl.Program(ctx, src).build()

    height, width = gb["depth"].shape
    grid = global_2d(width, height)
    ss, bx, sh = params["ssao"], params["blur_x"], params["shade"]
    _, _, at, t = view.kernel_args()
    pos, nrm, dep = buf(gb["position"]), buf(gb["normal"]), buf(gb["depth"])
    ao = cl.Buffer(ctx, mf.READ_WRITE, width * height * 4)
    tmp = cl.Buffer(ctx, mf.READ_WRITE, width * height * 4)
    rgb = cl.Buffer(ctx, mf.READ_WRITE, width * height * 12)
    launches = {
        "ssao": (build("ssao").ssao_naive,
                 [pos, nrm, dep, buf(kernel), buf(noise), ao, np.int32(width), np.int32(height),
                  at, t, np.float32(ss.radius), np.float32(ss.bias), np.int32(len(kernel)),
                  np.int32(noise.shape[0])]),
    }
    bil = build("bilateral").bilateral_naive
    wts = buf(gaussian_weights(bx.radius, bx.sigma))
    for node, src, dst, along_x in (("blur_x", ao, tmp, 1), ("blur_y", tmp, ao, 0)):
        p = params[node]
        launches[node] = (bil, [src, dep, wts, dst, np.int32(width), np.int32(height),
                                np.float32(p.depth_threshold), np.int32(p.radius),
                                np.int32(along_x)])
    table = np.asarray(lights, np.float32).reshape(-1, 8)
    launches["shade"] = (build("blinn_phong").blinn_phong_naive,
                         [pos, nrm, buf(gb["albedo"]), buf(gb["mask"]), ao,
                          buf(table if len(table) else np.zeros(8, np.float32)), rgb,
                          np.int32(width), np.int32(height), np.int32(1),
                          np.float32(sh.ambient), np.float32(sh.shininess),
                          np.float32(sh.ao_power), np.int32(sh.ao_ambient_only),
                          *[np.float32(c) for c in sh.background], np.int32(len(table))])
    times = {n: [] for n in NODES}
    naive_ao = None
    for r in range(runs + 1):                   # run 0 is the warm-up (PoCL compiles)
        for n in NODES:
            kern, args = launches[n]
            event = kern(queue, grid, LOCAL_2D, *args)
            event.wait()
            if r:
                times[n].append((event.profile.end - event.profile.start) * 1e-6)
            if n == "ssao" and naive_ao is None:
                naive_ao = np.empty((height, width), np.float32)
                cl.enqueue_copy(queue, naive_ao, ao)
    return {n: statistics.median(v) for n, v in times.items()}, naive_ao


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="demo")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--ref-runs", type=int, default=3)
    ap.add_argument("--no-reference", action="store_true", help="skip the numpy yardstick")
    ap.add_argument("--no-naive", action="store_true", help="skip the naive-kernel yardstick")
    ap.add_argument("--devices", default="", help="comma-separated device specs (default all)")
    ap.add_argument("--pixels-per-item", default="auto",
                    help="comma-separated strategies of ao.ssao and shade.blinn_phong, timed "
                    "side by side: auto (from the device's properties), 1, 8; e.g. 1,8")
    ap.add_argument("--json", type=Path, help="also write the numbers here")
    a = ap.parse_args()
    strategies = [x.strip() for x in a.pixels_per_item.split(",") if x.strip()]
    bad = [x for x in strategies if x not in ("auto", "1", "8")]
    if bad or not strategies:
        ap.error(f"--pixels-per-item: {','.join(bad) or 'empty'}: use auto, 1 or 8 "
                 "(comma-separated)")
    w, h = (int(x) for x in a.size.split("x"))
    scene = dataclasses.replace(load(a.scene), width=w, height=h)
    view = scene.view
    print(f"seed pipeline on {scene.name} at {w}x{h}; medians of {a.runs} runs after warm-up")
    gb, params, kernel, noise, lights = pipeline_inputs(scene)
    ref = None
    if not a.no_reference:
        ref = time_reference(gb, params, kernel, noise, lights, view, a.ref_runs)
        print(f"numpy float64 reference ({cpu_model()}, numpy {np.__version__}): "
              + ", ".join(f"{n} {v:.1f} ms" for n, v in ref.items())
              + f"; total {sum(ref.values()):.1f} ms")
    record = {"scene": scene.name, "size": [w, h], "runs": a.runs, "numpy_ms": ref,
              "numpy_cpu_model": cpu_model(), "numpy_version": np.__version__, "devices": []}
    specs = [s for s in a.devices.split(",") if s] or [f"{pi}:{di}" for pi, di, _, _ in
                                                        all_devices()]
    for spec in specs:
        dev = get_device(spec)
        pi, di = next((pi, di) for pi, di, _, d in all_devices()
                      if d.int_ptr == dev.cl_device.int_ptr)
        facts = device_facts(dev, pi, di)
        timed = time_device(scene, dev, a.runs, strategies)
        per, transfer, gb_ms, notes = timed[strategies[0]]
        naive, naive_ao = (None, None) if a.no_naive else time_naive(
            dev, gb, params, kernel, noise, lights, view, a.runs)
        total = sum(per.values())
        print(f"\n{dev.describe()}")
        if "llvm_cpu" in facts:
            print(f"  CPU model: {facts['cpu_model']}; LLVM CPU: {facts['llvm_cpu']}; "
                  f"PoCL {facts['pocl_version']}; {facts['compute_units']} compute units")
        print(f"  pixels per item ({strategies[0]}): {describe_strategy(notes)}")
        print(f"  {'stage':8s} {'kernel ms':>10s} {'naive ms':>10s} {'vs naive':>9s} "
              f"{'numpy ms':>10s} {'vs numpy':>9s}")
        rows = list(NODES) + ["total"]
        for n in rows:
            mine = total if n == "total" else per[n]
            cells = [f"{mine:10.3f}"]
            if naive:
                nv = sum(naive.values()) if n == "total" else naive[n]
                cells += [f"{nv:10.3f}", f"{nv / mine:8.1f}x"]
            else:
                cells += [f"{'-':>10s}", f"{'-':>9s}"]
            if ref:
                rv = sum(ref.values()) if n == "total" else ref[n]
                cells += [f"{rv:10.1f}", f"{rv / mine:8.1f}x"]
            print(f"  {n:8s} " + " ".join(cells))
        print(f"  uploads/downloads (transfer ms, apart): {transfer:.3f}; G-buffer stage "
              f"(host) {gb_ms:.1f} ms")
        if len(strategies) > 1:
            print(f"  side by side, pixels per item ({', '.join(strategies)}); "
                  f"ratios to {strategies[0]}:")
            for st in strategies[1:]:
                print(f"    {st}: {describe_strategy(timed[st][3])}")
            print(f"  {'stage':8s} " + " ".join(f"{st + ' ms':>10s}" for st in strategies)
                  + " " + " ".join(f"{st + '/' + strategies[0]:>9s}" for st in strategies[1:]))
            for n in list(NODES) + ["total"]:
                ms = [sum(timed[st][0].values()) if n == "total" else timed[st][0][n]
                      for st in strategies]
                print(f"  {n:8s} " + " ".join(f"{m:10.3f}" for m in ms) + " "
                      + " ".join(f"{m / ms[0]:8.2f}x" for m in ms[1:]))
        if naive_ao is not None:
            from clao.stages.ssao import ssao
            fast = ssao(gb["position"], gb["normal"], gb["depth"], view, device=dev,
                        samples=params["ssao"].samples, radius=params["ssao"].radius,
                        bias=params["ssao"].bias, noise_size=params["ssao"].noise_size)
            diff = np.abs(fast.astype(np.float64) - naive_ao)
            print(f"  naive SSAO agrees with ao.ssao: {100 * (diff <= 1e-4).mean():.2f} % of "
                  f"pixels within 1e-4, max |diff| {diff.max():.4f}")
        record["devices"].append({**facts, "kernel_ms": per, "naive_ms": naive,
                                  "transfer_ms": transfer, "gbuffer_host_ms": gb_ms,
                                  "schedule": notes,
                                  "pixels_per_item": {st: {"kernel_ms": timed[st][0],
                                                           "schedule": timed[st][3]}
                                                      for st in strategies}})
    if a.json:
        a.json.write_text(json.dumps(record, indent=2))


if __name__ == "__main__":
    main()
