"""Run a `Plan` on a device: each step's kernels timed by their profiling events, host
time measured around the step, copies counted apart, buffers released after last use."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..device import Device, event_ms
from ..errors import GraphError
from ..core.context import RunContext
from ..core.image import Image
from ..core.view import View
from .plan import Plan


@dataclass
class RunResult:
    outputs: dict[str, np.ndarray]
    ports: dict[str, object]                 # output name → Port (for PNG encoding)
    stages: list[dict]
    transfer_ms: float
    wall_ms: float
    view: View | None


def _jsonable(params) -> dict:
    out = {}
    for k, v in params.model_dump().items():
        if isinstance(v, float) and not np.isfinite(v):
            v = str(v)
        out[k] = v
    return out


def run_plan(plan: Plan, device: Device, params: dict, *, scene=None, view: View | None = None,
             seed: int = 0, progress: bool = False, schedule: dict | None = None) -> RunResult:
    """Run the plan's steps in order on `device`. `schedule` forces schedule knobs for every
    node that has them (`clao.core.schedule`; a node's own forced knobs win)."""
    ctx = RunContext(device=device, view=view, scene=scene, base_seed=int(seed),
                     progress=progress, forced_schedule=dict(schedule or {}))
    values: dict[tuple[str, str], Image] = {}
    stages = []
    t_start = time.perf_counter()
    for step in plan.steps:
        cls = plan.graph.nodes[step.node].stage_cls
        stage = cls()
        ctx.node = step.node
        ctx.events = []
        if cls.needs_scene and ctx.scene is None:
            raise GraphError(f"node {step.node!r} ({step.stage}) traces the scene's geometry, "
                             "but this run's G-buffer comes from a file (gbuffer.load)",
                             file=plan.graph.file, line=plan.graph.nodes[step.node].line,
                             fix="render a scene with gbuffer.embree or gbuffer.raycast, or "
                                 "use a screen-space AO stage")
        inputs = {}
        for port, ref in step.inputs.items():
            if ref in values:
                inputs[port] = values[ref]
            elif not cls.inputs[port].optional:   # an optional one stays unconnected
                raise GraphError(f"node {step.node!r} needs input {port!r} from {ref[0]}."
                                 f"{ref[1]}, an optional output its parameters left off",
                                 file=plan.graph.file, line=plan.graph.nodes[step.node].line,
                                 fix=f"turn {ref[1]} on in {ref[0]}'s params")
        ctx.use_schedule(cls, params[step.node])
        shape = next((img.shape for img in inputs.values()), None) or \
            ((ctx.view.height, ctx.view.width) if ctx.view is not None else None)
        t0 = time.perf_counter()
        if not cls.on_host:
            for img in inputs.values():      # uploads belong to transfers, not the stage
                img.device_buffer(ctx)
            device.queue.finish()
            t0 = time.perf_counter()
        produced = stage.run(ctx, inputs, params[step.node])
        device.queue.finish()
        host_ms = (time.perf_counter() - t0) * 1e3
        for port, img in (produced or {}).items():
            values[(step.node, port)] = img
        kernel_ms = sum(event_ms(e) for e in ctx.events)
        stages.append({"node": step.node, "stage": step.stage,
                       "device_ms": None if cls.on_host and not ctx.events else kernel_ms,
                       "host_ms": host_ms, "params": _jsonable(params[step.node]),
                       "schedule": ctx.schedule.report(*(shape[1::-1] if shape
                                                         else (None, None)))})
        for ref in step.release_after:
            img = values.pop(ref, None)
            if img is not None and img not in values.values():
                img.release()
    outputs, ports = {}, {}
    for name, (node, port) in plan.outputs.items():
        if (node, port) not in values:     # an optional output its parameters left off
            doc = plan.graph.nodes[node].stage_cls.outputs[port].doc
            raise GraphError(f"node {node!r} did not produce its optional output {port!r} "
                             f"({doc})", file=plan.graph.file,
                             line=plan.graph.nodes[node].line,
                             fix=f"turn it on in {node}'s params, or drop --output {name}")
        outputs[name] = values[(node, port)].value(ctx)   # a list of levels for a MIP chain
        ports[name] = plan.graph.nodes[node].stage_cls.outputs[port]
    device.queue.finish()
    wall_ms = (time.perf_counter() - t_start) * 1e3
    transfer_ms = sum(event_ms(e) for e in ctx.transfer_events)
    for img in values.values():
        img.release()
    return RunResult(outputs, ports, stages, transfer_ms, wall_ms, ctx.view)
