"""The slice methods' kernels (GTAO, VBAO, HBAO: kernels/slice_kernel.h) in float8 lanes
against one pixel per work-item, side by side on each device: the AO node's kernel time
(OpenCL profiling events) with `pixels_per_item` forced to 8 and to 1 on that node alone,
renders interleaved run by run (8, 1, 8, 1, ...) after a warm-up of each, so that load
from other processes falls on both forms alike; median per form and the ratio of the two
medians.

Each configuration is a packaged graph (demo scene) with the AO node's preset:
GTAO low and high, VBAO high, HBAO high (`--configs` picks). Only the AO output is asked
for (`outputs=["ao_raw"]`), so a render is the G-buffer and the AO node.

    PYTHONPATH=. python bench/bench_slice_lanes.py [--devices 1:0,0:0] \
        [--size 320x180 --size 1280x720] [--runs 20] [--configs gtao-low,gtao-high,...] \
        [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys

from clao.device import get_device
from clao.rendering import prepare_run, render_prepared

CONFIGS = {
    "gtao-low": ("gtao", "gtao", {"gtao.quality": "low"}),
    "gtao-high": ("gtao", "gtao", {"gtao.quality": "high"}),
    "vbao-high": ("vbao", "vbao", {"vbao.quality": "high"}),
    "hbao-high": ("hbao", "hbao", {"hbao.quality": "high"}),
}
FORMS = (8, 1)


def node_ms(result, node: str) -> float:
    for s in result.report["stages"]:
        if s["node"] == node:
            return float(s["device_ms"])
    raise KeyError(node)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--devices", default="1:0,0:0", help="comma-separated device specs")
    ap.add_argument("--size", action="append", help="WxH (repeatable; default 320x180)")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args(argv)
    sizes = [tuple(int(v) for v in s.lower().split("x")) for s in (args.size or ["320x180"])]
    rows = []
    print("| device | size | config | 8 lanes ms | 1 pixel ms | 1 pixel / 8 lanes |")
    print("|---|---|---|---:|---:|---:|")
    for spec in args.devices.split(","):
        dev = get_device(spec.strip())
        info = dev.info()
        for w, h in sizes:
            for name in args.configs.split(","):
                graph, node, over = CONFIGS[name]
                prepared = {n: prepare_run("demo", graph, size=(w, h), outputs=["ao_raw"],
                                           overrides={**over, f"{node}.pixels_per_item": n})
                            for n in FORMS}
                for n in FORMS:                      # warm-up: builds, first-touch
                    render_prepared(prepared[n], device=dev)
                times = {n: [] for n in FORMS}
                for _ in range(args.runs):
                    for n in FORMS:
                        times[n].append(node_ms(render_prepared(prepared[n], device=dev), node))
                med = {n: statistics.median(times[n]) for n in FORMS}
                row = {"device": info["name"], "platform": info["platform"],
                       "driver": info["driver"], "size": f"{w}x{h}", "config": name,
                       "runs": args.runs, "median_ms": {str(n): med[n] for n in FORMS},
                       "min_ms": {str(n): min(times[n]) for n in FORMS},
                       "ratio_1_over_8": med[1] / med[8]}
                rows.append(row)
                print(f"| {info['platform'].split()[0]} {info['driver']} | {w}x{h} | {name} | "
                      f"{med[8]:.2f} | {med[1]:.2f} | {med[1] / med[8]:.2f} |", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
