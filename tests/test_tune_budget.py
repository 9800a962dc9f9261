"""`clao tune` keeps its word: best.yaml is the best setting that met the budget when
re-measured, on every view of every scene at its own size; when nothing met it there is no
best.yaml, one line on stderr with the fastest time, exit 4; tune.json, trials.csv and
best.yaml come from one record; `--metric` ranks the right way round.

Budgets are multiples of the default graph's time measured here first, so they mean the same
on any machine. Times are measured the product's way (`clao.render(...).report`, every node
after the G-buffer) as a fresh median of REMEASURE runs per view after a warm-up."""
from __future__ import annotations

import contextlib
import csv
import io
import json
import shutil
import statistics
from pathlib import Path

import pytest
import yaml

import clao
from clao.cli import main
from clao.device import get_device
from clao.evidence.tune import REMEASURE_MARGIN, Candidate, Evaluation, choose_best
from clao.graph.spec import load_graph
from clao.resources import scenes_dir

REMEASURE = 10                  # the target: a fresh median of at least 10 runs
TOLERANCE = 1.05                # the target: within the budget by 5 %
# plus this much absolute: GPU times of 0.05-0.1 ms move by ~0.02 ms when parallel test
# workers share the card (seen on an H200 with pytest -n 8)
SLACK_MS = 0.025
ATTEMPTS = 3                    # fresh medians the check may take (see _meets)
TUNE_ARGS = ["--reference-samples", "16", "--runs", "1", "--no-progress"]


def _scene_files(folder: Path) -> list[Path]:
    """Two small scenes, each with its own image size and a two-camera `cameras:` list (one
    view tuned, one held out): the demo room at 32x18 and blocks on a floor at 24x16."""
    demo = yaml.safe_load((scenes_dir() / "demo.yaml").read_text())
    cam = demo["camera"]
    demo["image"] = {"width": 32, "height": 18}
    demo["cameras"] = [cam, dict(cam, position=[-2.0, 2.6, 4.6])]
    blocks = {
        "name": "blocks",
        "camera": {"position": [2.5, 2.0, 3.0], "look_at": [0, 0.4, 0], "up": [0, 1, 0],
                   "fov_y": 50, "near": 0.05, "far": 50},
        "image": {"width": 24, "height": 16},
        "objects": [
            {"primitive": "plane", "name": "floor", "size": [8, 8]},
            {"primitive": "box", "name": "box", "extents": [1, 0.8, 1],
             "transform": {"translate": [0, 0.4, 0]}},
            {"primitive": "sphere", "name": "ball", "radius": 0.4,
             "transform": {"translate": [0.9, 0.4, 0.6]}}],
    }
    blocks["cameras"] = [blocks["camera"], dict(blocks["camera"], position=[-3.0, 1.5, 2.0])]
    paths = [folder / "room.yaml", folder / "blocks.yaml"]
    for path, data in zip(paths, (demo, blocks)):
        path.write_text(yaml.safe_dump(data, sort_keys=False))
    return paths


def _views(scenes: list[Path]) -> list[tuple[str, int]]:
    return [(str(s), k) for s in scenes for k in range(2)]


def _median_ms(graph, scene: str, camera: int) -> float:
    """One view's fresh median, as clao's report times it: the nodes after the G-buffer."""
    gnode = "gbuffer"
    kwargs = dict(outputs=["ao"], camera=camera)
    clao.render(scene, graph, **kwargs)                       # warm-up: kernel builds
    times = []
    for _ in range(REMEASURE):
        report = clao.render(scene, graph, **kwargs).report
        times.append(sum(s["device_ms"] if s["device_ms"] is not None else s["host_ms"]
                         for s in report["stages"] if s["node"] != gnode))
    return statistics.median(times)


def _slowest_ms(graph, views) -> float:
    return max(_median_ms(graph, scene, cam) for scene, cam in views)


def _meets(graph, views, budget: float) -> tuple[bool, list[float]]:
    """Whether the graph's slowest view, as a fresh median, is within the budget by 5 %
    (+ SLACK_MS).
    Up to ATTEMPTS fresh medians are taken, and one within the tolerance settles it: on a
    shared machine other work only ever adds time, so one quiet measurement shows what the
    graph costs, while a graph really over the budget is over it every time."""
    seen = []
    for _ in range(ATTEMPTS):
        seen.append(_slowest_ms(graph, views))
        if seen[-1] <= budget * TOLERANCE + SLACK_MS:
            return True, seen
    return False, seen


def _same(cell: str, value) -> bool:
    """Whether a trials.csv cell holds `value` (bools are written 1/0, floats to 6 digits)."""
    if isinstance(value, bool):
        return cell == str(int(value))
    if isinstance(value, (int, float)):
        return float(cell) == pytest.approx(value, rel=1e-5)
    return cell == str(value)


def _run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def setting(tmp_path_factory):
    """Scenes, their views, a private reference cache and the default gtao's own time."""
    root = tmp_path_factory.mktemp("tune_budget")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("CLAO_CACHE", str(root / "cache"))
        scenes = _scene_files(root)
        views = _views(scenes)
        yield {"root": root, "scenes": scenes, "views": views,
               "default_ms": _slowest_ms("gtao", views)}


@pytest.fixture(scope="module")
def tunes(setting):
    """`clao tune gtao` on both scenes (no --size) at 0.6x, 1.5x and 4x the default's time."""
    runs = []
    for factor in (0.6, 1.5, 4.0):
        budget = round(factor * setting["default_ms"], 4)
        out = setting["root"] / f"tune_{factor}"
        code, stdout, stderr = _run(["tune", "gtao", *map(str, setting["scenes"]),
                                     "--budget-ms", str(budget), "--trials", "5",
                                     "--out", str(out), *TUNE_ARGS])
        runs.append({"factor": factor, "budget": budget, "out": out, "code": code,
                     "stdout": stdout, "stderr": stderr})
    return runs


def test_best_yaml_meets_the_budget_when_re_measured(setting, tunes):
    assert any(r["code"] == 0 for r in tunes), [(r["factor"], r["stderr"]) for r in tunes]
    for r in tunes:
        assert r["code"] in (0, 4), r["stderr"]
        summary = json.loads((r["out"] / "tune.json").read_text())
        assert summary["device"] == get_device(None).name
        if r["code"] == 4:
            # only when even the fastest setting, re-measured, was over the budget
            assert not (r["out"] / "best.yaml").exists()
            assert summary["best"] is None
            assert summary["fastest"]["time_ms"] > r["budget"]
            continue
        ok, seen = _meets(str(r["out"] / "best.yaml"), setting["views"], r["budget"])
        assert ok, (f"{r['factor']}x: best.yaml ({summary['best']['label']}) takes {seen} ms, "
                    f"budget {r['budget']} ms; tune re-measured {summary['best']['time_ms']}")
        best = summary["best"]
        assert best["met_budget"] and best["time_ms"] <= r["budget"]
        # every view of both scenes counted, each re-measured with at least 10 runs
        assert {(v["scene"], v["view"]) for v in best["per_view"]} == {
            (s, k) for s, k in setting["views"]}
        assert all(v["runs"] >= REMEASURE and v["time_ms"] <= r["budget"]
                   for v in best["per_view"])
        # the default settings only where they met the budget and won
        if best["is_default"]:
            assert summary["default"]["met_budget"]


def test_a_default_over_the_budget_is_never_best(tunes):
    """The Cornell box case a user reported: a default over the budget was written as best.yaml because no
    faster trial beat its error."""
    for r in tunes:
        summary = json.loads((r["out"] / "tune.json").read_text())
        if not summary["default"]["met_budget"] and summary["best"] is not None:
            assert not summary["best"]["is_default"]
            assert summary["best"]["trial"] != summary["default"]["trial"]


def test_tune_json_trials_csv_and_best_yaml_agree(tunes):
    for r in tunes:
        summary = json.loads((r["out"] / "tune.json").read_text())
        rows = list(csv.DictReader((r["out"] / "trials.csv").open()))
        marked = [row for row in rows if row["best"] == "1"]
        assert "mae" in rows[0] and "remeasured_ms" in rows[0] and "met_budget" in rows[0]
        if summary["best"] is None:
            assert marked == [] and not (r["out"] / "best.yaml").exists()
            assert str(r["out"] / "best.yaml") not in r["stdout"]
            continue
        best = summary["best"]
        assert len(marked) == 1 and marked[0]["trial"] == str(best["trial"])
        assert marked[0]["met_budget"] == "1"
        assert float(marked[0]["remeasured_ms"]) == pytest.approx(best["time_ms"], rel=1e-5)
        tuned = load_graph(str(r["out"] / "best.yaml")).validated_params()
        for key, value in best["params"].items():
            node, _, name = key.partition(".")
            assert getattr(tuned[node], name) == pytest.approx(value), key
            assert _same(marked[0][key], value), key
        # what the printed lines say is what the record says
        assert f"best: {best['label']}," in r["stdout"]
        assert f"wrote {r['out'] / 'best.yaml'}" in r["stdout"]
        from clao.evidence.report import build_report
        page = build_report(r["out"]).read_text()
        assert f"best: {best['label']}" in page


def test_size_defaults_to_each_scenes_own(setting, tunes):
    summary = json.loads((tunes[-1]["out"] / "tune.json").read_text())
    room, blocks = (str(s) for s in setting["scenes"])
    assert summary["size_from"] == "scene" and summary["size"] is None
    assert summary["sizes"] == {room: [32, 18], blocks: [24, 16]}
    for v in summary["default"]["per_view"]:
        assert v["size"] == summary["sizes"][v["scene"]]


def test_nothing_within_the_budget_exits_4_without_best_yaml(setting, tunes):
    # the folder of a run that wrote a best.yaml: a stale one must not survive
    out = setting["root"] / "nothing"
    shutil.copytree(tunes[-1]["out"], out)
    assert (out / "best.yaml").exists()
    code, stdout, stderr = _run(["tune", "gtao", *map(str, setting["scenes"]),
                                 "--budget-ms", "0.001", "--trials", "2", "--out", str(out),
                                 *TUNE_ARGS])
    assert code == 4, stderr
    assert not (out / "best.yaml").exists()
    summary = json.loads((out / "tune.json").read_text())
    rows = list(csv.DictReader((out / "trials.csv").open()))
    assert summary["best"] is None and summary["files"] == ["trials.csv", "tune.json"]
    fastest = summary["fastest"]
    assert fastest["time_ms"] > 0.001
    assert fastest["time_ms"] == pytest.approx(min(
        float(r["remeasured_ms"]) for r in rows if r["remeasured_ms"]), rel=1e-5)
    # one line on stderr: the fastest time, and the budget to ask for instead
    assert stderr.count("\n") == 1 and "Traceback" not in stderr, stderr
    assert f"{fastest['time_ms']:.3f} ms" in stderr and "--budget-ms" in stderr
    assert "fix: raise --budget-ms to at least" in stderr
    # stdout names what was written, and best.yaml was not
    assert str(out / "best.yaml") not in stdout
    assert f"wrote {out / 'trials.csv'} and {out / 'tune.json'}" in stdout


def test_ssim_ranks_higher_is_better(setting, tmp_path):
    out = tmp_path / "ssim"
    # 20x the default's time: most settings fit (the space's largest counts, 16 slices x 32
    # steps, need more), so among those that met the budget the rank alone decides
    budget = round(20 * setting["default_ms"], 3)
    code, stdout, stderr = _run(["tune", "gtao", str(setting["scenes"][0]), "--budget-ms",
                                 str(budget), "--trials", "4", "--metric", "ssim",
                                 "--out", str(out), *TUNE_ARGS])
    assert code == 0, stderr
    summary = json.loads((out / "tune.json").read_text())
    assert summary["metric"] == "ssim" and summary["higher_is_better"] is True
    scored = [r for r in summary["trial_records"] if r["error"] is not None]
    assert len({r["error"] for r in scored}) > 1
    met = [r for r in scored if r["met_budget"]]
    assert summary["best"]["error_in_search"] == max(r["error"] for r in met)
    # a setting with a higher SSIM was passed over only for not meeting the budget
    assert all(not r["met_budget"] for r in scored
               if r["error"] > summary["best"]["error_in_search"])
    assert "SSIM" in stdout
    rows = list(csv.DictReader((out / "trials.csv").open()))
    assert "ssim" in rows[0] and "mae" not in rows[0]


@pytest.mark.parametrize("metric", ["bias", "flop", ""])
def test_unknown_metric_is_a_user_error(tmp_path, metric):
    code, _, stderr = _run(["tune", "gtao", "--budget-ms", "1", "--metric", metric,
                            "--out", str(tmp_path / "t"), "--size", "16x8"])
    assert code == 2 and stderr.count("\n") == 1 and "Traceback" not in stderr, stderr
    assert "--metric" in stderr and "fix:" in stderr and "ssim" in stderr
    assert not (tmp_path / "t").exists()


# ---- the choice itself, on made-up measurements ---------------------------------------------

def _fake(times: dict):
    """A re-measure that returns the given time per setting and counts its calls."""
    calls = []

    def remeasure(params):
        calls.append(params["id"])
        return Evaluation(0.0, times[params["id"]])
    return remeasure, calls


def _c(trial, error, time_ms, is_default=False):
    return Candidate(trial, {"id": trial}, error, time_ms, is_default)


def test_choice_skips_a_better_default_over_the_budget():
    """The Cornell box case: the default (better error, 33 ms) over a 10 ms budget; trial 12
    at 6.1 ms fits. The best is trial 12, not the default."""
    default = _c(0, 0.010, 33.0, True)
    near = _c(3, 0.015, 11.0)        # within the margin in the search, over when re-measured
    fits = _c(12, 0.020, 6.1)
    far = _c(7, 0.012, 40.0)         # far over in the search: never re-measured
    remeasure, calls = _fake({0: 33.5, 3: 10.4, 12: 6.3, 7: 39.0})
    best, considered = choose_best([default, near, fits, far], [], default, remeasure,
                                   budget=10.0, metric="mae", echo=lambda *_: None)
    assert best is fits
    assert set(considered) == {0, 3, 12} and 7 not in calls
    assert 11.0 <= 10.0 * (1 + REMEASURE_MARGIN)


def test_choice_keeps_the_default_only_where_it_meets_the_budget_and_wins():
    default = _c("default", 0.010, 5.0, True)
    worse = _c(1, 0.020, 2.0)
    remeasure, _ = _fake({"default": 5.2, 1: 2.1})
    best, _ = choose_best([worse, default], [], default, remeasure, budget=6.0,
                          metric="mae", echo=lambda *_: None)
    assert best is default
    best, _ = choose_best([worse, default], [], default, remeasure, budget=5.0,
                          metric="mae", echo=lambda *_: None)
    assert best is worse


def test_choice_with_nothing_in_budget_measures_the_fastest():
    """The spot case: nothing meets 8 ms; the fastest (a pruned trial here) is measured so
    the message can name its time."""
    default = _c(0, 0.01, 12.65, True)
    slow = _c(1, 0.02, 30.0)
    pruned = _c(2, float("nan"), 9.5)
    remeasure, calls = _fake({0: 12.7, 1: 31.0, 2: 9.9})
    best, considered = choose_best([default, slow], [pruned], default, remeasure,
                                   budget=8.0, metric="mae", echo=lambda *_: None)
    assert best is None and considered[2].time_ms == 9.9 and 1 not in calls


def test_choice_ranks_psnr_and_ssim_higher_first():
    default = _c(0, 0.80, 1.0, True)
    better = _c(1, 0.90, 1.0)
    remeasure, _ = _fake({0: 1.0, 1: 1.0})
    for metric, expect in (("ssim", better), ("psnr", better), ("mae", default),
                           ("rmse", default)):
        best, _ = choose_best([default, better], [], default, remeasure, budget=2.0,
                              metric=metric, echo=lambda *_: None)
        assert best is expect, metric
