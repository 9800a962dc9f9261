"""How fast imported G-buffers load, and that a sweep over a sequence streams.

    python bench/bench_exr_load.py [--frames N] [--skip-sweep]

1. A 1920x1080 multi-layer EXR (float32, ZIP; depth, normal X/Y/Z, albedo R/G/B, mask:
   8 channels) is written once, then read with `clao.io.exr.read_exr` (the file's channels)
   and with `gbuffer.load`'s whole path (`load_gbuffer`: read, decode under the `plain`
   conventions, assemble the five ports), each 7 times, side by side with OpenEXR's global
   thread pool at 0 threads (decoding on the calling thread: how clao read before
   `exr.decode_threads`) and at one thread per core (now), interleaved; the median and min
   wall time and the median CPU time of the process are printed, with the load average.
2. Sequences of N frames at 640x360 (`--frames 3,10`: each count in turn; default 100),
   each with an ao_truth channel or (`--reference ssrt`) without one, so that every frame
   computes its screen-space reference, are swept (`clao sweep --gbuffer`, one graph, one setting, 5 timed runs) under
   `tracemalloc`; the peak of traced (numpy and Python) memory is printed against one
   frame's G-buffer. Frames are streamed when the peak does not grow with N.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np


def frame_channels(w: int, h: int, seed: int = 0) -> dict:
    """A frame like a render's: a floor and a sphere (smooth depth and normals, which is
    what ZIP sees in real G-buffers), with a little noise in the albedo."""
    from clao.io.decode import pixel_rays
    rng = np.random.default_rng(seed)
    d = pixel_rays(w, h, 60.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[..., 1] < -1e-3, -1.5 / d[..., 1], 1e9)
    c = np.array([0.2 * np.sin(seed), -0.5, -4.0])
    b = d @ c
    disc = b * b - (c @ c - 1.0)
    t_sph = np.where(disc > 0, b - np.sqrt(np.maximum(disc, 0)), 1e9)
    t = np.minimum(t_floor, t_sph)
    p = d * t[..., None]
    n = np.where((t_sph < t_floor)[..., None], (p - c), [0.0, 1.0, 0.0])
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    depth = np.where(t < 1e8, -p[..., 2], np.inf).astype(np.float32)
    alb = np.clip(0.6 + 0.05 * rng.normal(size=(h, w, 3)), 0, 1).astype(np.float32)
    ch = {"Z": depth, "M": np.ones((h, w), np.float32)}
    ch.update({f"N.{a}": n[..., k].astype(np.float32) for k, a in enumerate("XYZ")})
    ch.update({f"A.{a}": alb[..., k] for k, a in enumerate("RGB")})
    return ch


def bench_load(tmp: Path, runs: int = 7) -> None:
    import os

    import OpenEXR

    import clao.io.exr as exr
    from clao.io.conventions import load_conventions
    from clao.stages.gbuffer_load import load_gbuffer
    path = tmp / "hd.exr"
    exr.write_exr(path, frame_channels(1920, 1080))
    conv = load_conventions(str(_conv(tmp)))
    cores = exr._threads()
    real = exr.decode_threads

    def pool(n):
        def setup():                 # hold the pool at n threads while timing
            OpenEXR.set_global_thread_count(n)
            exr.decode_threads = lambda count=None: OpenEXR.global_thread_count()
        return setup
    modes = {"before (pool 0: calling thread)": pool(0), f"after (pool {cores})": pool(cores)}
    print(f"cores {cores}; load average before {os.getloadavg()[0]:.1f}")
    try:
        for what, fn in (("read_exr (8 channels)", lambda: exr.read_exr(path)),
                         ("load_gbuffer (read + decode + assemble)",
                          lambda: load_gbuffer(path, conv))):
            wall = {m: [] for m in modes}
            cpu = {m: [] for m in modes}
            for setup in modes.values():
                setup()
                fn()                             # warm: imports, page cache
            for _ in range(runs):
                for m, setup in modes.items():
                    setup()
                    t0, c0 = time.perf_counter(), time.process_time()
                    fn()
                    wall[m].append(time.perf_counter() - t0)
                    cpu[m].append(time.process_time() - c0)
            for m in modes:
                print(f"1920x1080 {what}, {m}: median {statistics.median(wall[m]) * 1e3:.0f} "
                      f"ms, min {min(wall[m]) * 1e3:.0f} ms, CPU median "
                      f"{statistics.median(cpu[m]) * 1e3:.0f} ms "
                      f"({path.stat().st_size / 2**20:.1f} MiB file)")
    finally:
        exr.decode_threads = real
        real()
    print(f"load average after {os.getloadavg()[0]:.1f}")


def _conv(tmp: Path) -> Path:
    p = tmp / "plain.yaml"
    p.write_text("preset: plain\nprojection: {fov_y: 60}\n")
    return p


def bench_stream(tmp: Path, frames: int, truth: bool = True) -> None:
    from clao.cli import main
    from clao.io.exr import write_exr
    seq = tmp / "seq"
    seq.mkdir()
    for k in range(frames):
        ch = frame_channels(640, 360, k)
        if truth:
            ch["AO"] = np.full((360, 640), 0.8, np.float32)
        write_exr(seq / f"f{k:04d}.exr", ch)
    one_frame = 640 * 360 * 4 * (3 + 3 + 3 + 1 + 1)
    tracemalloc.start()
    t0 = time.perf_counter()
    code = main(["sweep", "--gbuffer", str(seq / "f%04d.exr"), "--conventions",
                 str(_conv(tmp)), "--graph", "gtao", "--grid", "gtao.quality=low",
                 "--runs", "5", "--out", str(tmp / "sweep"), "--no-progress"])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"sweep over {frames} frames at 640x360 against "
          f"{'ao_truth' if truth else 'the screen-space reference'}: exit {code}, "
          f"{time.perf_counter() - t0:.0f} s, peak traced memory {peak / 2**20:.0f} MiB = "
          f"{peak / one_frame:.1f} x one frame's float32 G-buffer ({one_frame / 2**20:.1f} MiB)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", default="100", help="frame counts, comma-separated")
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--skip-load", action="store_true")
    ap.add_argument("--reference", choices=("truth", "ssrt"), default="truth",
                    help="frames with an ao_truth channel, or without (each frame then "
                    "computes its screen-space reference)")
    args = ap.parse_args()
    if not args.skip_load:
        with tempfile.TemporaryDirectory() as d:
            bench_load(Path(d))
    if not args.skip_sweep:
        for n in (int(x) for x in args.frames.split(",")):
            with tempfile.TemporaryDirectory() as d:
                bench_stream(Path(d), n, truth=args.reference == "truth")


if __name__ == "__main__":
    main()
