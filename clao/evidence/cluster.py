"""The one module that knows Dask.

A sweep's jobs are independent renders, so they run as Dask tasks: by default on a local
cluster with one single-threaded worker process per device and slot (`SpecCluster`; each
worker's Nanny gets its own `CLAO_DEVICE`, so no two tasks share a queue), or on an
existing cluster (`--scheduler tcp://HOST:PORT`, or `$CLAO_DASK_SCHEDULER`) whose workers
each pick their device from their own `$CLAO_DEVICE` (`clao-worker`, or `dask worker`).

References are tasks too: a job that needs a reference the client has not cached depends
on that reference's task, and Dask runs it first. Cached references are scattered from the
client. Finished references and rows stream back to the client as they complete; only the
client writes files (the reference cache, the row log), so `--resume` works the same.

Jobs go to the workers in chunks of a few of one scene, graph, size and reference
(`job_chunks`): a task's own cost on a worker (the scheduler's messages, the hand-offs
from the worker's event loop to its task thread and back, the result's transfer) is paid
once a chunk, and the rows still reach the client's log one by one as each chunk ends.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Callable

WORKER_PREFIX = "clao"


FAST = "clao-gpu"      # a Dask resource that GPU workers of a local cluster hold

# the most jobs of a Dask task: more amortise its cost further, fewer keep the rows (and
# the progress bar) streaming and lose less to an interrupted sweep (`--resume` redoes a
# chunk whose rows had not come back)
CHUNK_MOST = 4


def job_chunks(jobs: list, slots: int, chunk: int | None = None) -> list[list]:
    """`jobs` in chunks for Dask tasks: each chunk holds jobs of one scene, camera, graph,
    size and reference (so a worker reuses its loaded scene and built kernels, and the
    chunk waits on one reference), in the jobs' own (shuffled) order. `chunk` jobs a task,
    or by default as many as keep at least two chunks a slot, up to CHUNK_MOST."""
    groups: dict[tuple, list] = {}
    for job in jobs:
        key = (job.scene, job.camera, job.graph, tuple(job.size),
               job.reference.key if job.reference is not None else None)
        groups.setdefault(key, []).append(job)
    if chunk is None:
        chunk = max(1, min(CHUNK_MOST, len(jobs) // max(1, 2 * slots)))
    chunk = max(1, int(chunk))
    chunks = [group[i:i + chunk] for group in groups.values()
              for i in range(0, len(group), chunk)]
    if chunks and len(chunks[-1]) > 1:
        # the last task ends the sweep: a single job, so that the client's work on the
        # rows of the one before (images, log) overlaps it instead of following it
        last = chunks.pop()
        chunks += [last[:-1], last[-1:]]
    return chunks


def warm_workers(client) -> None:
    """Import clao's task module on every worker (`jobs.worker_ready`) before any task is
    submitted, as part of the cluster's start."""
    from .jobs import worker_ready
    try:
        client.run(worker_ready)
    except Exception:       # noqa: BLE001 - a worker without clao fails its first task,
        pass                # which says so (run_on_cluster); nothing to add here


def _is_gpu(spec: str | None) -> bool:
    from ..device import get_device
    try:
        return get_device(spec).type == "GPU"
    except Exception:     # a worker's device is its own business; the client may lack it
        return False


def worker_specs(devices: list[str | None], per_device: int) -> dict:
    """SpecCluster worker specs: `per_device` single-threaded Nannies per device, named
    `clao-<device>-<slot>`, each with its own `CLAO_DEVICE`. GPU workers hold the resource
    `clao-gpu`, so that references (the long tasks) run on the fastest device present."""
    from distributed import Nanny
    specs = {}
    for d, dev in enumerate(devices or [None]):
        env = {"CLAO_DEVICE": dev} if dev else {}
        env.update({"OMP_NUM_THREADS": "1"})
        resources = {FAST: 1} if _is_gpu(dev) else {}
        for slot in range(max(1, per_device)):
            name = f"{WORKER_PREFIX}-{(dev or 'default').replace(':', '.')}-{slot}"
            specs[name] = {"cls": Nanny,
                           "options": {"nthreads": 1, "env": env, "name": name,
                                       "memory_limit": 0, "silence_logs": 40,
                                       "resources": resources}}
    return specs


def local_cluster(devices: list[str | None], per_device: int):
    """A SpecCluster whose scheduler hands every ready task to the workers at once
    (`worker-saturation: inf`): a worker then starts its next render the moment one ends,
    instead of waiting a scheduler round trip — renders are short and all alike."""
    import dask
    from distributed import Scheduler, SpecCluster
    scheduler = {"cls": Scheduler, "options": {"dashboard_address": None}}
    with dask.config.set({"distributed.scheduler.worker-saturation": float("inf")}):
        return SpecCluster(workers=worker_specs(devices, per_device), scheduler=scheduler,
                           silence_logs=40, name="clao-sweep")


def run_on_cluster(jobs, missing: dict, references: dict, devices: list[str | None],
                   per_device: int, scheduler: str | None, on_reference: Callable,
                   on_row: Callable, finish: Callable | None = None,
                   chunk: int | None = None) -> dict:
    """Submit references and jobs (in chunks, `job_chunks`); call `on_reference(ref)` and
    `on_row(row)` in the client as each completes, then `finish(client)` (the front's
    re-measurement) before the cluster closes. Returns what to record about the run
    (workers, start-up ms, jobs a task)."""
    from dataclasses import replace

    from distributed import Client, as_completed

    from .jobs import reference_task, run_jobs

    from ..errors import EnvironmentProblem

    t0 = time.perf_counter()
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="30s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise EnvironmentProblem(f"cannot reach the Dask scheduler at {scheduler} ({exc})",
                                     fix="start one with `dask scheduler` and give its "
                                     "tcp://HOST:PORT, or leave --scheduler out for a local "
                                     "cluster") from None
    else:
        cluster = local_cluster(devices, per_device)
        client = Client(cluster)
    try:
        expected = 1 if scheduler else len(worker_specs(devices, per_device))
        try:
            client.wait_for_workers(expected, timeout=120)
        except TimeoutError:
            raise EnvironmentProblem(f"no Dask worker joined within 120 s (wanted {expected})",
                                     fix="start workers with `clao-worker ADDRESS` (or `dask "
                                     "worker ADDRESS --nthreads 1`), CLAO_DEVICE set per "
                                     "GPU") from None
        warm_workers(client)
        startup_ms = (time.perf_counter() - t0) * 1e3
        workers = sorted(str(w["name"]) for w in client.scheduler_info()["workers"].values())
        has_gpu = any(FAST in (w.get("resources") or {})
                      for w in client.scheduler_info()["workers"].values())
        ref_futures = {}
        for key, req in missing.items():
            ref_futures[key] = client.submit(reference_task, req, key=f"reference-{key[:16]}",
                                             pure=False,
                                             resources={FAST: 1} if has_gpu else None)
        scattered = {}
        futures = []
        chunks = job_chunks(jobs, len(workers), chunk)
        for part in chunks:
            key = part[0].reference.key
            ref = ref_futures.get(key)
            if ref is None:
                if key not in scattered:
                    scattered[key] = client.scatter(references[key], broadcast=True)
                ref = scattered[key]
            # the device is the worker's own ($CLAO_DEVICE), so the jobs name none
            futures.append(client.submit(run_jobs, [replace(j, device=None) for j in part],
                                         ref, key=f"rows-{part[0].id}", pure=False))
        t_submit = time.perf_counter()
        kinds = {f.key: "ref" for f in ref_futures.values()}
        for fut in as_completed(list(ref_futures.values()) + futures):
            try:
                value = fut.result()
            except RuntimeError as exc:
                if "deserializ" in str(exc).lower():
                    raise EnvironmentProblem(
                        "the Dask scheduler or a worker cannot load clao's tasks "
                        f"({str(exc).splitlines()[0]})",
                        fix="install clao (the same version) where the scheduler and the "
                            "workers run; start the scheduler with that Python's "
                            "`dask scheduler`") from None
                raise
            if kinds.get(fut.key) == "ref":
                on_reference(value)
            else:
                rows, error = value
                for row in rows:
                    on_row(row)
                if error is not None:
                    raise error
        compute_wall_ms = (time.perf_counter() - t_submit) * 1e3
        if finish is not None:
            finish(client)
        return {"worker_names": workers, "cluster_startup_ms": startup_ms,
                "compute_wall_ms": compute_wall_ms,
                "slots": len(workers), "tasks": len(chunks),
                "jobs_per_task": max((len(c) for c in chunks), default=0)}
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def remeasure_on_cluster(client, groups: dict, runs: int, seed: int):
    """Each device's re-measurement (`jobs.remeasure_task`) as one task on one worker of
    that device, so that its jobs interleave on one queue; yields (device name,
    {id: timing}). A device no worker has keeps its first timing."""
    from .jobs import device_name, remeasure_task
    names = client.run(device_name)                  # worker address → its device's name
    futures = {}
    for name, jobs in sorted(groups.items()):
        workers = sorted(addr for addr, n in names.items() if n == name)
        if not workers:
            print(f"clao: warning: no worker has device {name!r} ({len(jobs)} rows); their "
                  "first timing stands", file=sys.stderr)
            continue
        futures[name] = client.submit(remeasure_task, jobs, runs, seed, workers=workers[:1],
                                      allow_other_workers=False, pure=False)
    for name, fut in futures.items():
        yield name, fut.result()


def worker_main(argv: list[str] | None = None) -> int:
    """`clao-worker SCHEDULER [--device SPEC] [--name NAME]`: one single-threaded Dask
    worker for one device (sets `CLAO_DEVICE`), for clusters of several GPUs or hosts."""
    import argparse
    import asyncio

    p = argparse.ArgumentParser(prog="clao-worker",
                                description="a Dask worker that runs clao sweep jobs on one "
                                "OpenCL device")
    p.add_argument("scheduler", nargs="?", default=os.environ.get("CLAO_DASK_SCHEDULER"),
                   help="scheduler address, tcp://HOST:PORT (default $CLAO_DASK_SCHEDULER)")
    p.add_argument("--device", default=os.environ.get("CLAO_DEVICE"),
                   help="this worker's device: cpu, gpu, P:D or part of a name "
                   "(default $CLAO_DEVICE)")
    p.add_argument("--name", default=None, help="worker name (default clao-HOST-DEVICE)")
    args = p.parse_args(argv)
    if not args.scheduler:
        print("clao-worker: error: give the scheduler address (or set "
              "$CLAO_DASK_SCHEDULER)", file=sys.stderr)
        return 2
    if args.device:
        os.environ["CLAO_DEVICE"] = args.device
    from ..device import get_device
    from ..errors import ClaoError
    try:
        dev = get_device(args.device)
    except ClaoError as exc:
        print(f"clao-worker: error: {exc}", file=sys.stderr)
        return exc.exit_code
    import socket

    from distributed import Worker
    name = args.name or f"{WORKER_PREFIX}-{socket.gethostname()}-{(args.device or 'default')}"
    print(f"clao-worker {name}: {dev.describe()}, scheduler {args.scheduler}")

    async def serve():
        async with Worker(args.scheduler, nthreads=1, name=name) as worker:
            await worker.finished()

    try:
        asyncio.run(serve())
    except KeyboardInterrupt:
        pass
    return 0
