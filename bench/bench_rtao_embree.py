"""`ao.rtao_embree` against the bare embreex occlusion query on the same AO rays.

Sponza at 1280x720 by default: the G-buffer by `gbuffer.embree`, then
  * bare: embreex `OCCLUDED` over the stage's own rays (made beforehand by the stage's ray
    generator, so exactly the same origins, directions and ranges), split over the same
    threads in 64 k-ray chunks: what Embree alone does;
  * clao: the whole `ao.rtao_embree` stage as the packaged graphs run it, with the
    G-buffer's `primitive` port (no camera rays: ray generation, queries, counting, AO
    and stderr);
  * clao, pre-pass: the same stage without the port (as for an imported G-buffer or
    `gbuffer.raycast`: a camera-ray pre-pass re-finds each pixel's triangle for the origins
    and the geometric normals).
Prints the rates (AO rays/s, rays = foreground pixels x samples), the ratios, and the
pre-pass alone; medians of --runs after one warm-up, the four taking turns run by run.
The ratio is also given by process CPU time (all threads), which other processes on a
shared machine disturb less than the wall clock, and for the AO rays alone: the pre-pass
is one closest-hit query a pixel, about two AO rays' worth, so at 4 spp it alone holds the
whole stage to about 0.7x of the bare AO query.

    python bench/bench_rtao_embree.py [--scene sponza] [--size 1280x720] [--samples 16]
        [--max-distance inf] [--runs 5]          # CLAO_THREADS=N sets the thread count
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenes import scene_file  # noqa: E402

from clao.embree import CHUNK, chunked_map, embree_scene, worker_count  # noqa: E402
from clao.evidence.provenance import cpu_model  # noqa: E402
from clao.scene import load_scene  # noqa: E402
from clao.stages.gbuffer_embree import embree_gbuffer  # noqa: E402
from clao.stages.rtao_embree import ao_ray_setup, ray_origins, rtao_embree  # noqa: E402


def llvm_cpu() -> str:
    try:
        import llvmlite.binding as llvm
        return llvm.get_host_cpu_name()
    except Exception:       # llvmlite absent or failing: the CPU name is informational
        return "?"


def median_times(fns, runs, cpu=None):
    """Median wall time of each function; one warm-up each, then the functions take turns
    run by run, so that load from elsewhere falls on all of them alike. With a list `cpu`,
    also appends each function's median process CPU time (all threads): less sensitive to
    other processes on a shared machine than the wall clock."""
    for fn in fns:
        fn()
    times = [[] for _ in fns]
    cpu_times = [[] for _ in fns]
    for _ in range(runs):
        for fn, ts, cs in zip(fns, times, cpu_times):
            c = time.process_time()
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
            cs.append(time.process_time() - c)
    if cpu is not None:
        cpu.extend(statistics.median(cs) for cs in cpu_times)
    return [statistics.median(ts) for ts in times]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="sponza")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--max-distance", type=float, default=math.inf)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    path = scene_file(a.scene)
    if path is None:
        print("../shared/scenes is absent; nothing to measure")
        return
    w, h = (int(x) for x in a.size.split("x"))
    scene = load_scene(path)
    scene.width, scene.height = w, h
    es = embree_scene(scene)
    gb = embree_gbuffer(scene, scene.view)
    pos, nrm, dep = gb["position"], gb["normal"], gb["depth"]
    kw = dict(samples=a.samples, max_distance=a.max_distance, weighting="cosine", seed=0)
    rays = ao_ray_setup(scene, pos, nrm, dep, **kw)
    n = rays.count
    o = np.empty((n, 3), np.float32)
    d = np.empty((n, 3), np.float32)
    dist = np.empty(n, np.float32)
    k = 0
    for p0, p1, s0, s1 in rays.blocks():        # the stage's own order
        m = (p1 - p0) * (s1 - s0)
        rays.generate(p0, p1, s0, s1, o[k:k + m], d[k:k + m], dist[k:k + m])
        k += m

    def bare():
        chunked_map(lambda s, e: es.run(o[s:e], d[s:e], query="OCCLUDED", dists=dist[s:e]),
                    n, chunk=CHUNK)

    prim = gb["primitive"]
    a_with = rtao_embree(scene, pos, nrm, dep, primitive=prim, **kw)
    a_without = rtao_embree(scene, pos, nrm, dep, **kw)
    differ = int((a_with[0] != a_without[0]).sum())

    def stage():
        rtao_embree(scene, pos, nrm, dep, primitive=prim, **kw)

    def stage_prepass():
        rtao_embree(scene, pos, nrm, dep, **kw)

    fg = rays.flat

    def prepass():
        ray_origins(pos, nrm, fg, scene)

    cpu = []
    t_bare, t_stage, t_old, t_pre = median_times([bare, stage, stage_prepass, prepass],
                                                 a.runs, cpu)
    print(f"CPU {cpu_model()} (LLVM: {llvm_cpu()}), {worker_count()} threads")
    print(f"scene {a.scene} ({scene.triangle_count} triangles), {w}x{h}, {len(fg)} foreground "
          f"px x {a.samples} spp = {n / 1e6:.2f} M AO rays, max_distance {a.max_distance}")
    print(f"bare embreex OCCLUDED, same rays : {t_bare * 1e3:8.1f} ms  {n / t_bare / 1e6:6.2f} "
          f"M rays/s")
    print(f"clao ao.rtao_embree, primitive   : {t_stage * 1e3:8.1f} ms  "
          f"{n / t_stage / 1e6:6.2f} M rays/s")
    print(f"clao ao.rtao_embree, pre-pass    : {t_old * 1e3:8.1f} ms  "
          f"{n / t_old / 1e6:6.2f} M rays/s")
    print(f"  of which the camera-ray pre-pass: {t_pre * 1e3:7.1f} ms")
    print(f"ratio clao / bare, primitive     : {t_bare / t_stage:8.2f}x   (target >= 0.70x)")
    print(f"ratio clao / bare, pre-pass      : {t_bare / t_old:8.2f}x")
    print(f"the same by process CPU time     : {cpu[0] / cpu[1]:8.2f}x / {cpu[0] / cpu[2]:.2f}x"
          f"   (bare {cpu[0]:.2f} s, clao {cpu[1]:.2f} s / {cpu[2]:.2f} s, pre-pass "
          f"{cpu[3]:.2f} s)")
    print(f"AO rays alone (pre-pass stage − pre-pass): {t_bare / (t_old - t_pre):8.2f}x wall")
    print(f"AO pixels that differ with / without primitive: {differ} of {len(fg)}")


if __name__ == "__main__":
    main()
