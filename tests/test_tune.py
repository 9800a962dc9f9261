"""`clao tune`: a search under a time budget that beats a poor default on held-out views,
resumes from its journal, honours the graph's `tune:` section, and rejects bad budgets and
graphs with nothing to tune (exit 2, one line)."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml

from clao.cli import main
from clao.evidence.tune import orbit_cameras, search_space, split_views
from clao.graph.spec import graph_from_text, load_graph
from clao.resources import graphs_dir
from clao.scene import load_scene

SIZE = "48x27"


def _poor_ssao_graph(tmp_path: Path, tune: dict | None = None) -> Path:
    """The packaged ssao graph with a poor bias (AO far too bright) and few samples."""
    data = yaml.safe_load((graphs_dir() / "ssao.yaml").read_text())
    data["nodes"]["ssao"]["params"].update({"bias": 0.45, "samples": 8})
    if tune is not None:
        data["tune"] = tune
    path = tmp_path / "poor_ssao.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))


def _tune(graph, out, *extra) -> int:
    return main(["tune", str(graph), "--size", SIZE, "--reference-samples", "32",
                 "--runs", "1", "--out", str(out), "--no-progress", *extra])


def test_tune_beats_a_poor_default_on_held_out_views(tmp_path):
    graph = _poor_ssao_graph(tmp_path)
    # a generous budget: 64x27 renders take well under a millisecond of device time
    assert _tune(graph, tmp_path / "t", "--budget-ms", "20", "--trials", "6") == 0
    summary = json.loads((tmp_path / "t" / "tune.json").read_text())
    best, default = summary["best"], summary["default"]
    assert best is not None
    assert best["time_ms"] <= summary["budget_ms"]
    assert best["error_held_out"] < default["error_held_out"]
    assert best["error_tuned_views"] < default["error_tuned_views"]
    # the AO radius and seeds are never searched
    keys = {d["key"] for d in summary["space"]}
    assert "ssao.radius" not in keys and not any(k.endswith(".seed") for k in keys)
    # best.yaml is a ready graph with the winner's parameters, radius untouched
    tuned = load_graph(str(tmp_path / "t" / "best.yaml"))
    p = tuned.validated_params()
    assert p["ssao"].radius == load_graph(str(graph)).validated_params()["ssao"].radius
    for key, value in best["params"].items():
        node, _, name = key.partition(".")
        assert getattr(p[node], name) == pytest.approx(value)
    rows = list(csv.DictReader((tmp_path / "t" / "trials.csv").open()))
    assert {"trial", "state", "mae", "time_ms", "remeasured_ms", "met_budget",
            "best"} <= set(rows[0])
    # six trials, and the default settings (bias 0.45 lies outside the space) as their own row
    assert len([r for r in rows if r["state"] != "default"]) == 6
    assert [r["trial"] for r in rows if r["state"] == "default"] == ["default"]


def test_tune_resumes_from_its_journal(tmp_path):
    graph = _poor_ssao_graph(tmp_path, tune={"ssao.samples": [4, 8], "blur_x.radius": [0, 2],
                                            "blur_y.radius": [0, 2]})
    out = tmp_path / "t"
    assert _tune(graph, out, "--budget-ms", "20", "--trials", "2") == 0
    assert _tune(graph, out, "--budget-ms", "20", "--trials", "3") == 0
    rows = list(csv.DictReader((out / "trials.csv").open()))
    trials = [r for r in rows if r["state"] != "default"]    # the default is no trial here
    assert [int(r["trial"]) for r in trials] == [0, 1, 2]     # 2 resumed + 1 new, not 2 + 3
    # the graph's tune: section narrowed the search
    assert all(4 <= int(r["ssao.samples"]) <= 8 for r in trials)
    assert all(0 <= int(r["blur_x.radius"]) <= 2 for r in trials)


def test_graph_tune_section_is_checked(tmp_path, capsys):
    for tune, needle in (({"ssao.radius": [0.1, 1.0]}, "AO radius"),
                         ({"ssao.seed": [1, 2]}, "seed"),
                         ({"nosuch.samples": [1, 2]}, "no node"),
                         ({"ssao.samples": [64, 8]}, "not below"),
                         ({"ssao.samples": [0, 8]}, "not a valid value"),
                         ({"ssao.samples": []}, "list of choices")):
        graph = _poor_ssao_graph(tmp_path, tune=tune)
        code = _tune(graph, tmp_path / "bad", "--budget-ms", "1", "--trials", "1")
        err = capsys.readouterr().err
        assert code == 2, (tune, err)
        assert needle in err and "Traceback" not in err, err
        assert str(graph) in err
        assert not (tmp_path / "bad" / "best.yaml").exists()


@pytest.mark.parametrize("budget", ["0", "-1", "nan", "inf", "abc"])
def test_bad_budgets_are_user_errors(tmp_path, capsys, budget):
    assert _tune("ssao", tmp_path / "t", "--budget-ms", budget) == 2
    err = capsys.readouterr().err
    assert "--budget-ms" in err and "fix:" in err and "Traceback" not in err


def test_a_graph_with_nothing_to_tune_is_a_user_error(tmp_path, capsys):
    assert _tune("rtao", tmp_path / "t", "--budget-ms", "5") == 2
    err = capsys.readouterr().err
    assert "nothing to tune" in err and "Traceback" not in err
    assert not (tmp_path / "t" / "tune.json").exists()


def test_search_space_comes_from_the_stage_models():
    g = load_graph("ssao")
    dims = {d.key: d for d in search_space(g)}
    assert dims["ssao.samples"].kind == "int" and dims["ssao.samples"].log
    assert dims["ssao.depth_test"].kind == "categorical"
    assert "ssao.radius" not in dims and "ssao.seed" not in dims
    assert "blur_x.axis" not in dims                # declares no range: not tuned


def test_held_out_views_come_from_an_orbit_for_one_camera_scenes():
    scene = load_scene("demo")
    cams = orbit_cameras(scene, 4, seed=0)
    assert len(cams) == 4 and cams[0] is scene.camera
    import numpy as np
    d0 = np.linalg.norm(np.asarray(cams[0].position) - cams[0].look_at)
    for c in cams[1:]:
        assert np.linalg.norm(np.asarray(c.position) - c.look_at) == pytest.approx(d0)
        assert not np.allclose(c.position, cams[0].position)
    tune_v, held = split_views(cams)
    assert tune_v and held and not set(map(id, tune_v)) & set(map(id, held))
    # same seed, same orbit
    again = orbit_cameras(scene, 4, seed=0)
    assert all(np.allclose(a.position, b.position) for a, b in zip(cams, again))


def test_budget_default_is_the_default_settings_time(tmp_path):
    graph = _poor_ssao_graph(tmp_path)
    assert _tune(graph, tmp_path / "t", "--budget-ms", "default", "--trials", "2") == 0
    summary = json.loads((tmp_path / "t" / "tune.json").read_text())
    assert summary["budget_from_default"] is True
    assert summary["budget_ms"] == pytest.approx(summary["default"]["time_ms"])


def test_tune_searches_slices_and_steps_and_beats_gtao_high(tmp_path):
    """The search space holds a slice method's counts (integers, the preset's values as its
    start), and with a budget that holds more taps than `high`'s 2x4, the search finds a
    setting whose error on the tuning views is below `high`'s, measured on the same views
    against the same references (trial 0 is `high` itself)."""
    dims = {d.key: d for d in search_space(load_graph("gtao"))}
    assert dims["gtao.slices"].kind == "int" and dims["gtao.steps"].kind == "int"
    assert "gtao.quality" not in dims          # superseded by the counts it stands for
    data = yaml.safe_load((graphs_dir() / "gtao.yaml").read_text())
    assert data["nodes"]["gtao"]["params"]["quality"] == "high"
    # only the counts vary: the other parameters are pinned to the graph's values
    data["tune"] = {"gtao.slices": [1, 8], "gtao.steps": [2, 16], "gtao.falloff": [False],
                    "gtao.falloff_range": [0.615], "denoise.blur_beta": [1.2]}
    graph = tmp_path / "gtao_counts.yaml"
    graph.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "t"
    assert main(["tune", str(graph), "--size", "64x36", "--reference-samples", "64",
                 "--runs", "1", "--out", str(out), "--no-progress", "--budget-ms", "2000",
                 "--trials", "8"]) == 0
    summary = json.loads((out / "tune.json").read_text())
    default, best = summary["default"], summary["best"]
    assert default["params"]["gtao.slices"] == 2 and default["params"]["gtao.steps"] == 4
    assert best is not None and not best["is_default"]
    assert best["error_tuned_views"] < default["error_tuned_views"], (best, default)
    assert (best["params"]["gtao.slices"], best["params"]["gtao.steps"]) != (2, 4)
    tuned = load_graph(str(out / "best.yaml")).validated_params()["gtao"]
    assert tuned.slice_steps() == (best["params"]["gtao.slices"], best["params"]["gtao.steps"])
