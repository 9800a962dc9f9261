"""`clao.render`: scene + graph → outputs and a report. The command line is a thin layer
over this."""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .device import get_device
from .errors import UserError
from .graph.plan import Plan, make_plan
from .graph.run import run_plan
from .graph.spec import GraphSpec, load_graph
from .scene import Scene, load_scene


@dataclass
class Result:
    outputs: dict[str, np.ndarray]
    report: dict
    plan: Plan


def parse_size(size) -> tuple[int, int] | None:
    if size is None:
        return None
    if isinstance(size, str):
        try:
            w, h = (int(x) for x in size.lower().split("x"))
        except ValueError:
            raise UserError(f"--size {size!r}: expected WxH", fix="for example --size 640x360") \
                from None
    else:
        w, h = (int(x) for x in size)
    if w < 1 or h < 1 or w > 16384 or h > 16384:
        raise UserError(f"size {w}x{h} is out of range", fix="width and height in 1..16384")
    return w, h


def render(scene: str | Path | Scene = "demo", graph: str | Path | GraphSpec = "ssao", *,
           device=None, size=None, overrides: dict[str, Any] | None = None,
           outputs: list[str] | None = None, seed: int = 0, out_dir: str | Path | None = None,
           progress: bool = False) -> Result:
    """Render `scene` through `graph`; return the requested outputs (float32 arrays, as in
    NAME.npy) and the report (as report.json). With `out_dir`, also write the files."""
    t0 = time.perf_counter()
    graph_spec = graph if isinstance(graph, GraphSpec) else load_graph(graph)
    params = graph_spec.validated_params(overrides)
    scene_obj = scene if isinstance(scene, Scene) else load_scene(scene)
    wh = parse_size(size)
    if wh:
        scene_obj = dataclasses.replace(scene_obj, width=wh[0], height=wh[1])
    plan = make_plan(graph_spec, outputs, scene_obj.effects)
    dev = get_device(device)
    view = scene_obj.view
    peak, largest = plan.peak_image_bytes(view.width, view.height)
    dev.check_memory(peak, f"graph {graph_spec.name} at {view.width}x{view.height}", largest)
    result = run_plan(plan, dev, params, scene=scene_obj, view=view, seed=seed,
                      progress=progress)
    size_out = [result.view.width, result.view.height] if result.view else [view.width,
                                                                            view.height]
    report = {
        "device": {k: dev.info()[k] for k in ("platform", "name", "type", "driver")},
        "scene": scene_obj.name, "graph": graph_spec.name, "size": size_out, "seed": int(seed),
        "stages": result.stages,
        "culled": [{"node": n, "reason": r} for n, r in plan.culled.items()],
        "not_written": [{"output": k, "reason": r} for k, r in plan.dropped_outputs.items()],
        "total_device_ms": float(sum(s["device_ms"] or 0.0 for s in result.stages)),
        "transfer_ms": float(result.transfer_ms),
        "wall_ms": float((time.perf_counter() - t0) * 1e3),
    }
    if out_dir is not None:
        from .output import write_outputs
        write_outputs(out_dir, result.outputs, result.ports, report)
    return Result(result.outputs, report, plan)


def sweep(scenes=("demo",), graphs=None, *, grid: dict | None = None, sizes=(None,),
          device=None, workers: int = 0, runs: int = 3, reference_samples: int = 1024,
          seed: int = 0, resume: bool = False, out_dir: str | Path = "out",
          scheduler: str | None = None, progress: bool = False) -> list[dict]:
    """Sweep `grid` ({"node.param": [values]}) over scenes × cameras × sizes × graphs, each
    combination against the cached ray-traced reference; write `out_dir`'s sweep.csv,
    sweep.json, sweep.md and pareto.png, and return the rows (dicts, as in sweep.json).

    `device` is a spec, a list of specs, or "all". `workers=0` (the default here) runs in
    this process; `workers=N` starts a local Dask cluster of N workers per device;
    `scheduler` uses an existing cluster. `clao.load_sweep(folder)` reads rows back.
    """
    from .evidence.sweep import SweepSpec, run_sweep
    devices = device if isinstance(device, (list, tuple)) else [device]
    spec = SweepSpec(scenes=[str(s) for s in scenes],
                     graphs=None if graphs is None else [str(g) for g in
                                                         ([graphs] if isinstance(graphs, str)
                                                          else graphs)],
                     grid={k: (v if v == "auto" else list(v)) for k, v in (grid or {}).items()},
                     sizes=[parse_size(s) for s in sizes], devices=list(devices),
                     runs=runs, reference_samples=reference_samples, seed=seed,
                     workers=workers)
    return run_sweep(spec, out_dir, resume=resume, scheduler=scheduler, progress=progress,
                     echo=lambda *a, **k: None)


def load_sweep(folder: str | Path) -> list[dict]:
    """The rows of a finished (or interrupted) `clao sweep` folder."""
    from .evidence.sweep import load_sweep as _load
    return _load(folder)
