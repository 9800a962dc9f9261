"""The cluster recipe of docs/cli.md: `dask scheduler`, a `clao-worker` with its own
CLAO_DEVICE, then `clao sweep --scheduler ADDRESS`."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import pytest

import clao
from clao.cli import main

pytest.importorskip("distributed")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.2)
    raise AssertionError("the scheduler did not start")


def test_sweep_on_an_existing_cluster(tmp_path, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _wait_port(port)
        worker = [sys.executable, "-c", "import sys; from clao.evidence.cluster import "
                  "worker_main; sys.exit(worker_main())", address, "--name", "w-cpu"]
        procs.append(subprocess.Popen(worker, env=dict(os.environ, CLAO_DEVICE="cpu"),
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out = tmp_path / "o"
        rc = main(["sweep", "demo", "--graph", "ssao", "--grid", "ssao.samples=4,8",
                   "--size", "24x16", "--reference-samples", "8", "--runs", "1",
                   "--no-progress", "--scheduler", address, "--out", str(out)])
        assert rc == 0
        rows = clao.load_sweep(out)
        assert len(rows) == 2 and {r["worker"] for r in rows} == {"w-cpu"}
        assert {r["worker_pid"] for r in rows} == {procs[1].pid}
        assert all(r["device_type"] == "CPU" for r in rows)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_worker_needs_a_scheduler(monkeypatch, capsys):
    from clao.evidence.cluster import worker_main
    monkeypatch.delenv("CLAO_DASK_SCHEDULER", raising=False)
    assert worker_main([]) == 2
    assert "scheduler" in capsys.readouterr().err
