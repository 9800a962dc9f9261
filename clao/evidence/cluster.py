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
"""
from __future__ import annotations

import os
import sys
import time
from typing import Callable

WORKER_PREFIX = "clao"


def worker_specs(devices: list[str | None], per_device: int) -> dict:
    """SpecCluster worker specs: `per_device` single-threaded Nannies per device, named
    `clao-<device>-<slot>`, each with its own `CLAO_DEVICE`."""
    from distributed import Nanny
    specs = {}
    for d, dev in enumerate(devices or [None]):
        env = {"CLAO_DEVICE": dev} if dev else {}
        env.update({"OMP_NUM_THREADS": "1"})
        for slot in range(max(1, per_device)):
            name = f"{WORKER_PREFIX}-{(dev or 'default').replace(':', '.')}-{slot}"
            specs[name] = {"cls": Nanny,
                           "options": {"nthreads": 1, "env": env, "name": name,
                                       "memory_limit": 0, "silence_logs": 40}}
    return specs


def local_cluster(devices: list[str | None], per_device: int):
    from distributed import Scheduler, SpecCluster
    scheduler = {"cls": Scheduler, "options": {"dashboard_address": None}}
    return SpecCluster(workers=worker_specs(devices, per_device), scheduler=scheduler,
                       silence_logs=40, name="clao-sweep")


def run_on_cluster(jobs, missing: dict, references: dict, devices: list[str | None],
                   per_device: int, scheduler: str | None, on_reference: Callable,
                   on_row: Callable) -> dict:
    """Submit references and jobs; call `on_reference(ref)` and `on_row(row)` in the client
    as each completes. Returns what to record about the run (workers, start-up ms)."""
    from dataclasses import replace

    from distributed import Client, as_completed

    from .jobs import reference_task, run_job

    t0 = time.perf_counter()
    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="30s")
    else:
        cluster = local_cluster(devices, per_device)
        client = Client(cluster)
    try:
        expected = 1 if scheduler else len(worker_specs(devices, per_device))
        client.wait_for_workers(expected, timeout=120)
        startup_ms = (time.perf_counter() - t0) * 1e3
        workers = sorted(str(w["name"]) for w in client.scheduler_info()["workers"].values())
        ref_futures = {}
        for key, req in missing.items():
            ref_futures[key] = client.submit(reference_task, req, key=f"reference-{key[:16]}",
                                             pure=False)
        scattered = {}
        futures = []
        for job in jobs:
            key = job.reference.key
            ref = ref_futures.get(key)
            if ref is None:
                if key not in scattered:
                    scattered[key] = client.scatter(references[key], broadcast=True)
                ref = scattered[key]
            # the device is the worker's own ($CLAO_DEVICE), so the job names none
            futures.append(client.submit(run_job, replace(job, device=None), ref,
                                         key=f"row-{job.id}", pure=False))
        t_submit = time.perf_counter()
        kinds = {f.key: "ref" for f in ref_futures.values()}
        for fut in as_completed(list(ref_futures.values()) + futures):
            value = fut.result()
            if kinds.get(fut.key) == "ref":
                on_reference(value)
            else:
                on_row(value)
        return {"worker_names": workers, "cluster_startup_ms": startup_ms,
                "compute_wall_ms": (time.perf_counter() - t_submit) * 1e3,
                "slots": len(workers)}
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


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
