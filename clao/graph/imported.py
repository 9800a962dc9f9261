"""Rendering imported G-buffers: a graph whose `gbuffer` node is replaced by
`gbuffer.load` reading a user's file (or one frame of a sequence), the stand-in scene such
a run has, and `render --gbuffer PATTERN`'s loop over frames into `DIR/frames/0000/`…"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from ..errors import UserError


def gbuffer_node_name(graph) -> str:
    if "gbuffer" in graph.nodes:
        return "gbuffer"
    roots = [n for n, s in graph.nodes.items() if s.stage_cls.family() == "gbuffer"]
    if not roots:
        raise UserError(f"graph {graph.name!r} has no G-buffer node to replace",
                        file=graph.file, fix="name the G-buffer node `gbuffer`")
    return roots[0]


def imported_graph(graph, path: str, conventions: str | None, frame: int = 0):
    """`graph` with its G-buffer node replaced by `gbuffer.load` of `path` (absolute)."""
    from .spec import NodeSpec
    node = gbuffer_node_name(graph)
    old = graph.nodes[node]
    params = {"path": str(path), "frame": int(frame)}
    if conventions:
        params["conventions"] = conventions
    nodes = dict(graph.nodes)
    nodes[node] = NodeSpec(node, "gbuffer.load", {}, params, old.line, {}, {})
    return dataclasses.replace(graph, nodes=nodes)


def resolve_conventions_arg(spec: str | None) -> str | None:
    """`--conventions`: a preset's name as it is, a file as an absolute path (checked)."""
    from ..io.conventions import PRESETS, load_conventions
    if spec is None:
        return None
    if spec in PRESETS and not Path(spec).is_file():
        return spec
    load_conventions(spec)                       # a UserError naming the file, if bad
    return str(Path(spec).expanduser().resolve())


def check_sequence(pattern: str, conventions: str | None, where: str = "--gbuffer"):
    """The frames of `--gbuffer PATTERN`, with the sizes of all of them checked alike
    (from their headers) and the conventions and cameras file loaded once."""
    from ..io.conventions import load_conventions
    from ..io.formats import frame_size
    from ..io.sequence import expand, load_cameras
    frames = expand(str(Path(pattern).expanduser().absolute()) if not
                    Path(pattern).is_absolute() else pattern, where)
    loaded = load_conventions(conventions)
    if loaded is not None and loaded.conv.cameras is not None:
        from ..stages.gbuffer_load import resolve_relative
        load_cameras(resolve_relative(loaded.conv.cameras, loaded.base_dir))
    first = None
    for fr in frames:
        size = frame_size(fr.path)
        if size is None:
            continue
        if first is None:
            first = (fr, size)
        elif size != first[1]:
            raise UserError(f"frame {fr.number} is {size[0]}x{size[1]} but frame "
                            f"{first[0].number} ({first[0].path}) is "
                            f"{first[1][0]}x{first[1][1]}", file=fr.path,
                            fix="export every frame of a sequence at the same resolution")
    return frames


def imported_scene(path: str, size: tuple[int, int] | None):
    """A scene without geometry for a run whose G-buffer comes from a file: named after
    the file, default effects and light, the file's size."""
    import numpy as np

    from ..scene import Camera, Scene
    w, h = size or (64, 64)
    cam = Camera(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]), 60.0,
                 0.05, 1000.0)
    return Scene(name=Path(path).name, path=None, camera=cam, width=w, height=h)


def frame_has_channel(path: str, conventions: str | None, key: str) -> bool:
    """Whether the frame at `path` has the `key` channel (motion, ao_truth) under its
    conventions, from the header where the file is an EXR."""
    from ..stages.gbuffer_load import header_conventions
    from ..io.conventions import load_conventions
    from ..io.decode import Channels
    from ..io.exr import exr_header, is_exr
    from ..io.formats import RawFrame, read_frame
    p = Path(path)
    try:
        if p.is_file() and is_exr(p):
            head = exr_header(p) or {}
            names = head.pop("__channels__", [])
            frame = RawFrame(str(p), {n: None for n in names}, 0, 0, head, "exr")
        elif p.is_file() and conventions is None:
            import numpy as np
            with np.load(p, allow_pickle=False) as data:
                return key in data.files
        else:
            frame = read_frame(p)
        conv = load_conventions(conventions) if conventions else \
            header_conventions(frame.header, str(p), frame.kind)
        return Channels(frame, conv).named(key)
    except (UserError, OSError, ValueError):
        return False


def write_sequence_report(out: Path, reports: list[dict]) -> Path:
    """`DIR/report.json` of a sequence render: the first frame's fields, `frames` N and
    per-frame totals (SPEC's frames layout)."""
    from ..files import write_atomic
    head = {k: v for k, v in reports[0].items() if k not in ("files", "png_ranges")}
    head["frames"] = len(reports)
    head["per_frame"] = [{"frame": k, "dir": f"frames/{k:04d}",
                          "total_device_ms": r["total_device_ms"], "wall_ms": r["wall_ms"],
                          "gbuffer": r.get("gbuffer_file")}
                         for k, r in enumerate(reports)]
    head["total_device_ms"] = float(sum(r["total_device_ms"] for r in reports))
    head["wall_ms"] = float(sum(r["wall_ms"] for r in reports))
    path = out / "report.json"
    write_atomic(path, lambda t: Path(t).write_text(json.dumps(head, indent=2) + "\n"))
    return path


def sequence_view_matrices(frames, conventions: str | None) -> list:
    """Each frame's world-to-view matrix where the conventions say it: the cameras file's
    entry for the frame (or the nearest earlier one), else the conventions' own
    `view_matrix` (one camera for every frame); None where neither does."""
    import numpy as np

    from ..io.conventions import load_conventions
    from ..io.sequence import camera_for, load_cameras
    loaded = load_conventions(conventions) if conventions else None
    if loaded is None:
        return [None] * len(frames)
    cams = None
    if loaded.conv.cameras is not None:
        from ..stages.gbuffer_load import resolve_relative
        cams = load_cameras(resolve_relative(loaded.conv.cameras, loaded.base_dir))
    fixed = (np.asarray(loaded.conv.view_matrix, float)
             if loaded.conv.view_matrix is not None else None)
    out = []
    for fr in frames:
        cam = camera_for(cams, fr.number) if cams is not None else None
        vm = cam.view_matrix if cam is not None and cam.view_matrix is not None else fixed
        out.append(None if vm is None else np.asarray(vm, float))
    return out


def motion_consumers(plan) -> list[tuple[str, str]]:
    """(node, stage) of every step that reads the G-buffer's motion port."""
    gnode = gbuffer_node_name(plan.graph)
    return [(step.node, step.stage) for step in plan.steps
            if any(tuple(ref) == (gnode, "motion") for ref in step.inputs.values())]


def check_motion(plan, frames, conventions: str | None, matrices) -> None:
    """A graph that reads motion vectors (temporal accumulation's reprojection) needs, on
    every frame, a motion channel in the file or that frame's camera (the conventions'
    cameras file or view_matrix), from which the camera's own motion is derived; else a
    `UserError` naming the frame, the channel and the fix."""
    users = motion_consumers(plan)
    if not users:
        return
    for fr, vm in zip(frames, matrices):
        if vm is not None or frame_has_channel(fr.path, conventions, "motion"):
            continue
        node, stage = users[0]
        raise UserError(f"frame {fr.number} has no motion channel, which node {node!r} "
                        f"({stage}) needs to reproject its history, and no camera to derive "
                        "it from", file=fr.path,
                        fix="export motion vectors with every frame (channels.motion in the "
                        "conventions; Blender: the Vector pass), or give per-frame cameras "
                        "(cameras: FILE in --conventions), or render a graph without "
                        "temporal accumulation")
