"""Host ray casting with Embree (embreex), shared by `gbuffer.embree` and `ao.rtao_embree`.

embreex's queries release the GIL (>= 4.4), so rays are split into chunks and run on a
thread per core. embreex starts every ray at t = 0: callers offset origins themselves.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

CHUNK = 1 << 16


def worker_count() -> int:
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, int(os.environ.get("CLAO_THREADS", n or 1)))


def embree_scene(scene):
    """The scene's Embree scene, built once and cached on the `Scene`."""
    def build():
        from embreex import mesh_construction, rtcore_scene
        es = rtcore_scene.EmbreeScene()
        tris = scene.triangles()
        if len(tris):
            mesh_construction.TriangleMesh(es, np.ascontiguousarray(tris, np.float32))
        return es
    from .progress import task
    with task(f"Embree build ({scene.triangle_count} triangles)"):
        return scene.cached("embree", build)


def chunked_map(fn, n: int, chunk: int = CHUNK, progress=None):
    """Apply `fn(start, stop)` over [0, n) in chunks on a thread per core, in order."""
    bounds = [(s, min(s + chunk, n)) for s in range(0, n, chunk)]
    workers = worker_count()
    if workers == 1 or len(bounds) == 1:
        out = []
        for b in bounds:
            out.append(fn(*b))
            if progress is not None:
                progress.update(b[1] - b[0])
        return out
    with ThreadPoolExecutor(workers) as pool:
        futures = [pool.submit(fn, *b) for b in bounds]
        out = []
        for f, b in zip(futures, bounds):
            out.append(f.result())
            if progress is not None:
                progress.update(b[1] - b[0])
        return out
