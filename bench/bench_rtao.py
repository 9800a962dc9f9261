"""Ray-traced AO throughput: `ao.rtao` (OpenCL BVH) per BVH layout on every OpenCL device,
side by side with the bare embreex occlusion query on the same rays; `gbuffer.raycast` per
layout against `gbuffer.embree`; and, on each GPU, the time of a full-HD reference.

The AO rays are the ones `ao.rtao` traces: from every foreground pixel of the camera's
G-buffer (`gbuffer.embree`), the robust origin of `ao.rtao_embree.ray_origins`, `--samples`
cosine-distributed Owen-scrambled Sobol directions about the shading normal, reflected above
the hit triangle's plane (SPEC), of length `--max-distance` (1.5 by default). The bare
query traces exactly those rays (float32, generated with the numpy twins beforehand, not
timed) with `embreex` OCCLUDED on `--threads` threads (2 by default), chunks of 65536 rays;
`ao.rtao` is timed by its kernels' profiling events (device ms). The two alternate, --runs
pairs after a warm-up of each (BVH and Embree builds, kernel compiles), so both see the
same machine load; figures are medians, and the ratio is the median over the pairs of
ao.rtao's rays/s over the bare query's. The CPU model, LLVM's name
for it and each OpenCL platform's version (PoCL's, with its LLVM) head the output.

    python bench/bench_rtao.py                      # Sponza, 1280x720, 16 spp, R = 1.5
    python bench/bench_rtao.py --scenes sponza,dragon --size 640x360 --samples 32
        [--runs 3] [--threads 2] [--devices all|SPEC,...] [--max-distance 1.5|inf]
        [--reference-size 1920x1080] [--reference-samples 1024] [--no-reference]
        [--json FILE]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import clao  # noqa: E402
from clao.accel import LAYOUTS  # noqa: E402
from clao.core.schedule import choose_schedule  # noqa: E402
from clao.stages.rtao import RTAO, RTAOParams  # noqa: E402
from clao.device import all_devices, get_device  # noqa: E402
from clao.graph.spec import graph_from_text  # noqa: E402
from clao.scene import load_scene  # noqa: E402
from scenes import SCENES, scene_file  # noqa: E402

CHUNK = 1 << 16
SEED = 1          # the AO node's own seed, so the bare query's rays are the same



def auto_bvh(device) -> str:
    """The BVH width the schedule picks for ao.rtao on `device` (clao/core/schedule.py)."""
    return choose_schedule(RTAO, RTAOParams(), device).bvh

def ao_graph(stage: str, samples: int, max_distance, layout: str | None = None):
    extra = f", bvh: {layout}" if layout else ""
    return graph_from_text(f"""
name: bench_rtao
nodes:
  gbuffer: {{stage: gbuffer.embree}}
  rtao:
    stage: {stage}
    inputs: {{position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}}
    params: {{samples: {samples}, max_distance: {max_distance}, weighting: cosine,
              seed: {SEED}{extra}}}
outputs: {{ao: rtao.ao, mask: gbuffer.mask, position: gbuffer.position,
          normal: gbuffer.normal, depth: gbuffer.depth}}
""", "<bench_rtao>")


def gbuffer_graph(stage: str, layout: str | None = None):
    params = f", params: {{bvh: {layout}}}" if layout else ""
    return graph_from_text(f"name: bench_gbuffer\nnodes:\n  gbuffer: {{stage: {stage}{params}}}\n"
                           "outputs: {depth: gbuffer.depth, mask: gbuffer.mask}\n",
                           "<bench_gbuffer>")


def node_entry(result, node):
    return next(s for s in result.report["stages"] if s["node"] == node)


def timed(scene, graph, device, node, runs):
    """(median device ms or None, median host ms, last result) after one warm-up."""
    clao.render(scene, graph, device=device)
    dev_ms, host_ms, res = [], [], None
    for _ in range(runs):
        res = clao.render(scene, graph, device=device)
        s = node_entry(res, node)
        host_ms.append(s["host_ms"])
        if s["device_ms"] is not None:
            dev_ms.append(s["device_ms"])
    return (statistics.median(dev_ms) if dev_ms else None, statistics.median(host_ms), res)


def ao_rays(scene, gbuf, samples, seed):
    """The AO rays of `ao.rtao` for this G-buffer (float32 origins, directions), from the
    numpy twins: origins as rtao_origins, Sobol directions, reflection above the facet."""
    from clao.reference.sampling import (hemisphere_cosine, onb_frisvad, pixel_seeds,
                                         reflect_below_geometric, sobol_owen_2d)
    from clao.stages.rtao_embree import ray_origins

    depth = gbuf["depth"].reshape(-1)
    h, w = gbuf["depth"].shape
    flat = np.flatnonzero(np.isfinite(depth) & (depth > 0))
    # origins, geometric normals (the hit triangle's, turned to the camera) and shading
    # frames exactly as ao.rtao_embree makes them
    org, ng, _tmin, frame = ray_origins(gbuf["position"], gbuf["normal"], flat, scene)
    org, ng, n = org.T, ng.T, frame[6:9].T
    t, b = onb_frisvad(n)
    seeds = pixel_seeds(w * h, seed)[flat]
    idx = np.arange(samples, dtype=np.uint32)[:, None]
    loc = hemisphere_cosine(sobol_owen_2d(idx, seeds[None, :]))            # (S, P, 3)
    d = loc[..., 0:1] * t + loc[..., 1:2] * b + loc[..., 2:3] * n
    d = reflect_below_geometric(d, ng[None])
    o = np.broadcast_to(org, d.shape)
    return (np.ascontiguousarray(o.reshape(-1, 3), np.float32),
            np.ascontiguousarray(d.reshape(-1, 3), np.float32))


def bare_occluded(es, org, dirs, far, threads):
    """A function running embreex OCCLUDED over all rays on `threads` threads (chunks of
    CHUNK rays), returning the fraction of occluded rays."""
    bounds = [(s, min(s + CHUNK, len(org))) for s in range(0, len(org), CHUNK)]
    dist = np.full(len(org), np.float32(far if math.isfinite(far) else 1e37))

    def part(b):
        s, e = b
        return int((es.run(org[s:e], dirs[s:e], dists=dist[s:e].copy(),
                           query="OCCLUDED") != -1).sum())

    def run():
        with ThreadPoolExecutor(threads) as ex:
            return sum(ex.map(part, bounds)) / max(len(org), 1)
    return run


def side_by_side(bare, scene, graph, device, runs):
    """Alternate the bare query and an `ao.rtao` render, `runs` pairs after a warm-up of
    each (so both see the same machine load). Returns (median bare s, median rtao kernel
    ms, median of the per-pair rays/s ratios, last result)."""
    bare()
    clao.render(scene, graph, device=device)
    bare_s, rtao_ms, ratios, res = [], [], [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        bare()
        bare_s.append(time.perf_counter() - t0)
        res = clao.render(scene, graph, device=device)
        rtao_ms.append(node_entry(res, "rtao")["device_ms"])
        ratios.append(bare_s[-1] * 1e3 / rtao_ms[-1])       # same rays: time ratio
    return (statistics.median(bare_s), statistics.median(rtao_ms), statistics.median(ratios),
            res)


def parse_wh(s):
    w, h = (int(x) for x in s.lower().split("x"))
    return w, h


def machine_lines(devices):
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import llvmlite.binding as llvm
        llvm.initialize_native_target()
        llvm_cpu = llvm.get_host_cpu_name()
    except Exception:  # noqa: BLE001 - optional, only for the header
        llvm_cpu = "unknown (llvmlite absent)"
    lines = [f"CPU: {cpu} (LLVM: {llvm_cpu}), {os.cpu_count()} CPUs"]
    for d in devices:
        i = d.info()
        cd = d.cl_device
        lines.append(f"OpenCL: {i['name']} [{i['type']}] | {cd.platform.version.strip()} | "
                     f"driver {i['driver']} | {i['compute_units']} compute units | native "
                     f"float vector width {cd.native_vector_width_float} -> auto BVH "
                     f"{auto_bvh(d)}")
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default="sponza")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--samples", type=int, default=16, help="AO rays per pixel")
    ap.add_argument("--max-distance", type=float, default=1.5, help="AO ray length")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2, help="threads of the bare Embree query")
    ap.add_argument("--devices", default="all", help="all, or comma-separated device specs")
    ap.add_argument("--layouts", default=",".join(LAYOUTS))
    ap.add_argument("--reference-size", default="1920x1080")
    ap.add_argument("--reference-samples", type=int, default=1024)
    ap.add_argument("--no-reference", action="store_true")
    ap.add_argument("--no-gbuffer", action="store_true", help="skip the gbuffer.raycast rows")
    ap.add_argument("--json", default=None, help="also write the rows here")
    a = ap.parse_args()
    if a.runs < 1 or a.samples < 1 or a.threads < 1:
        ap.error("--runs, --samples and --threads must be >= 1")

    if a.devices == "all":
        devices = [get_device(f"{pi}:{di}") for pi, di, _, _ in all_devices()]
    else:
        devices = [get_device(s.strip()) for s in a.devices.split(",") if s.strip()]
    layouts = [s.strip() for s in a.layouts.split(",") if s.strip()]
    w, h = parse_wh(a.size)
    rw, rh = parse_wh(a.reference_size)
    names = [s.strip() for s in a.scenes.split(",") if s.strip()]
    for line in machine_lines(devices):
        print(line)
    R = a.max_distance
    print(f"AO rays: {a.samples} spp, length {R}; bare query: embreex OCCLUDED, "
          f"{a.threads} threads; medians of {a.runs} runs after a warm-up")
    rows = []
    for name in names:
        path = scene_file(name) if name in SCENES else None
        if name in SCENES and path is None:
            print(f"{name}: the shared scenes are absent ($CLAO_SHARED_SCENES); skipped")
            continue
        scene = dataclasses.replace(load_scene(path or name), width=w, height=h)
        print(f"\n{name}: {scene.triangle_count} triangles, {w}x{h}")
        base = clao.render(scene, ao_graph("ao.rtao", a.samples, R, layouts[0]),
                           device=devices[0], seed=0)
        org, dirs = ao_rays(scene, base.outputs, a.samples, SEED)
        from clao.embree import embree_scene
        bare = bare_occluded(embree_scene(scene), org, dirs, R, a.threads)
        occ = bare()
        print(f"  {len(org) / 1e6:.2f} M AO rays, {occ:.3f} of them occluded (bare query)")
        for dev in devices:
            auto = auto_bvh(dev)
            for lay in layouts:
                bare_s, d_ms, ratio, res = side_by_side(
                    bare, scene, ao_graph("ao.rtao", a.samples, R, lay), dev, a.runs)
                fg = int((res.outputs["mask"] > 0).sum())
                rays = fg * a.samples
                assert rays == len(org), (rays, len(org))
                mr, mb = rays / (d_ms * 1e3), rays / (bare_s * 1e6)
                occ_cl = 1.0 - float(res.outputs["ao"][res.outputs["mask"] > 0].mean())
                tag = f"{lay}{' (auto)' if lay == auto else ''}"
                print(f"  ao.rtao {tag:<13} {dev.name[:36]:<36} {d_ms:8.1f} ms {mr:7.2f} M/s"
                      f" | bare {bare_s * 1e3:7.1f} ms {mb:7.2f} M/s | ao.rtao / bare "
                      f"{ratio:5.2f}x  ({occ_cl:.3f} occluded)")
                rows.append({"scene": name, "what": "ao.rtao", "device": dev.name,
                             "layout": lay, "auto": lay == auto, "rays": rays, "ms": d_ms,
                             "mrays_s": mr, "bare_ms": bare_s * 1e3, "bare_mrays_s": mb,
                             "ratio": ratio})
            if not a.no_gbuffer:
                for lay in layouts:
                    g_ms, _, _ = timed(scene, gbuffer_graph("gbuffer.raycast", lay), dev,
                                       "gbuffer", a.runs)
                    mr = w * h / (g_ms * 1e3)
                    print(f"  gbuffer.raycast {lay:<6} {dev.name[:40]:<40} {g_ms:9.1f} ms "
                          f"{mr:8.2f} M rays/s")
                    rows.append({"scene": name, "what": "gbuffer.raycast", "device": dev.name,
                                 "layout": lay, "rays": w * h, "ms": g_ms, "mrays_s": mr})
        if not a.no_gbuffer:
            _, ge_h, _ = timed(scene, gbuffer_graph("gbuffer.embree"), devices[0], "gbuffer",
                               a.runs)
            print(f"  gbuffer.embree (host) {ge_h:9.1f} ms {w * h / (ge_h * 1e3):8.2f} M rays/s")
            rows.append({"scene": name, "what": "gbuffer.embree", "device": "host",
                         "layout": "-", "rays": w * h, "ms": ge_h,
                         "mrays_s": w * h / (ge_h * 1e3)})
        if not a.no_reference:
            ref = dataclasses.replace(scene, width=rw, height=rh)
            for dev in devices:
                if dev.type != "GPU":
                    continue
                for lay in layouts:
                    g = ao_graph("ao.rtao", a.reference_samples, R, lay)
                    clao.render(ref, g, device=dev)
                    walls, kernels = [], []
                    for _ in range(a.runs):
                        t = time.perf_counter()
                        res = clao.render(ref, g, device=dev)
                        walls.append((time.perf_counter() - t) * 1e3)
                        kernels.append(node_entry(res, "rtao")["device_ms"])
                    rays = int((res.outputs["mask"] > 0).sum()) * a.reference_samples
                    d_ms = statistics.median(kernels)
                    print(f"  reference {rw}x{rh} {a.reference_samples} spp {lay:<6} "
                          f"{dev.name[:30]}: {d_ms:.1f} ms kernels, "
                          f"{statistics.median(walls):.1f} ms wall, "
                          f"{rays / (d_ms * 1e6):.2f} G rays/s")
                    rows.append({"scene": name, "what": f"reference {rw}x{rh} "
                                 f"{a.reference_samples} spp", "device": dev.name,
                                 "layout": lay, "rays": rays, "ms": d_ms,
                                 "wall_ms": statistics.median(walls),
                                 "mrays_s": rays / (d_ms * 1e3)})
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
