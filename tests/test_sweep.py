"""`clao sweep` end to end on a tiny size, resume after a kill, bad grids, the Python API."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import clao
from clao.cli import main
from clao.evidence.metrics import compare
from clao.evidence.reference import ReferenceCache
from clao.evidence.sweep import REMEASURED_KEYS

SIZE = "32x18"
FAST = ["--size", SIZE, "--reference-samples", "16", "--runs", "1", "--workers", "0",
        "--no-progress"]

TWO_CAMERAS = """cameras:
  - {position: [2.0, 1.5, 3.0], look_at: [0, 0.4, 0], fov_y: 50}
  - {position: [-2.5, 1.0, 2.0], look_at: [0, 0.4, 0], fov_y: 60, near: 0.1, far: 50}
image: {width: 32, height: 18}
objects:
  - {primitive: plane, size: [6, 6]}
  - {primitive: box, extents: [0.8, 0.8, 0.8], transform: {translate: [0, 0.4, 0]}}
  - {primitive: sphere, radius: 0.3, subdivisions: 2, transform: {translate: [0.8, 0.3, 0.3]}}
"""


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_tiny_sweep_end_to_end(tmp_path, capsys):
    out = tmp_path / "sw"
    rc = main(["sweep", "demo", "--graph", "ssao", "--grid", "ssao.samples=4,8",
               "--grid", "blur_x.radius=0,2", *FAST, "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    for name in ("sweep.csv", "sweep.json", "sweep.md", "pareto.png", "rows.jsonl"):
        assert (out / name).is_file(), name
    doc = json.loads((out / "sweep.json").read_text())
    rows = doc["rows"]
    assert len(rows) == 4
    assert {(r["params"]["ssao.samples"], r["params"]["blur_x.radius"]) for r in rows} == \
        {(4, 0), (4, 2), (8, 0), (8, 2)}
    for r in rows:
        assert r["size"] == SIZE and r["technique"] == "ssao" and r["ao_node"] == "ssao"
        assert r["radius"] == 0.5 and r["reference_samples"] == 16
        assert r["time_ms"] > 0 and set(r["stage_ms"]) == {"ssao", "blur_x", "blur_y"}
        assert r["time_ms"] == pytest.approx(sum(r["stage_ms"].values()), rel=0.5)
        assert 0 < r["rmse"] < 1 and 0 <= r["mae"] <= r["rmse"] and -1 < r["bias"] < 1
        assert r["rmse_corrected"] <= r["rmse"] and r["noise_floor"] > 0
        assert r["driver"] and r["device"] and r["worker"] == "local"
        assert r["clao_version"] == clao.__version__ and r["kernel_sources_hash"]
        assert r["cpu_model"]
    prov = doc["provenance"]
    assert prov["clao_version"] == clao.__version__ and prov["kernel_sources_hash"]
    assert prov["devices"][0]["driver"]
    assert len(doc["references"]) == 1 and not doc["references"][0]["cached"]
    with open(out / "sweep.csv") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 4 and "ssao.samples" in table[0] and "ms:ssao" in table[0]
    for r in rows:            # timing with its interval, FLIP, and the images the page shows
        assert r["runs"] >= 5 and len(r["times_ms"]) == r["runs"]
        assert r["time_ms_lo"] <= r["time_ms"] <= r["time_ms_hi"]
        assert r["time_noisy"] == ((r["time_ms_hi"] - r["time_ms_lo"]) / r["time_ms"] > 0.1)
        assert 0 < r["flip"] < 1 and 0 < r["flip_image"] < 1
        for kind in ("ao", "error", "flip", "reference"):
            assert (out / r["images"][kind]).is_file(), kind
    assert {"time_ms_lo", "time_ms_hi", "time_noisy", "flip", "flip_image"} <= set(table[0])
    assert doc["spec"]["metric"] == "mae" and doc["analysis"]["metric"] == "mae"
    md = (out / "sweep.md").read_text()
    assert "Pareto front by MAE" in md and "| ssao |" in md and "by **MAE**" in md
    png = (out / "pareto.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert clao.load_sweep(out) == rows
    # the row's metrics are those of the same render against the cached reference
    r = next(x for x in rows if x["params"] == {"ssao.samples": 8, "blur_x.radius": 2})
    ref = ReferenceCache().get(r["reference_key"])
    res = clao.render("demo", "ssao", size=(32, 18), outputs=["ao"],
                      overrides={"ssao.samples": 8, "blur_x.radius": 2})
    m = compare(res.outputs["ao"], ref.ao, ref.mask)
    for k in ("mae", "rmse", "ssim", "bias"):
        assert r[k] == pytest.approx(m[k], rel=1e-9, abs=1e-12)

    # a second sweep hits the cached reference; --resume then skips everything
    rc = main(["sweep", "demo", "--graph", "ssao", "--grid", "ssao.samples=4,8",
               "--grid", "blur_x.radius=0,2", *FAST, "--out", str(out), "--resume"])
    assert rc == 0
    assert "4 already done" in capsys.readouterr().out
    assert len((out / "rows.jsonl").read_text().splitlines()) == 4
    assert clao.load_sweep(out) == rows


def test_python_api_and_cameras(tmp_path):
    scene = tmp_path / "two.yaml"
    scene.write_text(TWO_CAMERAS)
    rows = clao.sweep([str(scene)], graphs=["ssao"], grid={"ssao.radius": [0.3, 0.6]},
                      reference_samples=8, runs=1, out_dir=tmp_path / "api")
    assert len(rows) == 4                     # 2 cameras x 2 radii
    assert sorted((r["camera"], r["radius"]) for r in rows) == \
        [(0, 0.3), (0, 0.6), (1, 0.3), (1, 0.6)]
    # each camera and radius has its own reference: the reference's max_distance is the
    # technique's radius
    assert len({r["reference_key"] for r in rows}) == 4
    doc = json.loads((tmp_path / "api" / "sweep.json").read_text())
    assert sorted(x["max_distance"] for x in doc["references"]) == [0.3, 0.3, 0.6, 0.6]
    assert clao.load_sweep(tmp_path / "api") == rows


def test_sweep_file(tmp_path):
    (tmp_path / "two.yaml").write_text(TWO_CAMERAS)
    (tmp_path / "s.yaml").write_text(
        "scenes: [two.yaml]\ngraphs: [ssao]\ngrid: {ssao.samples: [4, 8]}\nsizes: [24x16]\n"
        "runs: 1\nreference_samples: 8\n")
    out = tmp_path / "o"
    assert main(["sweep", str(tmp_path / "s.yaml"), "--workers", "0", "--no-progress",
                 "--out", str(out)]) == 0
    rows = clao.load_sweep(out)
    assert len(rows) == 4 and {r["size"] for r in rows} == {"24x16"}


def test_default_grid_comes_from_the_tuning_space(tmp_path):
    from clao.evidence.sweep import SweepSpec, plan_sweep
    from clao.core.params import tuning_space
    from clao.stages.ssao import SSAOParams
    plan = plan_sweep(SweepSpec(graphs=["ssao"], sizes=[(16, 8)]))
    space = tuning_space(SSAOParams)["samples"]
    values = sorted(dict(j.overrides)["ssao.samples"] for j in plan.jobs)
    assert len(values) == 4 and values[0] == space["low"] and values[-1] == space["high"]


@pytest.mark.parametrize("grid,words", [
    (["--grid", "nosuch.samples=1,2"], ["no graph being swept has a node 'nosuch'"]),
    (["--grid", "ssao.sampels=1,2"], ["no parameter 'sampels'", "samples"]),
    (["--grid", "ssao.samples=8,0"], ["ssao.samples", "value 0"]),
    (["--grid", "ssao.radius=-1"], ["ssao.radius", "value -1"]),
    (["--grid", "ssao.samples="], ["empty"]),
    (["--grid", "ssao.samples"], ["NODE.PARAM=V1,V2"]),
    (["--runs", "0"], ["runs must be at least 1"]),
])
def test_bad_grids_exit_2(tmp_path, capsys, grid, words):
    out = tmp_path / "bad"
    rc = main(["sweep", "demo", "--graph", "ssao", *FAST, *grid, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and err.count("\n") == 1
    for w in words:
        assert w in err
    assert not out.exists()


def test_bad_sweep_file_names_the_line(tmp_path, capsys):
    f = tmp_path / "s.yaml"
    f.write_text("scenes: [demo]\ngraphs: [ssao]\ngrid:\n  ssao.samples: []\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{f}:4:" in err and "empty" in err
    f.write_text("scenes: [demo]\ngraphs: [ssao]\ngrid:\n  ssao.samples: [4, 5000]\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    assert f"{f}:4:" in capsys.readouterr().err
    f.write_text("scenes: [demo]\ngrids: {}\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "did you mean 'grid'" in capsys.readouterr().err


def _without_timing(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in REMEASURED_KEYS}


def _slow_env(cache):
    """PoCL's kernel cache off: every combination (a new SAMPLES define) compiles its
    kernel again, so a sweep lasts long enough to be interrupted mid-run."""
    return dict(os.environ, CLAO_CACHE=str(cache), POCL_KERNEL_CACHE="0")


def test_resume_after_a_killed_sweep(tmp_path, cache):
    """Kill a sweep (SIGKILL, as a crash) after some rows are committed; --resume keeps
    them as they were and runs only the rest."""
    out = tmp_path / "killed"
    args = [sys.executable, "-m", "clao", "sweep", "demo", "--graph", "ssao",
            "--grid", "ssao.samples=3,5,7,9,11,13,15,17", *FAST, "--out", str(out)]
    env = _slow_env(cache)
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    log = out / "rows.jsonl"
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if log.is_file() and len(log.read_text().splitlines()) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep finished before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    before = [json.loads(x) for x in log.read_text().splitlines()]
    assert 2 <= len(before) < 8
    assert not (out / "sweep.json").exists()         # killed: nothing but committed rows
    rc = subprocess.run(args + ["--resume"], env=env, capture_output=True, text=True)
    assert rc.returncode == 0, rc.stderr
    assert f"({len(before)} already done)" in rc.stdout
    rows = clao.load_sweep(out)
    assert sorted(r["params"]["ssao.samples"] for r in rows) == [3, 5, 7, 9, 11, 13, 15, 17]
    kept = {r["id"]: r for r in rows}
    for r in before:          # the killed run's rows, untouched but for the front's re-timing
        assert _without_timing(kept[r["id"]]) == _without_timing(r)
        assert r["worker_pid"] == proc.pid
    assert len({r["worker_pid"] for r in rows}) == 2


def test_ctrl_c_writes_what_is_done(tmp_path, cache):
    """SIGINT (Ctrl-C) mid-sweep: exit 130, and the outputs hold the committed rows."""
    out = tmp_path / "interrupted"
    args = [sys.executable, "-m", "clao", "sweep", "demo", "--graph", "ssao",
            "--grid", "ssao.samples=19,21,23,25,27,29", *FAST, "--out", str(out)]
    # a shell's background job starts with SIGINT ignored, and Python then installs no
    # Ctrl-C handler: give the child the default disposition, as a terminal would
    proc = subprocess.Popen(args, env=_slow_env(cache), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    log = out / "rows.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if log.is_file() and log.read_text().count("\n") >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep finished before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    committed = [json.loads(x) for x in log.read_text().splitlines()]
    assert clao.load_sweep(out) == committed and 1 <= len(committed) < 6
    assert (out / "sweep.csv").read_text().count("\n") == len(committed) + 1


def test_scene_cameras_list(tmp_path):
    from clao.errors import SceneError
    from clao.scene import load_scene
    f = tmp_path / "two.yaml"
    f.write_text(TWO_CAMERAS)
    scene = load_scene(f)
    assert len(scene.cameras) == 2 and scene.camera is scene.cameras[0]
    second = scene.with_camera(1)
    assert second.camera.fov_y == 60 and second.camera.far == 50
    assert second.cache is scene.cache                  # geometry structures shared
    with pytest.raises(SceneError, match="no camera 2"):
        scene.with_camera(2)
    f.write_text(TWO_CAMERAS.split("image:")[0].split("cameras:")[0] + "cameras: []\n")
    with pytest.raises(SceneError):
        load_scene(f)
    assert len(load_scene("demo").cameras) == 1


def test_scene_without_ao_is_refused(tmp_path, capsys):
    f = tmp_path / "noao.yaml"
    f.write_text("objects:\n  - {primitive: plane}\neffects: {ao: false}\n")
    assert main(["sweep", str(f), "--graph", "ssao", *FAST, "--out", str(tmp_path / "o")]) == 2
    assert "no AO to compare" in capsys.readouterr().err


def test_one_device_named_twice_gets_one_set_of_workers(device, capsys):
    """`--device cpu,0:0` (or `all` with a name) is one device: it is swept once."""
    from clao.device import all_devices
    from clao.evidence.sweep import resolve_devices
    pd = next(f"{pi}:{di}" for pi, di, _, d in all_devices()
              if d.int_ptr == device.cl_device.int_ptr)
    every = resolve_devices(["all"])
    assert resolve_devices([pd, pd]) == [pd]
    got = resolve_devices([pd, "all", device.type.lower()])
    assert got[0] == pd and len(got) == len(every) == len(set(got))
    assert "same device" in capsys.readouterr().err


def _png_front(path: Path) -> dict:
    from PIL import Image
    from clao.evidence.plots import FRONT_KEY
    with Image.open(path) as img:
        return json.loads(img.text[FRONT_KEY])


def test_metric_and_budgets_drive_every_output(tmp_path, capsys):
    """--metric psnr (higher is better) and --budgets: sweep.md, pareto.png, sweep.json and
    the printed summary all name PSNR and share one front; a budget no setting meets is said
    to be met by none, with the fastest setting named."""
    from clao.evidence.front import analyse
    out = tmp_path / "psnr"
    rc = main(["sweep", "demo", "--graph", "ssao", "--grid", "ssao.samples=4,16", *FAST,
               "--metric", "psnr", "--budgets", "0.0001,50", "--out", str(out)])
    printed = capsys.readouterr().out
    assert rc == 0
    doc = json.loads((out / "sweep.json").read_text())
    a = analyse(doc["rows"], "psnr", [0.0001, 50])
    assert doc["analysis"] == json.loads(json.dumps(a.to_json()))
    (panel,) = a.panels
    best = max(panel.entries, key=lambda e: e.value)
    assert panel.front[-1].key == best.key or best.key in panel.front[-1].tied_with
    png = _png_front(out / "pareto.png")
    assert png["metric"] == "psnr"
    assert [f["key"] for f in png["panels"][0]["front"]] == [e.key for e in panel.front]
    md = (out / "sweep.md").read_text()
    assert "by **PSNR (dB)** (higher is better)" in md and "Pareto front by PSNR" in md
    fastest = min(panel.entries, key=lambda e: e.time_ms)
    assert f"| 0.0001 ms | no setting fits (fastest: {fastest.key}" in md
    assert "best by PSNR (dB) (higher is better)" in printed and "50 ms: " in printed


@pytest.mark.parametrize("args,words", [
    (["--metric", "rsme"], ["--metric 'rsme'", "rmse"]),
    (["--budgets", "4,fast"], ["--budgets", "'fast'"]),
    (["--budgets", "-2"], ["--budgets"]),
])
def test_bad_metric_or_budgets_exit_2(tmp_path, capsys, args, words):
    out = tmp_path / "bad"
    assert main(["sweep", "demo", "--graph", "ssao", *FAST, *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "fix:" in err
    for w in words:
        assert w in err
    assert not out.exists()


def test_sweep_file_metric_and_budgets_name_their_line(tmp_path, capsys):
    f = tmp_path / "s.yaml"
    f.write_text("scenes: [demo]\ngraphs: [ssao]\nmetric: flp\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{f}:3:" in err and "flip" in err
    f.write_text("scenes: [demo]\ngraphs: [ssao]\nbudgets: [2, 0]\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    assert f"{f}:3:" in capsys.readouterr().err
    from clao.evidence.sweep import load_sweep_file
    f.write_text("scenes: [demo]\ngraphs: [ssao]\nmetric: SSIM\nbudgets: [8, 2]\n")
    spec = load_sweep_file(f)
    assert spec.metric == "ssim" and spec.budgets == [2.0, 8.0]


def test_shuffled_order_interleaved_remeasure_and_progress(tmp_path, monkeypatch):
    """Combinations run in the seed's shuffled order; the reference moves the progress bar
    before any combination does; the front's candidates are timed again at the end,
    interleaved (no candidate's runs all in a row), and only they."""
    import random

    from clao.evidence import jobs, sweep
    from clao.evidence.sweep import front_candidates, plan_sweep, SweepSpec

    events = []

    class Bar:
        def __init__(self, total, desc, enabled):
            self.total = total
            events.append(("total", total))

        def update(self, n=1):
            events.append(("update", n, len(log_rows())))

        def refresh(self):
            events.append(("total", self.total))

        def close(self):
            pass

    out = tmp_path / "order"
    log_rows = lambda: sweep.read_log(out) if out.exists() else []      # noqa: E731
    monkeypatch.setattr(sweep, "_progress", lambda total, desc, enabled: Bar(total, desc,
                                                                               enabled))
    measured = []
    real = jobs._measure

    def spy(scene, graph, kwargs, gnode):
        measured.append(tuple(sorted(kwargs["overrides"].items())))
        return real(scene, graph, kwargs, gnode)
    monkeypatch.setattr(jobs, "_measure", spy)
    spec = SweepSpec(scenes=["demo"], graphs=["ssao"], grid={"ssao.samples": [2, 4, 6, 8, 12]},
                     sizes=[(32, 18)], runs=1, reference_samples=8, workers=0, seed=3)
    rows = sweep.run_sweep(spec, out, progress=False, echo=lambda *a: None)
    plan = plan_sweep(spec)
    expect = [j.id for j in plan.jobs]
    random.Random(3).shuffle(expect)
    ran = [r["id"] for r in sorted(rows, key=lambda r: r["started_at"])]
    assert ran == expect and ran != [j.id for j in plan.jobs]
    # the bar: one reference and five combinations, the reference counted first
    assert events[0] == ("total", 6)
    assert events[1] == ("update", 1, 0)
    # re-measured: the front's candidates as the first pass had them, and any the new times
    # brought onto a front (unless the passes ran out), after every combination's own runs
    first = [dict(r, **r["first_pass"]) if r.get("remeasured") else r for r in rows]
    again = {r["id"] for r in rows if r.get("remeasured")}
    saved = json.loads((out / "remeasured.json").read_text())
    assert front_candidates(first) <= again and set(saved["timings"]) == again
    if saved["passes"] < sweep.REMEASURE_PASSES:
        assert front_candidates(rows) <= again
    for r in rows:
        if r.get("remeasured"):
            assert r["time_ms_first"] == r["first_pass"]["time_ms"] > 0 and r["runs"] >= 5
    # the re-measurement's rounds: the first five hold every candidate once each
    tail = measured[-sum(r["runs"] for r in rows if r.get("remeasured")):]
    settings = {tuple(sorted((k, v) for k, v in r["params"].items())) for r in rows
                if r.get("remeasured")}

    n = len(settings)
    for k in range(5):
        assert set(tail[k * n:(k + 1) * n]) == settings and len(tail[k * n:(k + 1) * n]) == n


def test_remeasure_times_again_what_the_new_times_bring_onto_the_front(tmp_path):
    """A candidate timed again comes out slower, so a setting the first pass left off the
    front is now on it: a second pass times all of them together."""
    from clao.evidence import sweep

    def row(i, ms, mae):
        return {"id": i, "device": "dev", "size": "8x8", "technique": "t",
                "params": {"t.k": i}, "scene": "s", "camera": 0, "time_ms": ms,
                "time_ms_lo": ms * 0.99, "time_ms_hi": ms * 1.01, "time_noisy": False,
                "runs": 5, "mae": mae}
    rows = [row("a", 1.0, 0.10), row("b", 2.0, 0.05), row("c", 3.0, 0.06)]
    slower_b = {"b": 4.0}
    calls = []

    def run_groups(groups):
        ids = sorted(j for jobs in groups.values() for j in jobs)
        calls.append(ids)
        yield "dev", {i: {"time_ms": slower_b.get(i, r["time_ms"]),
                          "time_ms_lo": slower_b.get(i, r["time_ms"]) * 0.99,
                          "time_ms_hi": slower_b.get(i, r["time_ms"]) * 1.01,
                          "time_noisy": False, "runs": 5}
                      for i, r in ((r["id"], r) for r in rows) if i in ids}

    class Bar:
        total = 0

        def refresh(self):
            pass

        def update(self, n=1):
            pass
    spec = sweep.SweepSpec()
    timings = sweep.remeasure_front(tmp_path, rows, {r["id"]: r["id"] for r in rows}, spec,
                                    run_groups, Bar())
    assert calls == [["a", "b"], ["a", "b", "c"]]
    assert set(timings) == {"a", "b", "c"} and timings["b"]["time_ms"] == 4.0
    saved = json.loads((tmp_path / "remeasured.json").read_text())
    assert saved["passes"] == 2 and saved["rows"] == ["a", "b", "c"]
    # the same rows again: the stored re-measurement, nothing run
    assert sweep.remeasure_front(tmp_path, rows, {}, spec, None, Bar()) == timings
