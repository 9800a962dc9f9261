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


def _jobs():
    from clao.evidence.sweep import SweepSpec, plan_sweep
    spec = SweepSpec(scenes=["demo"], graphs=["ssao", "hbao"], grid={},
                     sizes=[(32, 18), (24, 16)], reference_samples=8, runs=1)
    return plan_sweep(spec).jobs


def test_job_chunks_keep_to_one_scene_graph_size_and_reference():
    """Chunks never mix scenes, graphs, sizes or references, keep the jobs' order, by
    default leave at least two chunks a slot, each of at most CHUNK_MOST jobs, and the
    last is a single job."""
    from dataclasses import replace

    from clao.evidence.cluster import CHUNK_MOST, job_chunks
    base = _jobs()
    jobs = [replace(j, overrides=(("x", i),), id=f"{j.id}-{i}") for i in range(5)
            for j in base]
    assert len({(j.graph, j.size) for j in jobs}) == 4
    for slots, chunk, most in ((1, None, min(CHUNK_MOST, len(jobs) // 2)), (2, 3, 3),
                               (1, 1, 1), (40, None, 1)):
        chunks = job_chunks(jobs, slots, chunk)
        assert sorted(j.id for c in chunks for j in c) == sorted(j.id for j in jobs)
        assert max(len(c) for c in chunks) == most
        assert len(chunks[-1]) == 1                 # the sweep ends on a single job
        for c in chunks:
            assert len({(j.scene, j.camera, j.graph, j.size, j.reference.key)
                        for j in c}) == 1
            assert [jobs.index(j) for j in c] == sorted(jobs.index(j) for j in c)


def test_chunked_sweep_matches_inline(tmp_path, monkeypatch):
    """Four combinations in Dask tasks of two (the last one split: 2, 1, 1) on one worker:
    the same rows as in the client's own process, each committed to the log."""
    import json
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    kwargs = dict(scenes=["demo"], graphs=["ssao"], grid={"ssao.samples": [4, 6, 8, 10]},
                  sizes=[(32, 18)], reference_samples=16, runs=1)
    one = clao.sweep(**kwargs, workers=0, out_dir=tmp_path / "one")
    from clao.evidence.sweep import SweepSpec, run_sweep
    spec = SweepSpec(**kwargs, workers=1, chunk=2)
    two = run_sweep(spec, tmp_path / "two", progress=False)
    run = json.loads((tmp_path / "two" / "sweep.json").read_text())["run"]
    assert (run["tasks"], run["jobs_per_task"]) == (3, 2)
    assert len((tmp_path / "two" / "rows.jsonl").read_text().splitlines()) == 4
    by_id = {r["id"]: r for r in one}
    assert sorted(by_id) == sorted(r["id"] for r in two)
    for r in two:
        assert r["worker"] == "clao-default-0"
        for k in METRICS:
            assert r[k] == by_id[r["id"]][k], k


def test_a_failing_job_in_a_chunk(tmp_path, monkeypatch):
    """A job that fails inside a chunk: the rows finished before it in that chunk reach
    the client (on_row) and then its error is raised there, as one task a job would."""
    from dataclasses import replace

    from clao.errors import UserError
    from clao.evidence.cluster import run_on_cluster
    from clao.evidence.jobs import run_jobs
    from clao.evidence.reference import ReferenceCache
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    clao.sweep(["demo"], graphs=["ssao"], grid={"ssao.samples": [4, 6]}, sizes=[(32, 18)],
               reference_samples=8, runs=1, workers=0, out_dir=tmp_path / "warm")
    from clao.evidence.sweep import SweepSpec, plan_sweep
    jobs = plan_sweep(SweepSpec(scenes=["demo"], graphs=["ssao"],
                                grid={"ssao.samples": [4, 6]}, sizes=[(32, 18)],
                                reference_samples=8, runs=1)).jobs
    ref = ReferenceCache().get(jobs[0].reference.key)
    assert ref is not None
    bad = replace(jobs[1], overrides=(("ssao.samples", -3),))
    rows, error = run_jobs([jobs[0], bad, jobs[1]], ref)       # in this process
    assert [r["id"] for r in rows] == [jobs[0].id] and isinstance(error, UserError)
    seen = []
    with pytest.raises(UserError, match="samples"):
        run_on_cluster([jobs[0], bad, jobs[1]], {}, {ref.key: ref}, [None], 1, None,
                       on_reference=seen.append, on_row=seen.append, chunk=3)
    assert [r["id"] for r in seen] == [jobs[0].id]
