"""`clao sweep --gbuffer PATTERN`: techniques swept over imported frames, each frame a
combination, against the frame's own `ao_truth` channel (an engine's or Blender's
ray-traced AO). Frames are streamed: a combination loads its frame when it runs (each of
its renders reads the file again) and nothing keeps a frame's arrays after its row, so at
most the frame being rendered and its truth are in memory.

Rows have the columns of a scene sweep's (`jobs.run_job`), with `scene` the frame's file
name, `camera` its frame number and `reference_stage` "ao_truth"; they go through the same
writers (sweep.csv, sweep.json, sweep.md, pareto.png, images/).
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
from .reference import Reference

SSRT_NEEDED = ("imported frames without an ao_truth channel are compared against the "
               "screen-space reference (ao.ssrt), which this clao does not have yet")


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


def _job_id(frame_path: str, graph_file: str, overrides, seed: int) -> str:
    st = Path(frame_path).stat()
    text = json.dumps({"frame": frame_path, "size": st.st_size, "mtime": st.st_mtime_ns,
                       "graph": hashlib.sha256(Path(graph_file).read_bytes()).hexdigest()
                       if Path(graph_file).is_file() else graph_file,
                       "overrides": [[k, repr(v)] for k, v in overrides], "seed": seed},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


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
    from .jobs import Job, _timing, worker_identity
    from .metrics import as_json, compare, masked_flip
    from .sweep import (RowLog, SweepPlan, budget_summary, default_grid, graph_grid,
                        read_log, write_outputs, write_row_images, OUTPUT_FILES)

    t_start = time.perf_counter()
    conventions = resolve_conventions_arg(conventions)
    pattern = str(Path(pattern).expanduser().absolute())
    frames = check_sequence(pattern, conventions)
    for fr in frames:
        if not frame_has_channel(fr.path, conventions, "ao_truth"):
            raise UserError(f"frame {fr.number} has no ao_truth channel: {SSRT_NEEDED}",
                            file=fr.path, fix="export an AO pass (Blender: the AO pass, "
                            "channels.ao_truth in the conventions) with every frame")
    if len(spec.devices) > 1 or spec.devices[0] == "all":
        raise UserError("a --gbuffer sweep runs on one device", fix="give one --device")
    names = screen_space_graphs(spec.graphs)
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
    echo(f"sweep: {len(combos)} combinations over {len(frames)} imported frame(s) "
         f"({len(done)} already done), against each frame's ao_truth")
    log = RowLog(out, fresh=not resume)
    rows = []
    try:
        for k, fr, gname, overrides in combos:
            g0 = graphs[gname]
            g = imported_graph(g0, pattern if seq else fr.path, conventions, k if seq else 0)
            jid = _job_id(fr.path, g0.file, overrides, spec.seed)
            if jid in done:
                rows.append(done[jid])
                continue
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
                            outputs=["ao", "gbuffer.ao_truth", "gbuffer.mask"],
                            seed=spec.seed)
            ao = result.outputs["ao"]
            truth = result.outputs["gbuffer.ao_truth"]
            mask = result.outputs["gbuffer.mask"]
            metrics = compare(ao, truth, mask)
            flip, flip_map = masked_flip(ao, truth, mask)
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
                "flip_image": None, "mask_pixels": metrics["pixels"],
                "reference_key": f"ao_truth:{jid}", "reference_samples": None,
                "reference_stage": "ao_truth",
                "wall_ms": (time.perf_counter() - t0) * 1e3,
                "started_at": started_at, "finished_at": time.time(),
                "_ao": np.asarray(ao, np.float32), "_flip": np.asarray(flip_map, np.float32),
            }
            from .provenance import row_provenance
            row.update(row_provenance())
            ref = Reference(np.asarray(truth, np.float64), np.zeros_like(truth), mask,
                            {"key": row["reference_key"]})
            write_row_images(out, row, ref)
            del result, ao, truth, mask, ref, flip_map        # one frame at a time
            log.commit(row)
            rows.append(row)
    finally:
        log.close()
    refs = [{"scene": Path(fr.path).name, "camera": fr.number, "stage": "ao_truth",
             "file": fr.path} for fr in frames]
    meta = {"devices": [spec.devices[0]], "scheduler": None, "workers": 0,
            "wall_ms": (time.perf_counter() - t_start) * 1e3, "interrupted": False,
            "new_rows": len(rows) - len(done),
            "task_wall_ms": float(sum(r["wall_ms"] for r in rows)),
            "gbuffer": pattern, "conventions": conventions}
    spec.scenes = [pattern]
    spec.graphs = names
    analysis = write_outputs(out, rows, spec, SweepPlan([], {}, list(spec.devices),
                                                        grid_keys), refs, meta)
    echo(f"wrote {', '.join(str(out / f) for f in OUTPUT_FILES)}")
    echo(budget_summary(analysis))
    return rows
