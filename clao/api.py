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
