"""One sweep combination as a plain, pickleable `Job`, and `run_job`: render it, time it,
compare its `ao` with the reference, return a row. The same code runs in the client's
process and on a Dask worker, so the local path and the cluster path are one.

A worker keeps what it loaded (scenes, graphs, devices with their built kernels) between
jobs, so only its first job of a scene pays for loading and acceleration structures.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ClaoError, EnvironmentProblem, InternalError
from .metrics import as_json, compare, corrected_rmse, floor_too_high, noise_floor
from .intervals import seed_of
from ..graph.roles import ao_radius, gbuffer_node, image_node, shading_outputs
from .reference import Reference, ReferenceRequest, definition_label

from .inputs import file_digest, load_graph_cached, load_scene_cached  # noqa: F401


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
    runs: int = 5
    seed: int = 0
    device: str | None = None
    reference: ReferenceRequest | None = None
    grid_keys: tuple = ()                 # the sweep's grid columns, for the row
    id: str = ""
    labels: dict = field(default_factory=dict, compare=False, hash=False)
    frames: int = 1                       # > 1: a sequence; `reference` is its last frame's


def job_id(scene: str, camera: int, size, graph: str, overrides, seed: int,
           reference_key: str, frames: int = 1) -> str:
    """Stable identity of a combination (what `--resume` matches on): its inputs' content,
    not the device or worker that runs it."""
    content = {"scene": file_digest(scene), "scene_name": scene, "camera": camera,
               "size": list(size), "graph": file_digest(graph), "graph_name": graph,
               "overrides": [[k, repr(v)] for k, v in overrides], "seed": seed,
               "reference": reference_key}
    if frames != 1:                      # single frames keep the ids they always had
        content["frames"] = int(frames)
    text = json.dumps(content, sort_keys=True)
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


def worker_ready() -> int:
    """Import where this runs what `run_job` imports before its clock starts (this
    module, by unpickling this function; the renderer, with the stages and PyOpenCL; the
    metrics): called on every worker while a sweep's cluster starts, so that a worker's
    first task does not wait for them (1-2 s on a loaded machine, which the client's own
    process, having rendered already, does not pay). Returns the process id."""
    import importlib
    for name in ("..device", "..rendering", ".metrics"):
        importlib.import_module(name, __package__)
    return os.getpid()


def run_jobs(jobs: list[Job], reference: Reference) -> tuple[list[dict], Exception | None]:
    """Several jobs of one reference, one after another where this runs: a sweep's Dask
    task when jobs go in chunks (`cluster.job_chunks`). Returns the rows and, if a job
    failed, its (portable) error with the rows finished before it, so that the client
    commits those rows, as one task a job would have, before it raises the error."""
    rows = []
    for job in jobs:
        try:
            rows.append(run_job(job, reference))
        except Exception as exc:     # noqa: BLE001 - handed to the client, which raises it
            return rows, exc
    return rows, None


def _stage_ms(stage: dict) -> float:
    return stage["device_ms"] if stage["device_ms"] is not None else stage["host_ms"]


def run_job(job: Job, reference: Reference) -> dict:
    """Render `job` once to warm up, then time it (`intervals.timed_runs`: at least
    `job.runs` and 5 runs, more while the median's interval is wide); return its row: per-node
    and total median ms (every node after the G-buffer) with the total's 95 % interval,
    metrics against `reference` over its mask (FLIP of the AO and of the shaded image
    included), noise floor and corrected RMSE, device and worker. OpenCL's own errors come back
    as clao's: they cross from a Dask worker to the client, and PyOpenCL's do not pickle."""
    with portable_errors(job.device):
        return _run_job(job, reference)


@contextlib.contextmanager
def portable_errors(device):
    """Within the block, PyOpenCL's exceptions become picklable clao errors
    (`portable_opencl_error`), so that they reach a Dask client; clao's own pass as they
    are."""
    try:
        yield
    except ClaoError:
        raise
    except Exception as exc:
        portable = portable_opencl_error(exc, device)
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


def _measure(scene, graph, kwargs, gnode: str):
    """One timed render: (ms of every node after the G-buffer, {node: ms}, G-buffer ms)."""
    from ..rendering import render
    result = render(scene, graph, **kwargs)
    total, nodes, gbuffer_ms = 0.0, {}, None
    for s in result.report["stages"]:
        ms = _stage_ms(s)
        nodes[s["node"]] = ms
        if s["node"] == gnode:
            gbuffer_ms = ms
        else:
            total += ms
    return total, nodes, gbuffer_ms


def _timing(job: Job, scene, graph, dev, runs: int, max_runs: int | None = None) -> dict:
    """Warm up once, then `timed_runs`: the row's timing columns, G-buffer ms apart."""
    from ..rendering import render
    from .intervals import MAX_RUNS, timed_runs
    gnode = gbuffer_node(graph)
    kwargs = dict(device=dev, size=job.size, overrides=dict(job.overrides), outputs=["ao"],
                  seed=job.seed)
    render(scene, graph, **kwargs)                     # warm-up: kernel builds, BVH, caches
    gbuffer = []

    def measure():
        total, nodes, g = _measure(scene, graph, kwargs, gnode)
        if g is not None:
            gbuffer.append(g)
        return total, {n: ms for n, ms in nodes.items() if n != gnode}

    fields = timed_runs(measure, seed=seed_of(job.id), runs=runs,
                        max_runs=MAX_RUNS if max_runs is None else max_runs)
    fields["gbuffer_ms"] = float(np.median(gbuffer)) if gbuffer else None
    return fields


def shaded_flip(result, job: Job, scene, graph, dev, reference: Reference):
    """FLIP of the graph's shaded `image` (in `result`, rendered with `shading_outputs`)
    against the same node shading the reference AO instead (same kernel, same G-buffer),
    over the mask; None without such an output."""
    from ..stages import run_stage
    from .metrics import masked_flip
    where = image_node(graph)
    if where is None or "image" not in result.outputs:
        return None
    node, port = where
    spec = graph.nodes[node]
    params = graph.validated_params(dict(job.overrides), scene=scene)[node]   # as rendered
    inputs = {p: result.outputs[f"{src}.{sport}"] for p, (src, sport) in spec.inputs.items()
              if p != "ao"}
    inputs["ao"] = np.asarray(reference.ao, np.float32)
    shaded = run_stage(spec.stage, inputs, result.view, dev, scene=scene, params=params,
                       node=node)[port]
    value, _ = masked_flip(result.outputs["image"], shaded, reference.mask, linear=True)
    return value


def timed_work(graph, params, nodes, size, scene) -> dict:
    """taps_per_pixel, bytes_per_pixel (and tap_bytes_, flops_per_pixel) of the timed
    `nodes` together (`Stage.work`: device-independent); None where one of them does not
    state its work."""
    keys = ("taps_per_pixel", "bytes_per_pixel", "tap_bytes_per_pixel", "flops_per_pixel")
    total = dict.fromkeys(keys, 0.0)
    for node in nodes:
        cls = graph.nodes[node].stage_cls
        work = cls.work(params[node], size[0], size[1], scene, set(graph.nodes[node].inputs)) \
            if not cls.on_host else None
        if work is None:
            return dict.fromkeys(keys)
        for k, v in work.per_pixel().items():
            total[k] += v
    return total if nodes else dict.fromkeys(keys)


def _run_job(job: Job, reference: Reference) -> dict:
    from ..rendering import render
    from ..device import get_device
    from .metrics import masked_flip

    t0 = time.perf_counter()
    started_at = time.time()
    scene = load_scene_cached(job.scene, job.camera)
    graph = load_graph_cached(job.graph)
    overrides = dict(job.overrides)
    params = graph.validated_params(overrides, scene=scene)
    node, radius_param, radius = ao_radius(graph, params)
    dev = get_device(job.device)
    sequence = {}
    if job.frames > 1:
        # a sequence: per-frame time, the last frame's AO against its reference, and the
        # temporal columns (`evidence.temporal`)
        from .temporal import measure_sequence
        seq = measure_sequence(job, scene, graph, dev, reference)
        timing, result, scene = seq.timing, seq.result, seq.scene
        sequence = seq.columns
    else:
        timing = _timing(job, scene, graph, dev, job.runs)
        # the same seed renders the same AO: one more render, untimed, gives the AO and what
        # the shaded image's FLIP needs
        result = render(scene, graph, device=dev, size=job.size, overrides=overrides,
                        outputs=["ao", *shading_outputs(graph)], seed=job.seed)
    ao = result.outputs["ao"]
    metrics = compare(ao, reference.ao, reference.mask)
    screen = screen_columns(ao, reference)
    flip, flip_ao_map = masked_flip(ao, reference.ao, reference.mask)
    floor = noise_floor(reference.stderr, reference.mask)
    info = dev.info()
    timed = timing.get("stage_ms") or {}
    work = timed_work(graph, params, list(timed), job.size, scene)
    row = {
        "id": job.id, "scene": scene.name, "scene_file": job.scene, "camera": job.camera,
        "size": f"{job.size[0]}x{job.size[1]}", "width": job.size[0], "height": job.size[1],
        "graph": graph.name, "technique": graph.name, "ao_node": node,
        "ao_stage": graph.nodes[node].stage, "radius": radius,
        "params": {k: overrides[k] for k in job.grid_keys if k in overrides},
        "seed": job.seed, "frames": int(job.frames),
        "device": info["name"], "platform": info["platform"], "driver": info["driver"],
        "device_type": info["type"], "device_spec": job.device, **worker_identity(),
        **timing, **work,
        "mae": metrics["mae"], "rmse": metrics["rmse"],
        "rmse_corrected": corrected_rmse(metrics["rmse"], floor), "noise_floor": floor,
        "floor_warning": floor_too_high(metrics["rmse"], floor),
        "psnr": as_json(metrics["psnr"]),
        "psnr_note": "" if as_json(metrics["psnr"]) is not None or metrics["pixels"] == 0
        else "identical to the reference: PSNR infinite, stored as null",
        "ssim": metrics["ssim"], "bias": metrics["bias"], "flip": as_json(flip),
        "flip_image": as_json(shaded_flip(result, job, scene, graph, dev, reference)),
        "mask_pixels": metrics["pixels"],
        "reference_key": reference.key, "reference_samples": reference.meta.get("samples"),
        "reference_stage": reference.meta.get("stage"),
        "reference_definition": definition_label(
            job.reference.falloff_range if job.reference is not None else None),
        **screen,
        "wall_ms": (time.perf_counter() - t0) * 1e3,
        "started_at": started_at, "finished_at": time.time(),
    }
    from .provenance import row_provenance
    row.update(row_provenance())
    row.update(job.labels)
    # the AO image and its FLIP map travel back with the row (a worker writes no files);
    # the client writes them beside the sweep and drops them from the row
    # (`sweep.write_row_images`)
    row["_ao"] = np.asarray(ao, np.float32)
    row["_flip"] = np.asarray(flip_ao_map, np.float32)
    if job.frames > 1:
        row.update(sequence)
        row["_playback"] = seq.playback
    return row


SCREEN_METRICS = ("mae", "rmse", "psnr", "ssim", "flip", "bias")


def screen_columns(ao, reference: Reference) -> dict:
    """Where a row's error comes from: for each metric M of SCREEN_METRICS,
    `M_vs_screen_ref` (the row's AO against the screen-space reference: the technique's
    approximation error) and `screen_ref_M` (that reference against the ray-traced one:
    what the depth buffer does not hold), over the reference's mask. The two need not add
    up. None where the reference has no screen-space counterpart (no finite radius)."""
    if reference.screen is None:
        return {**{f"{m}_vs_screen_ref": None for m in SCREEN_METRICS},
                **{f"screen_ref_{m}": None for m in SCREEN_METRICS}}
    vs = compare(ao, reference.screen, reference.mask, with_flip=True)
    own = compare(reference.screen, reference.ao, reference.mask, with_flip=True)
    return {**{f"{m}_vs_screen_ref": as_json(vs[m]) for m in SCREEN_METRICS},
            **{f"screen_ref_{m}": as_json(own[m]) for m in SCREEN_METRICS}}


def remeasure(jobs: list[Job], runs: int, seed: int = 0, device=None) -> dict:
    """Time `jobs` again, interleaved: every job warmed up, then rounds in which each job
    (in a fresh shuffled order per round) renders once, so that a drift of the machine's
    speed falls on all alike. `max(runs, MIN_RUNS)` rounds of every job, then more rounds of
    the jobs whose interval is still wide, up to MAX_RUNS. Returns {job id: timing
    columns}."""
    import random

    from ..device import get_device
    from .intervals import MAX_RUNS, MIN_RUNS, is_wide, median_interval, timing_fields
    if not jobs:
        return {}
    dev = get_device(device if device is not None else jobs[0].device)
    prepared = []
    for job in jobs:
        scene = load_scene_cached(job.scene, job.camera)
        graph = load_graph_cached(job.graph)
        kwargs = dict(device=dev, size=job.size, overrides=dict(job.overrides),
                      outputs=["ao"], seed=job.seed)
        _measure(scene, graph, kwargs, gbuffer_node(graph))     # warm-up
        prepared.append((job, scene, graph, kwargs, gbuffer_node(graph)))
    totals = {j.id: [] for j in jobs}
    nodes = {j.id: {} for j in jobs}
    rng = random.Random(seed)
    first = max(int(runs), MIN_RUNS)
    cap = max(MAX_RUNS, first)
    rounds = 0

    def wide(job):
        return is_wide(*median_interval(totals[job.id], seed_of(job.id)))

    while rounds < cap:
        # every job in the first rounds; after them only those still unsure
        order = [p for p in prepared if rounds < first or wide(p[0])]
        if not order:
            break
        rng.shuffle(order)
        for job, scene, graph, kwargs, gnode in order:
            total, per_node, _ = _measure(scene, graph, kwargs, gnode)
            totals[job.id].append(total)
            for n, ms in per_node.items():
                if n != gnode:
                    nodes[job.id].setdefault(n, []).append(ms)
        rounds += 1
    return {i: timing_fields(totals[i], nodes[i], seed_of(i)) for i in totals}


def remeasure_task(jobs: list[Job], runs: int, seed: int = 0) -> dict:
    """`remeasure` where this runs (a Dask worker: its own device), errors made portable."""
    device = os.environ.get("CLAO_DEVICE") or None
    with portable_errors(device):
        return remeasure(jobs, runs, seed, device=device)


def device_name() -> str:
    """This process's default device's name (a Dask worker's: `$CLAO_DEVICE`'s)."""
    from ..device import get_device
    return get_device(os.environ.get("CLAO_DEVICE") or None).info()["name"]


def reference_task(req: ReferenceRequest) -> Reference:
    """Compute a reference where this runs (a worker: on its own device)."""
    from .reference import compute_reference
    device = os.environ.get("CLAO_DEVICE") or None
    with portable_errors(device):
        return compute_reference(req, device=device)
