"""`clao sweep --gbuffer PATTERN`: techniques swept over imported frames, each frame a
combination, against the frame's own `ao_truth` channel (an engine's or Blender's
ray-traced AO) where it has one, else against the screen-space reference: `ao.ssrt`
converged on the frame's G-buffer (`reference.screen_reference_graph`: SCREEN_RAYS rays a
pixel, steps of at most one pixel, thickness = the radius, one layer), which is what the
depth buffer holds, not ray-traced truth: a technique's error against it is its own
approximation only, never what the depth buffer leaves out.

The choice is made per frame, so a sequence whose frames mix both is compared frame by
frame against the best each offers, and every row says which (`reference_stage`
"ao_truth" or "ao.ssrt", `reference_definition` in words); sweep.md and the report say
so at the top whenever any row is against the screen-space reference. A row against
`ao_truth` also carries where its error comes from, as a scene sweep's rows do
(`jobs.screen_columns`): its AO against the frame's screen-space reference
(`M_vs_screen_ref`) and that reference against the truth (`screen_ref_M`); a row against
the screen-space reference has only the first (its error), there being no truth to rate
the reference by.

A frame's screen-space reference is cached beside the ray-traced ones
(`ReferenceCache`), keyed on the frame's content (its file's bytes, the conventions and
cameras files, its place in the sequence), the radius, the estimator's settings and the
sources of `ao.ssrt` and `gbuffer.load` (`screen_estimator_version`).

Frames are streamed: a combination loads its frame when it runs (each of its renders, and
the screen-space reference's, reads the file again) and nothing keeps a frame's arrays
after its rows; only the current frame's references (H x W each) are held between rows,
so at most the frame being rendered and its reference are in memory.

Rows have the columns of a scene sweep's (`jobs.run_job`), with `scene` the frame's file
name and `camera` its frame number; they go through the same writers (sweep.csv,
sweep.json, sweep.md, pareto.png, images/).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import time
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..graph.roles import ao_radius
from .reference import (REFERENCE_SEED, SCREEN_RAYS, SCREEN_STAGE, Reference,
                        ReferenceCache, ReferenceRequest, screen_estimator_version,
                        screen_reference_graph)

TRUTH_STAGE = "ao_truth"
TRUTH_DEFINITION = "ao_truth: the frame's own ray-traced AO channel"
SCREEN_DEFINITION = (f"screen-space reference, not ray-traced truth: {SCREEN_STAGE} converged "
                     f"on the frame's depth buffer ({SCREEN_RAYS} rays a pixel, steps of at "
                     "most one pixel, thickness = radius, one layer)")


def reference_note(rows: list[dict]) -> str | None:
    """One sentence saying what the rows of an imported sweep were compared against, or
    None when every row is against ray-traced truth (a scene's or a file's)."""
    screen = sorted({str(r.get("camera")) for r in rows
                     if r.get("reference_stage") == SCREEN_STAGE}, key=_as_number)
    if not screen:
        return None
    truth = [r for r in rows if r.get("reference_stage") == TRUTH_STAGE]
    which = "every row" if not truth else f"the rows of frame(s) {', '.join(screen)}"
    return (f"Errors of {which} are against the screen-space reference ({SCREEN_STAGE} "
            f"converged on the frame's depth buffer: {SCREEN_RAYS} rays a pixel, steps of at "
            "most one pixel, thickness = radius, one layer), which is what the depth buffer "
            "holds, not ray-traced truth: they measure each technique's own approximation and "
            "miss what the depth buffer leaves out (those frames have no ao_truth channel)" + ("; the other rows are against their frame's ao_truth "
                                   "channel." if truth else "."))


def _as_number(text: str):
    try:
        return (0, int(text))
    except ValueError:
        return (1, text)


def _hash_file(h, path: Path) -> None:
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)


def frame_content_hash(frame_path: str, conventions: str | None, number: int) -> str:
    """sha256 of what a frame's decoded G-buffer depends on: the file's bytes, the
    conventions (a file's bytes or a preset's name) and, where they name a cameras file,
    its bytes and the frame's number (which entry applies); identical frames of a sequence
    without a cameras file share one."""
    from ..io.conventions import load_conventions
    h = hashlib.sha256()
    _hash_file(h, Path(frame_path))
    if conventions is not None:
        if Path(conventions).is_file():
            _hash_file(h, Path(conventions))
        else:
            h.update(f"preset {conventions}".encode())
        loaded = load_conventions(conventions)
        if loaded is not None and loaded.conv.cameras is not None:
            from ..stages.gbuffer_load import resolve_relative
            cams = Path(resolve_relative(loaded.conv.cameras, loaded.base_dir))
            h.update(f"\ncameras, frame {int(number)}\n".encode())
            if cams.is_file():
                _hash_file(h, cams)
    return h.hexdigest()


def screen_reference_key(content_hash: str, radius: float) -> str:
    """The cache key of a frame's screen-space reference at `radius`."""
    text = json.dumps({"kind": "imported screen-space reference", "frame": content_hash,
                       "radius": float(radius), "rays": SCREEN_RAYS, "march": "linear",
                       "thickness": "radius", "layers": 1, "seed": REFERENCE_SEED,
                       "estimator": screen_estimator_version("gbuffer.load")},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def screen_reference(source: str, index: int, frame_path: str, number: int,
                     conventions: str | None, radius: float, device, *,
                     cache: ReferenceCache | None = None,
                     content_hash: str | None = None) -> tuple[Reference, bool]:
    """(the screen-space reference of frame `index` of `source` (a file or a pattern) at
    `radius`, whether it came from the cache): `ao.ssrt` converged on the frame's own
    G-buffer, on `device`; computed once and cached."""
    from ..rendering import render
    from ..io.formats import frame_size
    from ..graph.imported import imported_scene
    cache = cache or ReferenceCache()
    key = screen_reference_key(content_hash or frame_content_hash(frame_path, conventions,
                                                                   number), radius)
    hit = cache.get(key)
    if hit is not None:
        return hit, True
    size = frame_size(frame_path)
    params = {"path": str(source), "frame": int(index)}
    if conventions:
        params["conventions"] = conventions
    req = ReferenceRequest(scene=frame_path, camera=int(number),
                           size=tuple(size) if size else (0, 0), gbuffer_stage="gbuffer.load",
                           gbuffer_params=tuple(sorted(params.items())), max_distance=radius)
    t0 = time.perf_counter()
    result = render(imported_scene(frame_path, size), screen_reference_graph(req),
                    device=device, outputs=["ao", "mask"], seed=REFERENCE_SEED)
    ao, mask = result.outputs["ao"], result.outputs["mask"]
    info = device.info()
    meta = {"key": key, "stage": SCREEN_STAGE, "device": info["name"],
            "driver": info["driver"], "samples": SCREEN_RAYS, "max_distance": float(radius),
            "size": list(ao.shape[1::-1]), "scene": frame_path, "camera": int(number),
            "ms": (time.perf_counter() - t0) * 1e3, "noise_floor": None,
            "estimator": screen_estimator_version("gbuffer.load"),
            "definition": SCREEN_DEFINITION,
            "screen": {"stage": SCREEN_STAGE, "rays": SCREEN_RAYS, "march": "linear",
                       "thickness": "radius", "layers": 1}}
    ref = Reference(np.asarray(ao, np.float32), np.zeros_like(ao, np.float32),
                    np.asarray(mask, np.float32), meta)
    cache.put(ref)
    return ref, False


def screen_space_graphs(names: list[str] | None) -> list[str]:
    """The graphs to sweep over imported frames: those given, else every packaged
    technique graph whose stages need no scene geometry."""
    from ..graph.spec import load_graph
    from .sweep import _technique_graphs
    chosen = names if names else _technique_graphs()
    out = []
    for name in chosen:
        g = load_graph(name)
        tracing = [n for n, s in g.nodes.items() if s.stage_cls.needs_scene and
                   s.stage_cls.family() != "gbuffer"]
        if tracing:
            if names:
                raise UserError(f"graph {g.name!r} ray-traces the scene (node {tracing[0]!r}"
                                f", {g.nodes[tracing[0]].stage}) and imported frames have "
                                "no geometry", file=g.file,
                                fix="sweep screen-space graphs over --gbuffer frames")
            continue
        out.append(name)
    if not out:
        raise UserError("no screen-space graph to sweep over imported frames",
                        fix="give --graph GRAPH")
    return out


def _graphs_with_motion(names: list[str], named: bool, frames, conventions
                        ) -> tuple[list[str], list[str]]:
    """The graphs whose motion input every frame can feed: each frame is rendered on its
    own, so a graph that reads motion vectors (temporal accumulation, a pass-through on a
    single frame) still needs the channel. Where frames lack it such a graph is left out
    (returned second) when the graphs were chosen by default, and a `UserError` naming the
    frame and the channel when it was asked for."""
    from ..graph.imported import frame_has_channel, gbuffer_node_name
    from ..graph.spec import load_graph
    keep, dropped, missing = [], [], None
    for name in names:
        g = load_graph(name)
        gnode = gbuffer_node_name(g)
        users = [n for n, node in g.nodes.items()
                 if any(tuple(ref) == (gnode, "motion") for ref in node.inputs.values())]
        if users and missing is None:
            missing = next((fr for fr in frames
                            if not frame_has_channel(fr.path, conventions, "motion")), False)
        if users and missing:
            if named:
                raise UserError(f"frame {missing.number} has no motion channel, which graph "
                                f"{g.name!r} (node {users[0]!r}, "
                                f"{g.nodes[users[0]].stage}) reads", file=missing.path,
                                fix="export motion vectors with every frame (channels.motion "
                                "in the conventions), or sweep graphs without temporal "
                                "accumulation")
            dropped.append(name)
            continue
        keep.append(name)
    if not keep:
        raise UserError("no screen-space graph to sweep over imported frames",
                        fix="give --graph GRAPH")
    return keep, dropped


def _job_id(frame_path: str, graph_file: str, overrides, seed: int,
            reference: str | None = None) -> str:
    """The row's id: the frame file's identity, the graph, the overrides and the seed, and
    for a row against the screen-space reference that estimator's version (so a changed
    ao.ssrt never resumes a stale row)."""
    st = Path(frame_path).stat()
    content = {"frame": frame_path, "size": st.st_size, "mtime": st.st_mtime_ns,
               "graph": hashlib.sha256(Path(graph_file).read_bytes()).hexdigest()
               if Path(graph_file).is_file() else graph_file,
               "overrides": [[k, repr(v)] for k, v in overrides], "seed": seed}
    if reference is not None:             # absent for ao_truth: earlier ids stay valid
        content["reference"] = reference
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:20]


def run_imported_sweep(spec, pattern: str, conventions: str | None, out_dir, *,
                       resume: bool = False, echo=print) -> list[dict]:
    """Sweep `spec`'s graphs and grid over the frames of `pattern` (checked first), in this
    process on the spec's first device; write the sweep's files; return the rows."""
    from ..rendering import render
    from ..device import get_device
    from ..graph.spec import load_graph
    from ..graph.imported import (check_sequence, frame_has_channel, imported_graph,
                               imported_scene, resolve_conventions_arg)
    from ..io.formats import frame_size
    from .jobs import SCREEN_METRICS, Job, _timing, screen_columns, worker_identity
    from .metrics import as_json, compare, masked_flip
    from .sweep import (RowLog, SweepPlan, budget_summary, default_grid, graph_grid,
                        read_log, write_outputs, write_row_images, OUTPUT_FILES)

    t_start = time.perf_counter()
    conventions = resolve_conventions_arg(conventions)
    pattern = str(Path(pattern).expanduser().absolute())
    frames = check_sequence(pattern, conventions)
    # per frame: its own ray-traced AO where it has one, else the screen-space reference
    has_truth = {fr.path: frame_has_channel(fr.path, conventions, "ao_truth")
                 for fr in frames}
    if len(spec.devices) > 1 or spec.devices[0] == "all":
        raise UserError("a --gbuffer sweep runs on one device", fix="give one --device")
    names = screen_space_graphs(spec.graphs)
    names, dropped = _graphs_with_motion(names, bool(spec.graphs), frames, conventions)
    if dropped:
        echo(f"left out {', '.join(dropped)}: they read motion vectors, which frame(s) of "
             "this sequence do not have")
    graphs = {n: load_graph(n) for n in names}
    grids = {n: (graph_grid(spec, g) if spec.grid else default_grid(g))
             for n, g in graphs.items()}
    grid_keys = sorted({k for grid in grids.values() for k in grid})
    seq = len(frames) > 1
    combos = []
    for k, fr in enumerate(frames):
        for gname, g in graphs.items():
            keys = sorted(grids[gname])
            for values in itertools.product(*(grids[gname][key] for key in keys)):
                combos.append((k, fr, gname, tuple(zip(keys, values))))
    dev = get_device(spec.devices[0])
    out = Path(out_dir)
    done = {r["id"]: r for r in read_log(out)} if resume else {}
    n_truth = sum(has_truth.values())
    against = ("each frame's ao_truth" if n_truth == len(frames) else
               "the screen-space reference (ao.ssrt converged on each frame's depth buffer, "
               "not ray-traced truth)" if n_truth == 0 else
               f"ao_truth on {n_truth} frame(s), the screen-space reference (ao.ssrt, not "
               f"ray-traced truth) on {len(frames) - n_truth}")
    echo(f"sweep: {len(combos)} combinations over {len(frames)} imported frame(s) "
         f"({len(done)} already done), against {against}")
    log = RowLog(out, fresh=not resume)
    cache = ReferenceCache()
    rows = []
    refs: dict[tuple[str, float], dict] = {}       # the references table, one per use
    current: dict = {"frame": None, "hash": None, "screen": {}}
    try:
        for k, fr, gname, overrides in combos:
            g0 = graphs[gname]
            g = imported_graph(g0, pattern if seq else fr.path, conventions, k if seq else 0)
            truth_here = has_truth[fr.path]
            jid = _job_id(fr.path, g0.file, overrides, spec.seed, None if truth_here else
                          f"{SCREEN_STAGE}:{screen_estimator_version('gbuffer.load')}")
            if jid in done:
                rows.append(done[jid])
                continue
            if current["frame"] != fr.path:            # a new frame: drop the last one's
                current.update(frame=fr.path, hash=None, screen={})
            t0 = time.perf_counter()
            started_at = time.time()
            size = frame_size(fr.path)
            scene = imported_scene(fr.path, size)
            ov = dict(overrides)
            params = g.validated_params(ov, scene=scene)
            node, _, radius = ao_radius(g, params)
            job = Job(fr.path, fr.number, tuple(size) if size else (0, 0), g0.file,
                      overrides, spec.runs, spec.seed, spec.devices[0], None,
                      tuple(grid_keys), jid)
            timing = _timing(job, scene, g, dev, spec.runs)
            result = render(scene, g, device=dev, overrides=ov,
                            outputs=["ao", "gbuffer.mask"] +
                            (["gbuffer.ao_truth"] if truth_here else []), seed=spec.seed)
            ao = result.outputs["ao"]
            mask = result.outputs["gbuffer.mask"]
            sref = None
            if np.isfinite(radius):
                if float(radius) not in current["screen"]:
                    if current["hash"] is None:
                        current["hash"] = frame_content_hash(fr.path, conventions, fr.number)
                    got, cached = screen_reference(
                        pattern if seq else fr.path, k if seq else 0, fr.path, fr.number,
                        conventions, float(radius), dev, cache=cache,
                        content_hash=current["hash"])
                    current["screen"][float(radius)] = got
                    refs.setdefault((fr.path, float(radius)), {
                        **{key: got.meta.get(key) for key in (
                            "key", "stage", "device", "samples", "max_distance", "size",
                            "noise_floor", "definition")},
                        "scene": Path(fr.path).name, "camera": fr.number, "file": fr.path,
                        "ms": got.meta.get("ms", 0.0) if not cached else 0.0,
                        "cached": cached})
                sref = current["screen"][float(radius)]
            elif not truth_here:
                raise UserError(f"graph {g0.name!r}: the screen-space reference needs a "
                                f"finite AO radius, and {node}'s is {radius}",
                                file=fr.path, fix=f"give {node}.radius a finite value, "
                                "or export the frame's ray-traced AO as ao_truth")
            if truth_here:
                truth = result.outputs["gbuffer.ao_truth"]
                ref = Reference(np.asarray(truth, np.float64), np.zeros_like(truth), mask,
                                {"key": f"{TRUTH_STAGE}:{jid}"},
                                None if sref is None else sref.ao)
                ref_key, ref_stage, definition = ref.key, TRUTH_STAGE, TRUTH_DEFINITION
                refs.setdefault((fr.path, -1.0), {
                    "scene": Path(fr.path).name, "camera": fr.number, "stage": TRUTH_STAGE,
                    "file": fr.path, "definition": TRUTH_DEFINITION,
                    "size": list(size or ())})
            else:
                ref = sref
                truth = ref.ao
                ref_key, ref_stage, definition = ref.key, SCREEN_STAGE, SCREEN_DEFINITION
            metrics = compare(ao, truth, mask)
            flip, flip_map = masked_flip(ao, truth, mask)
            if truth_here:       # where the error comes from: technique, or depth buffer
                screen_cols = screen_columns(ao, ref)
            else:                # the reference is the screen-space one; no truth to rate it
                own = {**metrics, "flip": flip}
                screen_cols = {**{f"{m}_vs_screen_ref": as_json(own[m])
                                  for m in SCREEN_METRICS},
                               **{f"screen_ref_{m}": None for m in SCREEN_METRICS}}
            info = dev.info()
            w, h = result.report["size"]
            row = {
                "id": jid, "scene": Path(fr.path).name, "scene_file": fr.path,
                "camera": fr.number, "frame": fr.number, "size": f"{w}x{h}", "width": w,
                "height": h, "graph": g0.name, "technique": g0.name, "ao_node": node,
                "ao_stage": g.nodes[node].stage, "radius": radius,
                "params": {key: ov[key] for key in grid_keys if key in ov},
                "seed": spec.seed, "device": info["name"], "platform": info["platform"],
                "driver": info["driver"], "device_type": info["type"],
                "device_spec": spec.devices[0], **worker_identity(), **timing,
                "mae": metrics["mae"], "rmse": metrics["rmse"],
                "rmse_corrected": metrics["rmse"], "noise_floor": 0.0,
                "floor_warning": False, "psnr": as_json(metrics["psnr"]),
                "psnr_note": "" if as_json(metrics["psnr"]) is not None or
                metrics["pixels"] == 0 else "identical to the reference: PSNR infinite, "
                "stored as null",
                "ssim": metrics["ssim"], "bias": metrics["bias"], "flip": as_json(flip),
                "flip_image": None, "mask_pixels": metrics["pixels"], **screen_cols,
                "reference_key": ref_key, "reference_samples":
                None if truth_here else SCREEN_RAYS,
                "reference_stage": ref_stage, "reference_definition": definition,
                "wall_ms": (time.perf_counter() - t0) * 1e3,
                "started_at": started_at, "finished_at": time.time(),
                "_ao": np.asarray(ao, np.float32), "_flip": np.asarray(flip_map, np.float32),
            }
            from .provenance import row_provenance
            row.update(row_provenance())
            write_row_images(out, row, ref)
            del result, ao, truth, mask, ref, sref, flip_map   # one frame at a time
            log.commit(row)
            rows.append(row)
    finally:
        log.close()
    for r in rows:                       # what resumed rows were compared against
        screen = r.get("reference_stage") == SCREEN_STAGE
        key = (r.get("scene_file"), float(r["radius"]) if screen else -1.0)
        if key not in refs:
            refs[key] = {"scene": r.get("scene"), "camera": r.get("camera"),
                         "stage": r.get("reference_stage"), "file": r.get("scene_file"),
                         "definition": r.get("reference_definition"),
                         "size": [r.get("width"), r.get("height")],
                         **({"key": r.get("reference_key"), "samples": SCREEN_RAYS,
                             "device": r.get("device"),
                             "max_distance": r.get("radius"), "cached": True}
                            if screen else {})}
    meta = {"devices": [spec.devices[0]], "scheduler": None, "workers": 0,
            "wall_ms": (time.perf_counter() - t_start) * 1e3, "interrupted": False,
            "new_rows": len(rows) - len(done),
            "task_wall_ms": float(sum(r["wall_ms"] for r in rows)),
            "gbuffer": pattern, "conventions": conventions,
            "reference_note": reference_note(rows)}
    spec.scenes = [pattern]
    spec.graphs = names
    analysis = write_outputs(out, rows, spec, SweepPlan([], {}, list(spec.devices),
                                                        grid_keys), list(refs.values()), meta)
    echo(f"wrote {', '.join(str(out / f) for f in OUTPUT_FILES)}")
    if meta["reference_note"]:
        echo(meta["reference_note"])
    echo(budget_summary(analysis))
    return rows
