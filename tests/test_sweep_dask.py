"""The sweep on a real local Dask cluster: two single-threaded worker processes on one
PoCL device (a two-GPU run in miniature)."""
from __future__ import annotations

import os

import pytest

import clao

pytest.importorskip("distributed")

METRICS = ("mae", "rmse", "rmse_corrected", "noise_floor", "psnr", "ssim", "bias",
           "reference_key", "id")


def test_two_workers_match_one(tmp_path, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    kwargs = dict(scenes=["demo"], graphs=["ssao"], grid={"ssao.samples": [4, 6, 8, 10]},
                  sizes=[(32, 18)], reference_samples=16, runs=1)
    one = clao.sweep(**kwargs, workers=0, out_dir=tmp_path / "one")
    two = clao.sweep(**kwargs, workers=2, out_dir=tmp_path / "two")
    assert len(two) == len(one) == 4
    pids = {r["worker_pid"] for r in two}
    assert len(pids) == 2 and os.getpid() not in pids       # two worker processes did it
    assert {r["worker"] for r in two} == {"clao-default-0", "clao-default-1"}
    by_id = {r["id"]: r for r in one}
    for r in two:
        for k in METRICS:
            assert r[k] == by_id[r["id"]][k], k
    run = __import__("json").loads((tmp_path / "two" / "sweep.json").read_text())["run"]
    assert run["slots"] == 2 and run["overhead_ms_per_task"] is not None


def test_references_are_tasks(tmp_path, monkeypatch):
    """With nothing cached, the reference is computed on a worker, handed back to the
    client and cached there; the rows that need it wait for it."""
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    rows = clao.sweep(["demo"], graphs=["ssao"], grid={"ssao.samples": [4, 8]},
                      sizes=[(24, 16)], reference_samples=8, runs=1, workers=1,
                      out_dir=tmp_path / "o")
    assert len(rows) == 2 and all(r["worker"] == "clao-default-0" for r in rows)
    cached = list((tmp_path / "cache" / "references").rglob("*.npz"))
    assert len(cached) == 1 and rows[0]["reference_key"] in cached[0].name
