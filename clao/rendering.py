"""Rendering: scene + graph → outputs and a report (`prepare_run` checks every file and value
touching no device, `render_prepared` runs it). `clao.api` and the evidence layer (sweep,
tune, references) build on this module; it imports neither."""
from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import progress as clao_progress
from .device import get_device
from .errors import UserError
from .graph.plan import Plan, make_plan, prepare_params
from .graph.run import run_plan
from .graph.spec import GraphSpec, load_graph
from .scene import Scene, framed_scene_yaml, load_scene
from .core.view import View


@dataclass
class Result:
    outputs: dict[str, np.ndarray]
    report: dict
    plan: Plan
    view: View | None = None     # the camera the outputs were made with (fov, size, clip)
    frames: list | None = None   # with frames=N: each frame's `FrameResult` (outputs, report)


@dataclass
class PreparedRun:
    """Everything about a run that is checked before a device is chosen."""
    scene: Scene
    graph: GraphSpec
    params: dict
    plan: Plan
    width: int                   # of the images the run makes (a loaded G-buffer's own)
    height: int
    started: float               # perf_counter() when preparing began (for wall_ms)
    load_ms: float
    camera: int = 0              # the index into the scene's `cameras:` list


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


def check_seed(seed, what: str = "seed", *, file: str | None = None, line: int | None = None,
               maximum: int | None = None) -> int:
    """A run's seed as an int: a whole number ≥ 0 (and at most `maximum` where one is
    given), else a `UserError` naming `what` (`--seed`, `seed`)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise UserError(f"{what} {seed!r}: expected a whole number ≥ 0", file=file, line=line,
                        fix=f"give a seed such as {what} 0")
    if seed < 0 or (maximum is not None and seed > maximum):
        raise UserError(f"{what} {seed} is out of range", file=file, line=line,
                        fix=f"give a seed from 0 to {maximum}" if maximum is not None
                        else "give a seed ≥ 0")
    return int(seed)


def check_schedule(schedule: dict | None) -> dict:
    """Run-wide forced schedule knobs, checked (a `UserError` naming the knob)."""
    from .core.schedule import KNOBS, parse_forced
    try:
        return parse_forced(dict(schedule or {}))
    except ValueError as exc:
        raise UserError(f"--schedule: {exc}", fix="; ".join(
            f"{k}: {doc}" for k, (_, doc) in KNOBS.items())) from None


def prepare_run(scene: str | Path | Scene = "demo", graph: str | Path | GraphSpec = "ssao",
                *, size=None, overrides: dict[str, Any] | None = None,
                outputs: list[str] | None = None, camera: int = 0) -> PreparedRun:
    """Load and check every file and value of a run, touching no device: the graph, its
    parameters (and the files they name), the scene, its camera `camera` (an index into
    the scene's `cameras:` list), the size and the outputs."""
    t0 = time.perf_counter()
    graph_spec = graph if isinstance(graph, GraphSpec) else load_graph(graph)
    graph_spec.validated_params(overrides)          # checked before a (slow) scene load
    wh = parse_size(size)
    if isinstance(scene, Scene):
        scene_obj = scene
        load_ms = scene.load_ms            # loaded before this call: counted all the same
    else:
        scene_obj = load_scene(scene)
        load_ms = scene_obj.load_ms
    if isinstance(camera, bool) or not isinstance(camera, (int, np.integer)):
        raise UserError(f"camera {camera!r}: expected an index into the scene's cameras",
                        fix="give an integer, for example --camera 1")
    if camera:        # 0 keeps the scene's current view (a `Scene` may come seen through K)
        scene_obj = scene_obj.with_camera(int(camera))
    camera = next((k for k, c in enumerate(scene_obj.cameras) if c is scene_obj.camera),
                  int(camera))
    if wh:
        scene_obj = dataclasses.replace(scene_obj, width=wh[0], height=wh[1])
    plan = make_plan(graph_spec, outputs, scene_obj.effects)
    params = graph_spec.validated_params(overrides, scene=scene_obj)
    params = prepare_params(plan, params, overrides)
    width, height = scene_obj.width, scene_obj.height
    for step in plan.steps:
        produced = graph_spec.nodes[step.node].stage_cls.produced_size(params[step.node])
        if produced:
            width, height = produced
    return PreparedRun(scene_obj, graph_spec, params, plan, width, height,
                       t0 - (load_ms * 1e-3 if isinstance(scene, Scene) else 0.0), load_ms,
                       int(camera))


def render(scene: str | Path | Scene = "demo", graph: str | Path | GraphSpec = "ssao", *,
           device=None, size=None, overrides: dict[str, Any] | None = None,
           outputs: list[str] | None = None, seed: int = 0, out_dir: str | Path | None = None,
           progress: bool = False, camera: int = 0, schedule: dict | None = None,
           frames: int | None = None) -> Result:
    """Render `scene` through `graph` seen through camera `camera` of the scene's
    `cameras:` list (default 0); return the requested outputs (float32 arrays, as in
    NAME.npy), the report (as report.json) and the `View` the outputs were made with.
    With `out_dir`, also write the files. `progress` shows bars for long work on stderr.
    `schedule` forces schedule knobs on every node that has them (`clao.core.schedule`).

    `frames=N` renders N frames along the scene's `camera_path` (or N frames of its still
    camera): `Result.frames` holds each frame's outputs and report, `Result.outputs` the
    last frame's, `Result.report` the sequence's (as DIR/report.json); with `out_dir`,
    DIR/frames/0000/ ... hold what a single render writes."""
    check_seed(seed)                # before any file is read or device chosen
    if frames is not None:
        from .frames import check_frames
        check_frames(frames, "frames")
    with clao_progress.enabled_for(progress):
        prepared = prepare_run(scene, graph, size=size, overrides=overrides, outputs=outputs,
                               camera=camera)
        if frames is not None:
            return render_frames_prepared(prepared, device=device, seed=seed,
                                          out_dir=out_dir, frames=frames, schedule=schedule)
        return render_prepared(prepared, device=device, seed=seed, out_dir=out_dir,
                               schedule=schedule)


def render_frames_prepared(prepared: PreparedRun, *, device=None, seed: int = 0,
                           out_dir: str | Path | None = None, frames: int = 1,
                           schedule: dict | None = None, hidden_outputs=(), annotate=None,
                           summarise=None) -> Result:
    """`render_prepared` for a sequence of `frames` frames (see `render`; `hidden_outputs`,
    `annotate` and `summarise` as `frames.render_frames` takes them)."""
    from .frames import render_frames
    seed = check_seed(seed)
    schedule = check_schedule(schedule)
    dev = get_device(device)
    plan = prepared.plan
    need = plan.memory_needed(prepared.params, prepared.width, prepared.height,
                              prepared.scene.triangle_count)
    dev.check_run_memory(need, f"graph {prepared.graph.name} at "
                               f"{prepared.width}x{prepared.height}")
    run = render_frames(prepared, dev, seed=seed, frames=frames, out_dir=out_dir,
                        schedule=schedule, hidden_outputs=hidden_outputs, annotate=annotate,
                        summarise=summarise)
    last = run.frames[-1]
    return Result(last.outputs, run.report, plan, last.view, frames=run.frames)


def render_prepared(prepared: PreparedRun, *, device=None, seed: int = 0,
                    out_dir: str | Path | None = None, schedule: dict | None = None,
                    hidden_outputs=(), frame: int = 0, view_matrix=None,
                    previous_view_matrix=None, states: dict | None = None) -> Result:
    """Run a `prepare_run` result on a device (the second half of `render`).
    `hidden_outputs` are returned but not written as files (what `--exr` needs besides the
    outputs asked for). For one frame of a sequence rendered run by run (imported frames,
    each its own prepared run): `frame`, the world-to-view matrices of this and the
    previous frame where known, and `states`, what stateful nodes keep across frames (see
    `run_plan`; the caller releases it after the last frame)."""
    seed = check_seed(seed)
    schedule = check_schedule(schedule)
    scene_obj, graph_spec, plan = prepared.scene, prepared.graph, prepared.plan
    dev = get_device(device)
    view = scene_obj.view
    if scene_obj.objects and not any(scene_obj.objects_in_view()) and any(
            graph_spec.nodes[s.node].stage_cls.needs_scene for s in plan.steps):
        warn(f"{scene_obj.path or scene_obj.name}: no object is in the camera's view; the "
             "image will be background only (check camera.position and look_at)")
    need = plan.memory_needed(prepared.params, prepared.width, prepared.height,
                              scene_obj.triangle_count)
    dev.check_run_memory(need, f"graph {graph_spec.name} at {prepared.width}x{prepared.height}")
    result = run_plan(plan, dev, prepared.params, scene=scene_obj, view=view, seed=seed,
                      progress=clao_progress.enabled(), schedule=schedule, frame=frame,
                      view_matrix=view_matrix, previous_view_matrix=previous_view_matrix,
                      states=states)
    out_view = result.view or view
    report = {
        "device": {k: dev.info()[k] for k in ("platform", "name", "type", "driver")},
        "scene": scene_obj.name, "graph": graph_spec.name,
        "size": [out_view.width, out_view.height], "seed": int(seed),
        "camera": prepared.camera,
        "stages": result.stages,
        "culled": [{"node": n, "reason": r} for n, r in plan.culled.items()],
        "not_written": [{"output": k, "reason": r} for k, r in plan.dropped_outputs.items()],
        "total_device_ms": float(sum(s["device_ms"] or 0.0 for s in result.stages)),
        "transfer_ms": float(result.transfer_ms),
        "load_ms": float(prepared.load_ms),
    }
    if out_dir is not None:
        from .output import write_outputs
        scene_text = framed_scene_yaml(scene_obj)
        extra = {"scene.yaml": scene_text} if scene_text else {}
        if extra:
            report["extra_files"] = [str(Path(out_dir) / name) for name in extra]
        report["wall_ms"] = float((time.perf_counter() - prepared.started) * 1e3)
        shown = {k: v for k, v in result.outputs.items() if k not in hidden_outputs}
        write_outputs(out_dir, shown, result.ports, report, extra_files=extra)
    report["wall_ms"] = float((time.perf_counter() - prepared.started) * 1e3)
    return Result(result.outputs, report, plan, out_view)


def warn(message: str) -> None:
    print(f"clao: warning: {message}", file=sys.stderr)
