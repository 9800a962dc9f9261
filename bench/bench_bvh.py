"""BVH build time and ray throughput: clao.accel (numpy builders; OpenCL kernels/bvh.h and
kernels/bvh4.h through kernels/trace.h) against embreex on the same rays.

Prints
  * build time of `build_bvh` and of `build_wide_bvh` (the 4-wide collapse of that tree),
    each the median of --runs after one warm-up, for Sponza, the dragon, the Cornell box
    and a synthesised 1M-triangle scene (10 dragons side by side), with node counts,
    depths, SAH cost, the wide tree's stack bound and SIMD lane fill;
  * rays/s of closest-hit and any-hit with a plain OpenCL traversal kernel (one ray per
    work-item, local size 64) per BVH layout on every OpenCL device present, and of
    embreex (one thread, and one thread per core on chunks of rays) on the same rays:
    primary rays of
    a --width x --height camera, and one cosine-hemisphere AO ray per primary hit
    (tmax = 5% of the scene diagonal).  Each timing is the median of --runs after a
    warm-up launch (PoCL compiles kernels at the first launch); the rays are on the
    device beforehand and results stay there (no transfers timed).
  * the fraction of rays whose hit/miss and triangle agree with embreex (sanity).

Meshes come from $CLAO_SHARED_SCENES, else ../shared/scenes beside the checkout.
Usage: python bench/bench_bvh.py [--runs 3] [--width 1280 --height 720] [--no-rays]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
from clao.accel import LAYOUTS, build_bvh, build_wide_bvh  # noqa: E402
from clao.resources import kernels_dir  # noqa: E402
from scenes import SHARED  # noqa: E402  ($CLAO_SHARED_SCENES, else ../shared/scenes)

# camera: position, look-at, vertical fov (degrees); None = framed from the bounds
SCENES = {
    "sponza": ("sponza_dabrovic.obj", ([-11.0, 2.2, -0.4], [6.0, 4.0, 0.6], 65.0)),
    "dragon": ("dragon.obj", ([0.0, 7.0, 18.0], [0.0, 4.0, 0.0], 50.0)),
    "cornell": ("cornell_box.obj", ([0.0, 1.0, 3.9], [0.0, 1.0, 0.0], 39.0)),
    "dragon_x10_1M": ("dragon.obj", None),
}

KERNELS = r"""
#include "trace.h"
__kernel void closest(BVH_PARAMS, __global const float4* org, __global const float4* dir,
                      const float tmin, const float tmax, const int n, __global float4* out)
{
    int i = get_global_id(0);
    if (i >= n) return;
    float t, u, v;
    int s = trace_closest(BVH_ARGS, org[i].xyz, dir[i].xyz, tmin, tmax, &t, &u, &v);
    out[i] = (float4)(t, u, v, as_float(s >= 0 ? trace_triangle_id(BVH_ARGS, s) : -1));
}
__kernel void occluded(BVH_PARAMS, __global const float4* org, __global const float4* dir,
                       const float tmin, const float tmax, const int n, __global int* out)
{
    int i = get_global_id(0);
    if (i >= n) return;
    out[i] = trace_any(BVH_ARGS, org[i].xyz, dir[i].xyz, tmin, tmax);
}
"""
LOCAL = 64


def load_triangles(name):
    import trimesh
    file, _ = SCENES[name]
    tris = np.asarray(trimesh.load(str(SHARED / file), force="mesh").triangles, np.float64)
    if name == "dragon_x10_1M":
        ext = tris.reshape(-1, 3).max(0) - tris.reshape(-1, 3).min(0)
        tris = np.concatenate([tris + [(i % 5) * ext[0] * 1.05, 0.0, (i // 5) * ext[2] * 1.2]
                               for i in range(10)])
    return tris


def camera(name, tris):
    cam = SCENES[name][1]
    lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
    if cam is None:
        c = 0.5 * (lo + hi)
        d = np.linalg.norm(hi - lo)
        return c + np.array([0.0, 0.35, 0.75]) * d, c, 55.0
    return np.array(cam[0]), np.array(cam[1]), cam[2]


def primary_rays(eye, target, fov, w, h):
    fwd = target - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    t = np.tan(np.radians(fov) / 2)
    j, i = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    x = (2 * j / w - 1) * t * w / h
    y = (1 - 2 * i / h) * t
    d = x[..., None] * right + y[..., None] * up + fwd
    d = d.reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.broadcast_to(eye, d.shape).copy(), d


def ao_rays(tris, org, dirs, t, prim, diag, seed=0):
    """One cosine-hemisphere ray per primary hit, from the hit point off the surface."""
    hit = prim >= 0
    p = org[hit] + t[hit, None] * dirs[hit]
    tri = tris[prim[hit]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    n *= -np.sign((n * dirs[hit]).sum(1, keepdims=True) + 1e-30)     # face the viewer
    rng = np.random.default_rng(seed)
    r1, r2 = rng.random((2, len(p)))
    phi = 2 * np.pi * r1
    loc = np.stack([np.cos(phi) * np.sqrt(r2), np.sin(phi) * np.sqrt(r2), np.sqrt(1 - r2)], 1)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    tx = np.cross(helper, n)
    tx /= np.linalg.norm(tx, axis=1, keepdims=True)
    ty = np.cross(n, tx)
    d = loc[:, :1] * tx + loc[:, 1:2] * ty + loc[:, 2:] * n
    return p + n * 1e-4 * diag, d


def median_time(fn, runs):
    fn()
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def f4(a):
    out = np.zeros((len(a), 4), np.float32)
    out[:, :3] = a
    return out


class CLTracer:
    def __init__(self, device, layout):
        import pyopencl as cl
        self.cl = cl
        self.device = device
        self.layout = layout
        self.ctx = cl.Context([device])
        self.queue = cl.CommandQueue(self.ctx)
        self.prog = cl.Program(self.ctx, KERNELS).build(
            options=[f"-I{kernels_dir()}", f"-DBVH_WIDE={int(layout == 'wide')}"])
        self.k_closest = self.prog.closest
        self.k_occluded = self.prog.occluded

    def upload(self, arr):
        mf = self.cl.mem_flags
        return self.cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(arr))

    def prepare(self, bvh, org, dirs, tmax):
        """`bvh`: (binary, wide) trees; this tracer uploads its layout's."""
        cl = self.cl
        n = len(org)
        tree = bvh[1] if self.layout == "wide" else bvh[0]
        bufs = [self.upload(a) for a in tree.device_arrays()]
        o, d = self.upload(f4(org)), self.upload(f4(dirs))
        out_c = cl.Buffer(self.ctx, cl.mem_flags.WRITE_ONLY, n * 16)
        out_o = cl.Buffer(self.ctx, cl.mem_flags.WRITE_ONLY, n * 4)
        g = ((n + LOCAL - 1) // LOCAL * LOCAL,)
        args = (*bufs, o, d, np.float32(0.0), np.float32(tmax), np.int32(n))

        def closest():
            self.k_closest(self.queue, g, (LOCAL,), *args, out_c)
            self.queue.finish()

        def occluded():
            self.k_occluded(self.queue, g, (LOCAL,), *args, out_o)
            self.queue.finish()

        def results():
            c = np.empty((n, 4), np.float32)
            a = np.empty(n, np.int32)
            cl.enqueue_copy(self.queue, c, out_c)
            cl.enqueue_copy(self.queue, a, out_o)
            self.queue.finish()
            return c[:, 3].view(np.int32).copy(), c[:, 0], a

        return closest, occluded, results


def embree_funcs(scene, org, dirs, tmax, threads):
    o = np.ascontiguousarray(org, np.float32)
    d = np.ascontiguousarray(dirs, np.float32)
    dist = np.full(len(o), np.float32(min(tmax, 1e37)))
    chunk = 1 << 16
    bounds = [(s, min(s + chunk, len(o))) for s in range(0, len(o), chunk)]

    def run(query, output):
        def part(b):
            s, e = b
            return scene.run(o[s:e], d[s:e], dists=dist[s:e].copy(), query=query, output=output)
        if threads == 1:
            return [part(b) for b in bounds]
        with ThreadPoolExecutor(threads) as ex:
            return list(ex.map(part, bounds))

    return (lambda: run("INTERSECT", 1)), (lambda: run("OCCLUDED", None))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--no-rays", action="store_true", help="build times only")
    args = ap.parse_args(argv)
    if not SHARED.is_dir():
        print(f"no scenes: {SHARED} is absent")
        return 1
    names = [s for s in args.scenes.split(",") if s]
    import numpy
    print(f"numpy {numpy.__version__}, {os.cpu_count()} CPUs")
    loaded = {}

    print("\n== BVH build (clao.accel.build_bvh, leaf_size=4, bins=16, then build_wide_bvh "
          f"on that tree; median of {args.runs} after a warm-up) ==")
    print(f"{'scene':15s} {'triangles':>10s} {'build s':>8s} {'nodes':>9s} {'depth':>5s} "
          f"{'SAH':>7s} | {'wide s':>7s} {'nodes':>8s} {'depth':>5s} {'stack':>5s} "
          f"{'rule':>6s} {'lanes':>5s}")
    for name in names:
        tris = load_triangles(name)
        holder = {}

        def build():
            holder["bvh"] = build_bvh(tris)

        def collapse():
            holder["wide"] = build_wide_bvh(holder["bvh"])
        dt = median_time(build, args.runs)
        dw = median_time(collapse, args.runs)
        bvh, wide = holder["bvh"], holder["wide"]
        loaded[name] = (tris, (bvh, wide))
        print(f"{name:15s} {len(tris):10d} {dt:8.3f} {bvh.num_nodes:9d} {bvh.depth:5d} "
              f"{bvh.sah_cost():7.1f} | {dw:7.3f} {wide.num_nodes:8d} {wide.depth:5d} "
              f"{wide.stack_need:5d} {wide.rule:>6s} {wide.stats['lane_fill']:5.2f}",
              flush=True)
    if args.no_rays:
        return 0

    import pyopencl as cl
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh
    devices = [d for p in cl.get_platforms() for d in p.get_devices()]
    tracers = []
    for dev in devices:
        print(f"\nOpenCL device: {dev.name.strip()} | {dev.platform.name.strip()} "
              f"{dev.platform.version.strip()} | driver {dev.driver_version.strip()} | "
              f"{dev.max_compute_units} compute units")
        tracers += [CLTracer(dev, layout) for layout in LAYOUTS]
    threads = os.cpu_count() or 1

    print(f"\n== rays/s (Mrays/s), {args.width}x{args.height} primary rays, 1 AO ray per hit; "
          f"median of {args.runs} after a warm-up ==")
    for name in names:
        tris, bvh = loaded[name]
        scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene, np.ascontiguousarray(tris, np.float32))
        eye, target, fov = camera(name, tris)
        lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
        diag = float(np.linalg.norm(hi - lo))
        po, pd = primary_rays(eye, target, fov, args.width, args.height)
        r = scene.run(po.astype(np.float32), pd.astype(np.float32), query="INTERSECT", output=1)
        ao_o, ao_d = ao_rays(tris, po, pd, r["tfar"].astype(np.float64), r["primID"], diag)
        sets = [("primary", po, pd, np.inf), ("AO", ao_o, ao_d, 0.05 * diag)]
        print(f"\n{name} ({len(tris)} triangles)")
        print(f"  {'rays':8s} {'count':>8s} {'engine':44s} {'closest':>8s} {'any':>8s}  agree(hit,id,any)")
        for label, o, d, tmax in sets:
            n = len(o)
            # embree reference results (and timings)
            e_res = scene.run(o.astype(np.float32), d.astype(np.float32),
                              dists=np.full(n, np.float32(min(tmax, 1e37))), query="INTERSECT", output=1)
            e_occ = scene.run(o.astype(np.float32), d.astype(np.float32),
                              dists=np.full(n, np.float32(min(tmax, 1e37))), query="OCCLUDED") != -1
            for th in sorted({1, threads}):
                fc, fo = embree_funcs(scene, o, d, tmax, th)
                tc, to = median_time(fc, args.runs), median_time(fo, args.runs)
                print(f"  {label:8s} {n:8d} {'embreex ' + str(th) + ' thread(s)':44s} "
                      f"{n / tc / 1e6:8.2f} {n / to / 1e6:8.2f}", flush=True)
            for tr in tracers:
                closest, occluded, results = tr.prepare(bvh, o, d, tmax)
                tc, to = median_time(closest, args.runs), median_time(occluded, args.runs)
                ids, t, anyh = results()
                eh, gh = e_res["primID"] >= 0, ids >= 0
                agree = (np.mean(eh == gh), np.mean(ids[eh & gh] == e_res["primID"][eh & gh]),
                         np.mean((anyh == 1) == e_occ))
                print(f"  {label:8s} {n:8d} {tr.layout + ' ' + tr.device.name.strip()[:37]:44s} "
                      f"{n / tc / 1e6:8.2f} {n / to / 1e6:8.2f}  "
                      f"{agree[0]:.4f} {agree[1]:.4f} {agree[2]:.4f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
