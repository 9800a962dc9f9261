"""The scene's `ao_radius`: the radius of every AO node and the references' max_distance,
ranked `--set`/grid > scene > graph YAML > stage default, in render, the reference of
`render --reference`, sweeps and tune; a bad value is exit 2 naming its line."""
from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from clao.cli import main
from clao.errors import GraphError, SceneError, UserError
from clao.graph.spec import graph_from_text, load_graph
from clao.scene import load_scene

# one graph with three AO nodes of different stages, each with its own radius in the YAML
THREE_AO = """\
name: three
nodes:
  gbuffer: {stage: gbuffer.embree}
  ssao:
    stage: ao.ssao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
    params: {radius: 0.7}
  gtao:
    stage: ao.gtao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
    params: {radius: 0.9}
  rtao:
    stage: ao.rtao_embree
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
    params: {max_distance: 2.0, samples: 4}
outputs: {ao: gtao.ao, ssao: ssao.ao, rt: rtao.ao}
"""


def _scene(tmp_path, extra: str = "", name: str = "s.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent("""\
        camera: {position: [0, 1.2, 3], look_at: [0, 0.3, 0]}
        image: {width: 32, height: 20}
        objects:
          - {primitive: plane, size: [4, 4]}
          - primitive: sphere
            radius: 0.5
            transform: {translate: [0, 0.5, 0]}
        """) + extra)
    return p


def _radii(params) -> dict:
    return {"ssao": params["ssao"].radius, "gtao": params["gtao"].radius,
            "rtao": params["rtao"].max_distance}


class TestPrecedence:
    def test_scene_radius_beats_the_graph_yaml_on_every_ao_node(self, tmp_path):
        graph = graph_from_text(THREE_AO, "three.yaml")
        scene = load_scene(_scene(tmp_path, "ao_radius: 0.3\n"))
        assert scene.ao_radius == 0.3
        assert _radii(graph.validated_params()) == {"ssao": 0.7, "gtao": 0.9, "rtao": 2.0}
        assert _radii(graph.validated_params(scene=scene)) == {"ssao": 0.3, "gtao": 0.3,
                                                               "rtao": 0.3}

    def test_set_beats_the_scene(self, tmp_path):
        graph = graph_from_text(THREE_AO, "three.yaml")
        scene = load_scene(_scene(tmp_path, "ao_radius: 0.3\n"))
        p = graph.validated_params({"gtao.radius": 1.5}, scene=scene)
        assert _radii(p) == {"ssao": 0.3, "gtao": 1.5, "rtao": 0.3}

    def test_without_a_scene_radius_the_graph_yaml_stands(self, tmp_path):
        graph = graph_from_text(THREE_AO, "three.yaml")
        scene = load_scene(_scene(tmp_path))
        assert scene.ao_radius is None
        assert _radii(graph.validated_params(scene=scene)) == {"ssao": 0.7, "gtao": 0.9,
                                                               "rtao": 2.0}

    def test_over_the_stage_default(self, tmp_path):
        graph = graph_from_text(THREE_AO.replace("params: {radius: 0.7}", "params: {}"),
                                "three.yaml")
        assert graph.validated_params()["ssao"].radius == 0.5        # the stage's default
        scene = load_scene(_scene(tmp_path, "ao_radius: 0.25\n"))
        assert graph.validated_params(scene=scene)["ssao"].radius == 0.25

    def test_lengths_keep_their_proportion_to_the_radius(self, tmp_path):
        """SSAO's bias 0.025 at radius 0.5 would hide every occluder at radius 0.0125 (a
        15 cm scan): the scene's radius scales the graph's world-space lengths with it."""
        scene = load_scene(_scene(tmp_path, "ao_radius: 0.05\n"))
        p = load_graph("ssao").validated_params(scene=scene)
        assert p["ssao"].radius == 0.05 and p["ssao"].bias == pytest.approx(0.0025)
        p = load_graph("sao").validated_params(scene=scene)
        own = load_graph("sao").validated_params()
        k = 0.05 / own["sao"].radius
        for node in ("blur_x", "blur_y"):
            assert p[node].depth_tolerance == pytest.approx(own[node].depth_tolerance * k)
        # `--set` still wins, and what is not a world-space length is untouched
        p = load_graph("ssao").validated_params({"ssao.bias": 0.01}, scene=scene)
        assert p["ssao"].bias == 0.01
        assert p["blur_x"].depth_threshold == load_graph("ssao").validated_params()[
            "blur_x"].depth_threshold

    def test_no_scaling_without_an_ao_output(self, tmp_path):
        graph = graph_from_text(THREE_AO.replace("outputs: {ao: gtao.ao,", "outputs: {"),
                                "three.yaml")
        scene = load_scene(_scene(tmp_path, "ao_radius: 0.05\n"))
        p = graph.validated_params(scene=scene)
        assert p["ssao"].radius == 0.05 and p["ssao"].bias == 0.025

    def test_a_stage_that_rejects_it_names_the_scene_line(self, tmp_path, monkeypatch):
        """A stage (another package's) whose radius has an upper bound: the error is the
        scene's, at its ao_radius line."""
        import clao.graph.spec as spec_mod
        from clao.stages import get_stage
        from clao.core.params import ROLE_AO_RADIUS, param
        real = get_stage("ao.ssao")

        class Bounded(real):
            class Params(real.Params):
                radius: float = param(0.5, role=ROLE_AO_RADIUS, gt=0, le=1.0)

        monkeypatch.setattr(spec_mod, "get_stage",
                            lambda name: Bounded if name == "ao.ssao" else get_stage(name))
        graph = load_graph("ssao")
        path = _scene(tmp_path, "ao_radius: 4.0\n")
        with pytest.raises(GraphError) as info:
            graph.validated_params(scene=load_scene(path))
        e = info.value
        assert e.file == str(path) and e.line == 8 and "ao_radius 4.0" in e.message
        assert "ao_radius" in e.fix and "--set ssao.radius" in e.fix


class TestBadValues:
    @pytest.mark.parametrize("value", ["0", "-1", ".inf", ".nan", "big", "[1, 2]"])
    def test_rejected_with_its_line(self, tmp_path, value):
        with pytest.raises(SceneError) as info:
            load_scene(_scene(tmp_path, f"ao_radius: {value}\n"))
        assert info.value.line == 8 and "ao_radius" in info.value.message

    def test_cli_exit_2_one_line(self, tmp_path, capsys):
        path = _scene(tmp_path, "ao_radius: 0\n")
        assert main(["render", str(path), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert f"{path}:8" in err and "ao_radius" in err and "Traceback" not in err


def _stage_params(report: dict, node: str) -> dict:
    return next(s["params"] for s in report["stages"] if s["node"] == node)


class TestRuns:
    def test_render_uses_it_and_set_wins(self, tmp_path, capsys):
        path = _scene(tmp_path, "ao_radius: 0.3\n")
        out = tmp_path / "o"
        assert main(["render", str(path), "--graph", "gtao", "--output", "ao", "--out",
                     str(out), "--no-progress"]) == 0
        rep = json.loads((out / "report.json").read_text())
        assert _stage_params(rep, "gtao")["radius"] == 0.3
        assert main(["render", str(path), "--graph", "gtao", "--output", "ao", "--out",
                     str(out), "--set", "gtao.radius=1.5", "--no-progress"]) == 0
        rep = json.loads((out / "report.json").read_text())
        assert _stage_params(rep, "gtao")["radius"] == 1.5

    def test_the_rtao_graph_takes_it_as_max_distance(self, tmp_path):
        import clao
        path = _scene(tmp_path, "ao_radius: 0.3\n")
        r = clao.render(str(path), graph="rtao", overrides={"rtao.samples": 4},
                        outputs=["ao"])
        assert _stage_params(r.report, "rtao")["max_distance"] == 0.3

    def test_render_reference_uses_it(self, tmp_path, capsys, monkeypatch):
        monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
        path = _scene(tmp_path, "ao_radius: 0.3\n")
        assert main(["render", str(path), "--graph", "gtao", "--reference", "4", "--out",
                     str(tmp_path / "o"), "--no-progress"]) == 0
        assert "radius 0.3," in capsys.readouterr().out
        assert main(["render", str(path), "--graph", "gtao", "--reference", "4", "--set",
                     "gtao.radius=0.7", "--out", str(tmp_path / "o"), "--no-progress"]) == 0
        assert "radius 0.7," in capsys.readouterr().out

    def test_sweep_references_use_it_and_a_grid_wins(self, tmp_path):
        from clao.evidence.sweep import SweepSpec, plan_sweep
        path = _scene(tmp_path, "ao_radius: 0.3\n")
        plan = plan_sweep(SweepSpec(scenes=[str(path)], graphs=["gtao"],
                                    grid={"gtao.quality": ["low"]}))
        assert [r.max_distance for r in plan.references.values()] == [0.3]
        plan = plan_sweep(SweepSpec(scenes=[str(path)], graphs=["gtao"],
                                    grid={"gtao.radius": [0.2, 0.6]}))
        assert sorted(r.max_distance for r in plan.references.values()) == [0.2, 0.6]

    def test_sweep_row_reports_it(self, tmp_path):
        from clao.evidence.jobs import Job, run_job
        from clao.evidence.reference import Reference
        path = _scene(tmp_path, "ao_radius: 0.3\n")
        ref = Reference(np.ones((20, 32), np.float32), np.zeros((20, 32), np.float32),
                        np.ones((20, 32), np.float32), {"samples": 4})
        row = run_job(Job(str(path), 0, (32, 20), "gtao", runs=1), ref)
        assert row["radius"] == 0.3

    def test_tune_references_use_each_scenes_radius(self, tmp_path, monkeypatch):
        from clao.evidence import tune

        class Seen(Exception):
            pass

        seen = []

        def reference(self, view, radius):
            seen.append(radius)
            raise Seen

        monkeypatch.setattr(tune.Evaluator, "reference", reference)
        ev = tune.Evaluator(load_graph("gtao"), None, runs=1, reference_samples=4)
        for text, want in (("ao_radius: 0.3\n", 0.3), ("", 0.5)):
            scene = load_scene(_scene(tmp_path, text, name=f"s{len(seen)}.yaml"))
            view = tune.View(scene.name, 0, scene, (32, 20))
            with pytest.raises(Seen):
                ev.evaluate({}, [view])
            assert seen[-1] == want
        with pytest.raises(Seen):
            ev.evaluate({"gtao.radius": 0.8}, [view])
        assert seen[-1] == 0.8


def test_api_prepare_run_checks_set_before_loading_the_scene(tmp_path):
    """A bad --set fails even when the scene file is missing: the graph comes first."""
    from clao.api import prepare_run
    with pytest.raises(UserError, match="no node"):
        prepare_run(tmp_path / "missing.yaml", "ssao", overrides={"nope.radius": 1})
