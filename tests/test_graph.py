"""Graph validation (every bad case names its line), culling and lifetimes in the plan."""
from __future__ import annotations

import textwrap

import pytest

from clao.errors import GraphError
from clao.graph.plan import make_plan
from clao.graph.spec import graph_from_text, load_graph
from clao.resources import packaged_names

GOOD = textwrap.dedent("""\
    name: t
    nodes:
      gbuffer: {stage: gbuffer.embree}
      ssao:
        stage: ao.ssao
        inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
        params: {samples: 8, radius: 0.5}
      blur:
        stage: filter.bilateral
        inputs: {src: ssao.ao, depth: gbuffer.depth}
        params: {axis: x, radius: 2, sigma: 1.0}
      shade:
        stage: shade.blinn_phong
        inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
                 mask: gbuffer.mask, ao: blur.out}
    outputs: {ao: blur.out, image: shade.color, raw: ssao.ao}
    """)


# the packaged graphs the contract requires by name (docs/reference.md lists them)
# The contract's required technique graphs (../shared/SPEC.md, "Required packaged graphs"),
# whose AO node is named after the graph: a fixed list because it IS the contract. Every
# other packaged graph is checked by the same test without being listed; what the contract
# names but is not packaged yet is in docs/README.md's "Not yet implemented", which
# tests/test_toy_technique.py holds to this list.
SPEC_GRAPHS = ("ssao", "rtao", "hbao", "gtao", "sao", "vbao", "ssrt")


def _err(text: str) -> GraphError:
    with pytest.raises(GraphError) as info:
        graph_from_text(text, "g.yaml")
    return info.value


class TestValidation:
    def test_good_graph_parses(self):
        g = graph_from_text(GOOD, "g.yaml")
        assert list(g.nodes) == ["gbuffer", "ssao", "blur", "shade"]
        assert g.outputs["ao"] == ("blur", "out")

    @pytest.mark.parametrize("name", packaged_names("graphs"))
    def test_packaged_graphs_load(self, name):
        """Every graph in graphs/ loads (a stage it names that is not registered fails,
        it does not skip) and has a `gbuffer` node with the five ports. The required
        graphs also have an `ao` output and an AO node named after the graph, whose AO
        radius (its `ao_radius` parameter) is what `--set <graph>.<radius>` sets."""
        from clao.core.params import ROLE_AO_RADIUS, params_with_role
        g = load_graph(name)
        assert "gbuffer" in g.nodes
        for port in ("position", "normal", "albedo", "depth", "mask"):
            assert port in g.nodes["gbuffer"].stage_cls.outputs
        if name in SPEC_GRAPHS:
            assert "ao" in g.outputs
            assert name in g.nodes and g.nodes[name].stage.startswith("ao."), name
            assert params_with_role(g.nodes[name].stage_cls.Params, ROLE_AO_RADIUS)

    def test_the_seed_graphs_are_packaged(self):
        assert {"ssao", "rtao"} <= set(packaged_names("graphs"))

    def test_unknown_stage_names_line_and_suggests(self):
        e = _err(GOOD.replace("stage: ao.ssao", "stage: ao.sssao"))
        assert e.line == 5 and "unknown stage" in e.message and "ao.ssao" in e.fix

    def test_unknown_input_port(self):
        e = _err(GOOD.replace("{src: ssao.ao,", "{source: ssao.ao,"))
        assert e.line == 10 and "no input port 'source'" in e.message and "src" in e.fix

    def test_unknown_output_port_of_producer(self):
        e = _err(GOOD.replace("src: ssao.ao", "src: ssao.occlusion"))
        assert e.line == 10 and "no output 'occlusion'" in e.message

    def test_dangling_input_node(self):
        e = _err(GOOD.replace("src: ssao.ao", "src: nowhere.ao"))
        assert e.line == 10 and "no node 'nowhere'" in e.message

    def test_unknown_param_did_you_mean(self):
        e = _err(GOOD.replace("samples: 8", "sampels: 8"))
        assert e.line == 7 and "sampels" in e.message and "samples" in e.fix

    def test_wrong_type(self):
        e = _err(GOOD.replace("samples: 8", "samples: many"))
        assert e.line == 7 and "samples" in e.message

    def test_out_of_range(self):
        e = _err(GOOD.replace("radius: 0.5", "radius: 0"))
        assert e.line == 7 and "radius" in e.message

    def test_negative_samples(self):
        e = _err(GOOD.replace("samples: 8", "samples: -4"))
        assert "samples" in e.message

    def test_cycle(self):
        text = GOOD.replace("src: ssao.ao", "src: shade.color").replace(
            "ao: blur.out}", "ao: blur.out}")
        # shade.color is vec3, blur.src scalar → kind error first; make a scalar cycle instead
        text = textwrap.dedent("""\
            nodes:
              gbuffer: {stage: gbuffer.embree}
              a: {stage: filter.bilateral, inputs: {src: b.out, depth: gbuffer.depth}}
              b: {stage: filter.bilateral, inputs: {src: a.out, depth: gbuffer.depth}}
            outputs: {x: a.out}
            """)
        e = _err(text)
        assert "cycle" in e.message and e.line in (3, 4)
        assert "a → b → a" in e.message or "b → a → b" in e.message

    def test_kind_mismatch(self):
        e = _err(GOOD.replace("src: ssao.ao", "src: gbuffer.normal"))
        assert "takes a scalar image" in e.message

    def test_missing_required_input(self):
        e = _err(GOOD.replace("{src: ssao.ao, depth: gbuffer.depth}", "{src: ssao.ao}"))
        assert "required input 'depth'" in e.message and e.line == 8

    def test_unknown_top_level_key(self):
        e = _err("nodez: {}\n" + GOOD)
        assert e.line == 1 and "nodes" in e.fix

    def test_malformed_yaml(self):
        e = _err("nodes: {gbuffer: {stage: gbuffer.embree}\n")
        assert "not valid YAML" in e.message

    def test_bad_output_reference(self):
        e = _err(GOOD.replace("image: shade.color", "image: shade.colour"))
        assert e.line == 16 and "colour" in e.message and "color" in e.fix

    def test_overrides_are_validated(self):
        g = graph_from_text(GOOD, "g.yaml")
        assert g.validated_params({"ssao.samples": 16})["ssao"].samples == 16
        with pytest.raises(GraphError, match="no parameter 'sampels'"):
            g.validated_params({"ssao.sampels": 16})
        with pytest.raises(GraphError, match="no node 'sao'"):
            g.validated_params({"sao.samples": 16})
        with pytest.raises(GraphError) as info:
            g.validated_params({"ssao.radius": -1})
        assert info.value.file == "--set ssao.radius"


class TestPlan:
    def test_full_plan_order_and_release(self):
        plan = make_plan(graph_from_text(GOOD, "g.yaml"))
        assert plan.order == ["gbuffer", "ssao", "blur", "shade"]
        assert plan.culled == {}
        released = {ref: s.node for s in plan.steps for ref in s.release_after}
        assert released[("gbuffer", "position")] == "shade"
        assert ("ssao", "ao") not in released          # a requested output is kept
        assert ("blur", "out") not in released

    def test_cull_to_requested_output(self):
        plan = make_plan(graph_from_text(GOOD, "g.yaml"), outputs=["raw"])
        assert plan.order == ["gbuffer", "ssao"]
        assert set(plan.culled) == {"blur", "shade"}
        assert all("no requested output" in r for r in plan.culled.values())

    def test_node_port_output(self):
        plan = make_plan(graph_from_text(GOOD, "g.yaml"), outputs=["gbuffer.mask"])
        assert plan.order == ["gbuffer"]
        assert plan.outputs == {"gbuffer.mask": ("gbuffer", "mask")}

    def test_effect_ao_off_culls_ao_and_its_blur(self):
        plan = make_plan(graph_from_text(GOOD, "g.yaml"), effects={"ao": False})
        assert plan.order == ["gbuffer", "shade"]
        assert "effects.ao: false" in plan.culled["ssao"]
        assert "culled node 'ssao'" in plan.culled["blur"]
        assert "ao" not in plan.steps[1].inputs          # shading runs with AO = 1
        assert set(plan.dropped_outputs) == {"ao", "raw"}

    def test_effects_cull_what_only_fed_dropped_outputs(self):
        plan = make_plan(graph_from_text(GOOD, "g.yaml"), outputs=["image"],
                         effects={"shading": False})
        assert plan.order == [] and "image" in plan.dropped_outputs
        plan = make_plan(graph_from_text(GOOD, "g.yaml"), outputs=["ao"], effects={"ao": False})
        assert plan.order == [] and "effects.ao: false" in plan.dropped_outputs["ao"]

    def test_effect_shading_off(self):
        plan = make_plan(graph_from_text(GOOD, "g.yaml"), effects={"shading": False})
        assert "shade" in plan.culled and "image" in plan.dropped_outputs

    def test_unknown_requested_output(self):
        with pytest.raises(GraphError, match="no output 'imgae'"):
            make_plan(graph_from_text(GOOD, "g.yaml"), outputs=["imgae"])

    def test_dot(self):
        dot = make_plan(graph_from_text(GOOD, "g.yaml"), outputs=["raw"]).to_dot()
        assert dot.startswith("digraph") and "culled" in dot and '"ssao" -> "blur"' in dot


# A stage's parameters may need one of its optional inputs (`ao.gtao`'s multibounce needs
# albedo): `Stage.required_inputs`, checked when the graph is validated and planned.
MULTIBOUNCE = textwrap.dedent("""\
    nodes:
      gbuffer: {stage: gbuffer.embree}
      gtao:
        stage: ao.gtao
        inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
        params:
          radius: 0.5
          multibounce: true
    outputs: {ao: gtao.ao}
    """)


class TestParamsThatNeedInputs:
    def test_gtao_multibounce_declares_albedo(self):
        from clao.stages import get_stage
        gtao = get_stage("ao.gtao")
        needed = gtao.required_inputs(gtao.Params(multibounce=True))
        assert needed == {"albedo": "multibounce"} and gtao.inputs["albedo"].optional
        assert gtao.required_inputs(gtao.Params()) == {}

    def test_validation_names_node_param_input_and_line(self):
        from clao.errors import MissingInputError
        e = _err(MULTIBOUNCE)
        assert isinstance(e, MissingInputError) and e.exit_code == 2
        assert e.line == 8 and e.file == "g.yaml"
        assert "'gtao'" in e.message and "multibounce" in e.message and "'albedo'" in e.message
        assert "albedo: gbuffer.albedo" in e.fix and "multibounce off" in e.fix

    def test_a_set_override_is_named(self):
        g = graph_from_text(MULTIBOUNCE.replace("multibounce: true", "multibounce: false"),
                            "g.yaml")
        with pytest.raises(GraphError, match="needs input 'albedo'") as info:
            g.validated_params({"gtao.multibounce": True})
        assert info.value.file == "--set gtao.multibounce" and info.value.line is None

    def test_connected_albedo_passes(self):
        g = graph_from_text(MULTIBOUNCE.replace("depth: gbuffer.depth}",
                                                "depth: gbuffer.depth, albedo: gbuffer.albedo}"),
                            "g.yaml")
        assert g.validated_params()["gtao"].multibounce

    def test_a_culled_producer_is_caught_by_the_plan(self):
        """albedo from a shading node that the scene's `shading: false` culls."""
        from clao.graph.plan import prepare_params
        text = MULTIBOUNCE.replace("depth: gbuffer.depth}",
                                   "depth: gbuffer.depth, albedo: tint.color}").replace(
            "outputs:", "  tint:\n    stage: shade.blinn_phong\n"
            "    inputs: {position: gbuffer.position, normal: gbuffer.normal,\n"
            "             albedo: gbuffer.albedo, mask: gbuffer.mask}\noutputs:")
        g = graph_from_text(text, "g.yaml")
        params = g.validated_params()
        prepare_params(make_plan(g), params)              # shading on: tint runs
        plan = make_plan(g, effects={"shading": False})
        with pytest.raises(GraphError, match="producer 'tint' is culled") as info:
            prepare_params(plan, params)
        assert info.value.line == 8 and "effects.shading: false" in info.value.message
