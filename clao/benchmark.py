"""`clao bench`: per-stage device time of graphs on devices, medians after warm-up.

One warm-up run per combination first (PoCL compiles each kernel at its first launch),
then `runs` timed runs; each row is device × graph × scene × size × node with the median,
min and max of the node's device ms (host ms for host stages).
"""
from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .api import parse_size, render
from .device import all_devices, get_device
from .graph.spec import load_graph
from .scene import load_scene


def _devices(spec: str):
    if spec in (None, "", "all"):
        return [get_device(f"{pi}:{di}") for pi, di, _, _ in all_devices()]
    return [get_device(s.strip()) for s in spec.split(",") if s.strip()]


def run_bench(scenes, graphs, devices="all", sizes=(None,), runs=5, out_dir="out",
              echo=print) -> list[dict]:
    rows = []
    devs = _devices(devices)
    for dev in devs:
        info = dev.info()
        for scene_name in scenes:
            base_scene = load_scene(scene_name)
            for size in sizes:
                wh = parse_size(size)
                scene = dataclasses.replace(base_scene, width=wh[0], height=wh[1]) if wh \
                    else base_scene
                for graph_name in graphs:
                    graph = load_graph(graph_name)
                    render(scene, graph, device=dev)              # warm-up: compiles, BVHs
                    samples: dict[str, list] = {}
                    stages: dict[str, str] = {}
                    for _ in range(max(1, runs)):
                        rep = render(scene, graph, device=dev).report
                        for s in rep["stages"]:
                            ms = s["device_ms"] if s["device_ms"] is not None else s["host_ms"]
                            samples.setdefault(s["node"], []).append(ms)
                            stages[s["node"]] = (s["stage"], s["device_ms"] is None)
                    for node, vals in samples.items():
                        stage, host = stages[node]
                        rows.append({
                            "device": info["name"], "platform": info["platform"],
                            "driver": info["driver"], "graph": graph.name,
                            "scene": scene.name, "size": rep["size"],
                            "node": node, "stage": stage,
                            "clock": "host" if host else "device",
                            "median_ms": float(np.median(vals)), "min_ms": float(np.min(vals)),
                            "max_ms": float(np.max(vals)), "runs": len(vals)})
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out, prefix=".bench.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(rows, fh, indent=2)
    os.replace(tmp, out / "bench.json")
    echo(format_rows(rows))
    echo(f"wrote {out / 'bench.json'}")
    return rows


def format_rows(rows: list[dict]) -> str:
    head = ("device", "graph", "scene", "size", "node", "median ms", "min", "max")
    table = [head]
    for r in rows:
        clock = " (host)" if r["clock"] == "host" else ""
        table.append((r["device"][:40], r["graph"], r["scene"], "x".join(map(str, r["size"])),
                      r["node"] + clock, f"{r['median_ms']:.3f}", f"{r['min_ms']:.3f}",
                      f"{r['max_ms']:.3f}"))
    widths = [max(len(str(row[i])) for row in table) for i in range(len(head))]
    return "\n".join("  ".join(str(c).ljust(widths[i]) for i, c in enumerate(row))
                     for row in table)
