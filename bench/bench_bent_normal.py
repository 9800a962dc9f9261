"""Cost of ao.gtao's bent_normal option: the gtao node's device ms on the demo scene at
640x360 (packaged `gtao` graph, quality high), bent_normal off vs on, run alternately in one
process; prints medians after warm-up and the ratio on/off.

    python bench/bench_bent_normal.py [--device SPEC] [--size 640x360] [--reps 15]
"""
from __future__ import annotations

import argparse

import numpy as np

import clao


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default=None)
    ap.add_argument("--size", default="640x360")
    ap.add_argument("--reps", type=int, default=15)
    a = ap.parse_args()
    size = tuple(int(v) for v in a.size.split("x"))
    times = {False: [], True: []}
    for rep in range(a.reps + 2):
        for on in (False, True):
            outs = ["ao_raw", "gtao.bent_normal"] if on else ["ao_raw"]
            r = clao.render("demo", graph="gtao", device=a.device, size=size, outputs=outs,
                            overrides={"gtao.bent_normal": on}, seed=0)
            ms = next(s["device_ms"] for s in r.report["stages"] if s["node"] == "gtao")
            if rep >= 2:             # warm-up: kernel builds, caches
                times[on].append(ms)
    off, on = np.median(times[False]), np.median(times[True])
    print(f"gtao device ms at {a.size}: bent_normal off {off:.3f}, on {on:.3f}, "
          f"on/off {on / off:.3f}")


if __name__ == "__main__":
    main()
