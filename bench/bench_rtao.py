"""Ray-traced AO throughput: `ao.rtao` (OpenCL BVH) on every OpenCL device against
`ao.rtao_embree` (host, a thread per core) on the same scenes, G-buffers and rays; the
primary-ray G-buffer `gbuffer.raycast` against `gbuffer.embree`; and, on each GPU, the time
of a full-HD reference (1920x1080, 256 spp by default).

Rays are the AO rays actually traced: foreground pixels x samples (background pixels trace
none). OpenCL stages are timed by their profiling events (kernel ms; the host ms around the
stage is shown too), host stages by the wall clock around them. Every figure is the median
of --runs after one warm-up render (BVH and Embree builds, kernel compiles).

    python bench/bench_rtao.py [--scenes sponza,dragon,cornell] [--size 1280x720]
        [--samples 64] [--runs 3] [--devices all|SPEC,...] [--no-embree]
        [--reference-size 1920x1080] [--reference-samples 256] [--json FILE]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import clao
from clao.device import all_devices, get_device
from clao.embree import worker_count
from clao.graph.spec import graph_from_text
from clao.scene import load_scene
from scenes import SCENES, scene_file


def ao_graph(stage: str, samples: int):
    return graph_from_text(f"""
name: bench_rtao
nodes:
  gbuffer: {{stage: gbuffer.embree}}
  rtao:
    stage: {stage}
    inputs: {{position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}}
    params: {{samples: {samples}, max_distance: inf, weighting: cosine}}
outputs: {{ao: rtao.ao, mask: gbuffer.mask}}
""", "<bench_rtao>")


def gbuffer_graph(stage: str):
    return graph_from_text(f"name: bench_gbuffer\nnodes:\n  gbuffer: {{stage: {stage}}}\n"
                           "outputs: {depth: gbuffer.depth, mask: gbuffer.mask}\n",
                           "<bench_gbuffer>")


def stage_times(result, node):
    s = next(s for s in result.report["stages"] if s["node"] == node)
    return s["device_ms"], s["host_ms"]


def timed(scene, graph, device, node, runs):
    """(median device ms or None, median host ms, last result) after one warm-up."""
    clao.render(scene, graph, device=device)
    dev_ms, host_ms, res = [], [], None
    for _ in range(runs):
        res = clao.render(scene, graph, device=device)
        d, h = stage_times(res, node)
        host_ms.append(h)
        if d is not None:
            dev_ms.append(d)
    return (statistics.median(dev_ms) if dev_ms else None, statistics.median(host_ms), res)


def parse_wh(s):
    w, h = (int(x) for x in s.lower().split("x"))
    return w, h


def fmt_ms(v):
    return f"{'-':>10}" if v is None else f"{v:10.1f}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default="sponza,dragon,cornell")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--samples", type=int, default=64, help="AO rays per pixel")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--devices", default="all", help="all, or comma-separated device specs")
    ap.add_argument("--no-embree", action="store_true", help="skip ao.rtao_embree (slow "
                    "on few cores)")
    ap.add_argument("--embree-samples", type=int, default=None,
                    help="samples for ao.rtao_embree (default --samples); rays/s compare")
    ap.add_argument("--reference-size", default="1920x1080")
    ap.add_argument("--reference-samples", type=int, default=256)
    ap.add_argument("--no-reference", action="store_true")
    ap.add_argument("--json", default=None, help="also write the rows here")
    a = ap.parse_args()

    if a.devices == "all":
        devices = [get_device(f"{pi}:{di}") for pi, di, _, _ in all_devices()]
    else:
        devices = [get_device(s.strip()) for s in a.devices.split(",") if s.strip()]
    w, h = parse_wh(a.size)
    rw, rh = parse_wh(a.reference_size)
    names = [s.strip() for s in a.scenes.split(",") if s.strip()]
    host = f"host: {worker_count()} threads ({os.cpu_count()} CPUs)"
    print("devices: " + "; ".join(f"{d.name} [{d.type}, {d.info()['platform']}, driver "
                                   f"{d.info()['driver']}]" for d in devices) + f"; {host}")
    rows = []
    for name in names:
        path = scene_file(name) if name in SCENES else None
        if name in SCENES and path is None:
            print(f"{name}: ../shared/scenes is absent; skipped")
            continue
        t = time.perf_counter()
        scene = load_scene(path or name)
        load_s = time.perf_counter() - t
        scene = dataclasses.replace(scene, width=w, height=h)
        print(f"\n{name}: {scene.triangle_count} triangles, {w}x{h}, load {load_s:.1f} s")
        for dev in devices:
            d_ms, h_ms, res = timed(scene, ao_graph("ao.rtao", a.samples), dev, "rtao", a.runs)
            fg = int((res.outputs["mask"] > 0).sum())
            rays = fg * a.samples
            rows.append({"scene": name, "what": "ao.rtao", "device": dev.name,
                         "type": dev.type, "size": [w, h], "samples": a.samples, "rays": rays,
                         "device_ms": d_ms, "host_ms": h_ms,
                         "mrays_s": rays / (d_ms * 1e3) if d_ms else None})
            gr_d, gr_h, _ = timed(scene, gbuffer_graph("gbuffer.raycast"), dev, "gbuffer",
                                  a.runs)
            rows.append({"scene": name, "what": "gbuffer.raycast", "device": dev.name,
                         "type": dev.type, "size": [w, h], "samples": 1, "rays": w * h,
                         "device_ms": gr_d, "host_ms": gr_h,
                         "mrays_s": w * h / (gr_d * 1e3) if gr_d else None})
        _, ge_h, _ = timed(scene, gbuffer_graph("gbuffer.embree"), devices[0], "gbuffer",
                           a.runs)
        rows.append({"scene": name, "what": "gbuffer.embree", "device": "Embree (host)",
                     "type": "host", "size": [w, h], "samples": 1, "rays": w * h,
                     "device_ms": None, "host_ms": ge_h, "mrays_s": w * h / (ge_h * 1e3)})
        if not a.no_embree:
            n = a.embree_samples or a.samples
            _, e_h, res = timed(scene, ao_graph("ao.rtao_embree", n), devices[0], "rtao",
                                a.runs)
            rays = int((res.outputs["mask"] > 0).sum()) * n
            rows.append({"scene": name, "what": "ao.rtao_embree", "device": "Embree (host)",
                         "type": "host", "size": [w, h], "samples": n, "rays": rays,
                         "device_ms": None, "host_ms": e_h, "mrays_s": rays / (e_h * 1e3)})
        if not a.no_reference:
            ref = dataclasses.replace(scene, width=rw, height=rh)
            for dev in devices:
                if dev.type != "GPU":
                    continue
                g = ao_graph("ao.rtao", a.reference_samples)
                clao.render(ref, g, device=dev)
                walls, kernels = [], []
                for _ in range(a.runs):
                    t = time.perf_counter()
                    res = clao.render(ref, g, device=dev)
                    walls.append((time.perf_counter() - t) * 1e3)
                    kernels.append(stage_times(res, "rtao")[0])
                rays = int((res.outputs["mask"] > 0).sum()) * a.reference_samples
                d_ms = statistics.median(kernels)
                rows.append({"scene": name, "what": f"reference {rw}x{rh} "
                             f"{a.reference_samples} spp", "device": dev.name,
                             "type": dev.type, "size": [rw, rh],
                             "samples": a.reference_samples, "rays": rays, "device_ms": d_ms,
                             "host_ms": statistics.median(walls),
                             "mrays_s": rays / (d_ms * 1e3)})
        for r in rows:
            if r["scene"] == name:
                print(f"  {r['what']:<28} {r['device'][:44]:<44} {fmt_ms(r['device_ms'])} "
                      f"{fmt_ms(r['host_ms'])} {r['mrays_s'] or 0:9.1f}")

    print(f"\nsummary (median of {a.runs} runs after warm-up; device ms = OpenCL profiling, "
          "host ms = wall around the stage, or the whole render for the reference rows)")
    head = (f"{'scene':<8} {'what':<28} {'device':<44} {'size':>9} {'spp':>5} "
            f"{'Mrays':>8} {'device ms':>10} {'host ms':>10} {'Mrays/s':>9}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['scene']:<8} {r['what']:<28} {r['device'][:44]:<44} "
              f"{r['size'][0]:>4}x{r['size'][1]:<4} {r['samples']:>5} {r['rays'] / 1e6:8.2f} "
              f"{fmt_ms(r['device_ms'])} {fmt_ms(r['host_ms'])} {r['mrays_s'] or 0:9.1f}")
    # speed-ups of ao.rtao over Embree per scene
    for name in names:
        emb = next((r for r in rows if r["scene"] == name and r["what"] == "ao.rtao_embree"),
                   None)
        if emb is None:
            continue
        for r in rows:
            if r["scene"] == name and r["what"] == "ao.rtao" and r["mrays_s"]:
                print(f"{name}: ao.rtao on {r['device']} is {r['mrays_s'] / emb['mrays_s']:.2f}x "
                      f"Embree's rays/s")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
