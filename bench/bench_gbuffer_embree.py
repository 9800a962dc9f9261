"""Embree G-buffer against the bare embreex query for the same rays (Sponza, 1280x720).

Prints the median of `--runs` after one warm-up for: the bare `INTERSECT` query of the
primary rays (with the u, v, primID output the stage reads) on one thread, the same split
across threads as clao does, and clao's whole `gbuffer.embree` stage (ray generation,
query, normals, albedo, depth, mask), and the ratios. The three take turns run by run, so
that load from elsewhere falls on all of them alike.

    python bench/bench_gbuffer_embree.py [--scene sponza] [--size 1280x720] [--runs 7]
        # CLAO_THREADS=N sets the thread count; target: clao / bare threaded <= 1.3x
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_rtao_embree import llvm_cpu, median_times  # noqa: E402
from clao.evidence.provenance import cpu_model  # noqa: E402
from scenes import scene_file  # noqa: E402

from clao.embree import chunked_map, embree_scene, worker_count  # noqa: E402
from clao.scene import load_scene  # noqa: E402
from clao.stages.gbuffer_embree import embree_gbuffer, view_directions  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="sponza")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--runs", type=int, default=7)
    a = ap.parse_args()
    path = scene_file(a.scene)
    if path is None:
        print("../shared/scenes is absent; nothing to measure")
        return
    w, h = (int(x) for x in a.size.split("x"))
    t = time.perf_counter()
    scene = load_scene(path)
    t_load = time.perf_counter() - t
    scene.width, scene.height = w, h
    view = scene.view
    t = time.perf_counter()
    es = embree_scene(scene)
    t_build = time.perf_counter() - t
    rows, cols = np.divmod(np.arange(w * h), w)
    d = (view_directions(view, rows, cols) @ scene.camera.view_matrix[:3, :3]).astype(np.float32)
    o = np.broadcast_to(scene.camera.position.astype(np.float32), d.shape).copy()

    def bare_one():
        es.run(o, d, query="INTERSECT", output=1)

    def bare_threads():
        chunked_map(lambda s, e: es.run(o[s:e], d[s:e], query="INTERSECT", output=1), len(d))

    def clao_stage():
        embree_gbuffer(scene, view)

    cpu = []
    t1, t2, t3 = median_times([bare_one, bare_threads, clao_stage], a.runs, cpu)
    print(f"CPU {cpu_model()} (LLVM: {llvm_cpu()}), {worker_count()} threads")
    print(f"scene {a.scene} ({scene.triangle_count} triangles), {w}x{h}; load {t_load:.2f} s, "
          f"Embree build {t_build * 1e3:.0f} ms")
    print(f"bare embreex INTERSECT, 1 thread : {t1 * 1e3:8.1f} ms")
    print(f"bare embreex INTERSECT, threaded : {t2 * 1e3:8.1f} ms")
    print(f"clao gbuffer.embree (whole stage): {t3 * 1e3:8.1f} ms")
    print(f"ratio clao / bare threaded       : {t3 / t2:8.2f}x   (target <= 1.30x)")
    print(f"ratio clao / bare 1 thread       : {t3 / t1:8.2f}x")
    print(f"clao / bare threaded by CPU time : {cpu[2] / cpu[1]:8.2f}x   (process CPU time, all "
          f"threads: less sensitive to other load)")


if __name__ == "__main__":
    main()
