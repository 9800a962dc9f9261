"""One sweep combination as a plain, pickleable `Job`, and `run_job`: render it, time it,
compare its `ao` with the reference, return a row. The same code runs in the client's
process and on a Dask worker, so the local path and the cluster path are one.

A worker keeps what it loaded (scenes, graphs, devices with their built kernels) between
jobs, so only its first job of a scene pays for loading and acceleration structures.
"""
from __future__ import annotations

import hashlib
import json
import os
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ClaoError, EnvironmentProblem, InternalError
from .metrics import as_json, compare, corrected_rmse, floor_too_high, noise_floor
from .reference import Reference, ReferenceRequest, ao_radius, gbuffer_node

_SCENES: dict = {}
_GRAPHS: dict = {}


def _mtime(source: str) -> float:
    try:
        return Path(source).stat().st_mtime
    except OSError:
        return 0.0


def load_scene_cached(source: str, camera: int = 0):
    """The scene at `source` (a path or a packaged name) through camera `camera`, loaded
    once per process (reloaded when the file changes)."""
    from ..scene import load_scene
    stamp = _mtime(source)
    hit = _SCENES.get(source)
    if hit is None or hit[0] != stamp:
        hit = (stamp, load_scene(source))
        _SCENES[source] = hit
    return hit[1].with_camera(camera)


def load_graph_cached(source: str):
    from ..graph.spec import load_graph
    stamp = _mtime(source)
    hit = _GRAPHS.get(source)
    if hit is None or hit[0] != stamp:
        hit = (stamp, load_graph(source))
        _GRAPHS[source] = hit
    return hit[1]


def file_digest(source: str) -> str:
    """Content hash of a scene or graph file (a packaged name hashes its packaged file)."""
    from ..resources import resolve_named
    for kind in ("graphs", "scenes"):
        p = resolve_named(kind, source)
        if p is not None:
            return hashlib.sha256(Path(p).read_bytes()).hexdigest()[:16]
    return "missing"


@dataclass(frozen=True)
class Job:
    """One combination: scene (path or packaged name) and camera, size, graph, parameter
    overrides, seed and timing runs; `device` None means the worker's own (`$CLAO_DEVICE`,
    else clao's default). `reference` says which reference its `ao` is compared with."""
    scene: str
    camera: int
    size: tuple[int, int]
    graph: str
    overrides: tuple = ()                 # sorted (NODE.PARAM, value) pairs
    runs: int = 3
    seed: int = 0
    device: str | None = None
    reference: ReferenceRequest | None = None
    grid_keys: tuple = ()                 # the sweep's grid columns, for the row
    id: str = ""
    labels: dict = field(default_factory=dict, compare=False, hash=False)


def job_id(scene: str, camera: int, size, graph: str, overrides, seed: int,
           reference_key: str) -> str:
    """Stable identity of a combination (what `--resume` matches on): its inputs' content,
    not the device or worker that runs it."""
    text = json.dumps({"scene": file_digest(scene), "scene_name": scene, "camera": camera,
                       "size": list(size), "graph": file_digest(graph), "graph_name": graph,
                       "overrides": [[k, repr(v)] for k, v in overrides], "seed": seed,
                       "reference": reference_key}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def worker_identity() -> dict:
    """{"worker", "worker_pid", "host"}: the Dask worker's name, or "local"."""
    name = "local"
    try:
        from distributed import get_worker
        name = str(get_worker().name)
    except (ImportError, ValueError):
        pass
    return {"worker": name, "worker_pid": os.getpid(), "host": socket.gethostname()}


def _stage_ms(stage: dict) -> float:
    return stage["device_ms"] if stage["device_ms"] is not None else stage["host_ms"]


def run_job(job: Job, reference: Reference) -> dict:
    """Render `job` once to warm up, then `job.runs` times; return its row: per-node and
    total median ms (every node after the G-buffer), metrics against `reference` over its
    mask, noise floor and corrected RMSE, device and worker. OpenCL's own errors come back
    as clao's: they cross from a Dask worker to the client, and PyOpenCL's do not pickle."""
    try:
        return _run_job(job, reference)
    except ClaoError:
        raise
    except Exception as exc:
        portable = portable_opencl_error(exc, job.device)
        if portable is None:
            raise
        raise portable from None


def portable_opencl_error(exc: Exception, device) -> "ClaoError | None":
    """A picklable clao error for a PyOpenCL exception (None for any other): LogicError is
    a bug (exit 1), the rest the environment (exit 3)."""
    if not type(exc).__module__.startswith("pyopencl"):
        return None
    import pyopencl as cl
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    where = f"device {device}" if device else "the worker's device"
    if isinstance(exc, cl.LogicError):
        return InternalError(f"OpenCL refused a call on {where}: {text}",
                             fix="this is a bug in clao: please report it with --debug output")
    return EnvironmentProblem(f"OpenCL failed on {where}: {text}",
                              fix="try another --device or update its driver")


def _run_job(job: Job, reference: Reference) -> dict:
    from ..api import render
    from ..device import get_device

    t0 = time.perf_counter()
    started_at = time.time()
    scene = load_scene_cached(job.scene, job.camera)
    graph = load_graph_cached(job.graph)
    overrides = dict(job.overrides)
    params = graph.validated_params(overrides, scene=scene)
    node, radius_param, radius = ao_radius(graph, params)
    gnode = gbuffer_node(graph)
    dev = get_device(job.device)
    kwargs = dict(device=dev, size=job.size, overrides=overrides, outputs=["ao"],
                  seed=job.seed)
    result = render(scene, graph, **kwargs)           # warm-up: kernel builds, BVH, caches
    per_node: dict[str, list[float]] = {}
    totals, gbuffer_ms = [], []
    for _ in range(max(1, job.runs)):
        result = render(scene, graph, **kwargs)
        total = 0.0
        for s in result.report["stages"]:
            ms = _stage_ms(s)
            per_node.setdefault(s["node"], []).append(ms)
            if s["node"] == gnode:
                gbuffer_ms.append(ms)
            else:
                total += ms
        totals.append(total)
    ao = result.outputs["ao"]
    metrics = compare(ao, reference.ao, reference.mask)
    floor = noise_floor(reference.stderr, reference.mask)
    info = dev.info()
    row = {
        "id": job.id, "scene": scene.name, "scene_file": job.scene, "camera": job.camera,
        "size": f"{job.size[0]}x{job.size[1]}", "width": job.size[0], "height": job.size[1],
        "graph": graph.name, "technique": graph.name, "ao_node": node,
        "ao_stage": graph.nodes[node].stage, "radius": radius,
        "params": {k: overrides[k] for k in job.grid_keys if k in overrides},
        "seed": job.seed,
        "device": info["name"], "platform": info["platform"], "driver": info["driver"],
        "device_type": info["type"], **worker_identity(),
        "runs": max(1, job.runs),
        "time_ms": float(np.median(totals)),
        "gbuffer_ms": float(np.median(gbuffer_ms)) if gbuffer_ms else None,
        "stage_ms": {n: float(np.median(v)) for n, v in per_node.items() if n != gnode},
        "mae": metrics["mae"], "rmse": metrics["rmse"],
        "rmse_corrected": corrected_rmse(metrics["rmse"], floor), "noise_floor": floor,
        "floor_warning": floor_too_high(metrics["rmse"], floor),
        "psnr": as_json(metrics["psnr"]),
        "psnr_note": "" if as_json(metrics["psnr"]) is not None or metrics["pixels"] == 0
        else "identical to the reference: PSNR infinite, stored as null",
        "ssim": metrics["ssim"], "bias": metrics["bias"], "mask_pixels": metrics["pixels"],
        "reference_key": reference.key, "reference_samples": reference.meta.get("samples"),
        "reference_stage": reference.meta.get("stage"),
        "wall_ms": (time.perf_counter() - t0) * 1e3,
        "started_at": started_at, "finished_at": time.time(),
    }
    from .provenance import row_provenance
    row.update(row_provenance())
    row.update(job.labels)
    # the AO image travels back with the row (a worker writes no files); the client writes
    # it beside the sweep and drops it from the row (`sweep.write_row_images`)
    row["_ao"] = np.asarray(ao, np.float32)
    return row


def reference_task(req: ReferenceRequest) -> Reference:
    """Compute a reference where this runs (a worker: on its own device)."""
    from .reference import compute_reference
    device = os.environ.get("CLAO_DEVICE") or None
    try:
        return compute_reference(req, device=device)
    except ClaoError:
        raise
    except Exception as exc:             # to the client as a picklable clao error
        portable = portable_opencl_error(exc, device)
        if portable is None:
            raise
        raise portable from None
