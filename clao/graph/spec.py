"""Graph YAML → `GraphSpec`: every name, port, parameter and edge checked, with the line.

Nothing here touches a device: an invalid graph fails before any work starts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import GRAPH_FORMAT, GraphError
from ..resources import packaged_names, resolve_named
from ..schema import validate
from ..stages import get_stage, has_stage, stage_names
from ..core.params import ROLE_AO_RADIUS, ROLE_LENGTH, param_roles
from ..yamlio import LDict, check_keys, did_you_mean, load_file, load_text

if TYPE_CHECKING:
    import networkx

GRAPH_KEYS = ("name", "description", "nodes", "outputs", "tune")
NODE_KEYS = ("stage", "inputs", "params")


@dataclass
class NodeSpec:
    name: str
    stage: str
    inputs: dict[str, tuple[str, str]]
    params: dict[str, Any]
    line: int | None = None
    input_lines: dict[str, int | None] = field(default_factory=dict)
    param_lines: dict[str, int | None] = field(default_factory=dict)

    @property
    def stage_cls(self):
        return get_stage(self.stage)


@dataclass
class GraphSpec:
    name: str
    description: str
    file: str
    nodes: dict[str, NodeSpec]
    outputs: dict[str, tuple[str, str]]
    output_lines: dict[str, int | None] = field(default_factory=dict)
    tune: dict[str, list] = field(default_factory=dict)     # `clao tune` narrowing
    tune_lines: dict[str, int | None] = field(default_factory=dict)

    def validated_params(self, overrides: dict[str, Any] | None = None,
                         scene=None) -> dict[str, Any]:
        """Each node's pydantic Params, checked. The one place where a parameter's value is
        chosen: `node.param` overrides (`--set`, a sweep or tune grid) > the `ao_radius` of
        `scene` (a `Scene`) > the graph's YAML > the stage's default.

        The scene's `ao_radius` is every parameter of role `ao_radius`; the parameters of
        role `length` (a bias, a thickness, a depth tolerance) keep their proportion to the
        graph's own AO radius, so that a technique tuned at one scale works at another."""
        overrides = dict(overrides or {})
        per_node: dict[str, dict] = {n: dict(spec.params) for n, spec in self.nodes.items()}
        from_scene = set()
        radius = getattr(scene, "ao_radius", None)
        if radius is not None:
            scale = self._scale_for(radius)
            for name, spec in self.nodes.items():
                fields = spec.stage_cls.Params.model_fields
                for param, role in param_roles(spec.stage_cls.Params).items():
                    value = per_node[name].get(param, fields[param].default)
                    if role == ROLE_AO_RADIUS:
                        per_node[name][param] = radius
                    elif role == ROLE_LENGTH and scale != 1.0 and \
                            isinstance(value, (int, float)) and not isinstance(value, bool):
                        per_node[name][param] = value * scale
                    else:
                        continue
                    from_scene.add(f"{name}.{param}")
        for key, value in overrides.items():
            if "." not in key:
                raise GraphError(f"--set {key}: expected NODE.PARAM=VALUE", file=self.file,
                                 fix="for example --set ssao.samples=64")
            node, param = key.split(".", 1)
            if node not in self.nodes:
                raise GraphError(f"--set {key}: graph {self.name!r} has no node {node!r}",
                                 file=self.file,
                                 fix=did_you_mean(node, self.nodes) or
                                 f"nodes: {', '.join(self.nodes)}")
            fields = self.nodes[node].stage_cls.Params.model_fields
            if param not in fields and param not in self.nodes[node].stage_cls.schedule_knobs:
                raise GraphError(f"--set {key}: stage {self.nodes[node].stage} has no "
                                 f"parameter {param!r}", file=self.file,
                                 fix=did_you_mean(param, fields) or
                                 f"parameters: {', '.join(fields) or 'none'}")
            per_node[node][param] = value
        out = {}
        for name, spec in self.nodes.items():
            values, forced = self._split_schedule(name, per_node[name], overrides)
            try:
                out[name] = validate(spec.stage_cls.Params, values, file=self.file,
                                     what=f"params of node {name!r} ({spec.stage})",
                                     error_cls=GraphError)
                if forced:
                    out[name] = out[name].with_schedule(forced)
            except GraphError as exc:
                key = exc.loc[0] if getattr(exc, "loc", ()) else None
                if f"{name}.{key}" in from_scene and f"{name}.{key}" not in overrides:
                    exc.file, exc.line = scene.path or scene.name, scene.ao_radius_line
                    exc.message = (f"ao_radius {radius!r} (which sets {name}.{key}) is not "
                                   f"valid for node {name!r} ({spec.stage}): {exc.message}")
                    exc.fix = f"change the scene's ao_radius, or --set {name}.{key}=VALUE"
                else:
                    exc.file, exc.line = self.param_source(name, key, overrides)
                raise
            check_needed_inputs(self, name, out[name], spec.inputs, overrides)
        return out

    def _split_schedule(self, node: str, values: dict, overrides) -> tuple[dict, dict]:
        """(parameters, forced schedule knobs) of a node's values; a knob's bad value is a
        GraphError at the line (or `--set`) that gave it."""
        from ..core.schedule import KNOBS, split_schedule
        stage_cls = self.nodes[node].stage_cls
        try:
            return split_schedule(stage_cls, values)
        except ValueError as exc:
            knob = next((k for k in values if k in stage_cls.schedule_knobs and
                         k in str(exc)), None)
            file, line = self.param_source(node, knob, overrides) if knob else (self.file,
                                                                                None)
            raise GraphError(f"node {node!r} ({self.nodes[node].stage}): {exc}", file=file,
                             line=line, fix=f"{knob}: {KNOBS[knob][1]}" if knob else
                             "see docs/graph-format.md, schedule knobs") from None

    def _scale_for(self, radius: float) -> float:
        """The factor by which a scene's `ao_radius` scales the graph's other world-space
        lengths: against the AO radius the graph gives its `ao` output (1 without one)."""
        from .roles import ao_radius
        try:
            _, _, own = ao_radius(self, self.validated_params())
        except GraphError:
            return 1.0
        return radius / own if 0.0 < own < math.inf else 1.0

    def param_source(self, node: str, param: str, overrides) -> tuple[str, int | None]:
        """(file, line) where a node's parameter was set: `--set NODE.PARAM`, its YAML line,
        or the node's line when it keeps its default."""
        if f"{node}.{param}" in (overrides or {}):
            return f"--set {node}.{param}", None
        spec = self.nodes[node]
        return self.file, spec.param_lines.get(param, spec.line)

    def resolve_output(self, name: str) -> tuple[str, str]:
        """A graph output name or a `node.port`, as (node, port)."""
        if name in self.outputs:
            return self.outputs[name]
        if "." in name:
            node, port = name.split(".", 1)
            if node in self.nodes and port in self.nodes[node].stage_cls.outputs:
                return node, port
        choices = list(self.outputs) + [f"{n}.{p}" for n, s in self.nodes.items()
                                        for p in s.stage_cls.outputs]
        raise GraphError(f"graph {self.name!r} has no output {name!r}", file=self.file,
                         fix=did_you_mean(name, choices) or
                         f"outputs: {', '.join(self.outputs)} or any NODE.PORT")

    def digraph(self) -> networkx.DiGraph:
        import networkx as nx                 # here: validating a graph needs no networkx
        g = nx.DiGraph()
        for name, spec in self.nodes.items():
            g.add_node(name, stage=spec.stage)
        for name, spec in self.nodes.items():
            for port, (src, src_port) in spec.inputs.items():
                if g.has_edge(src, name):
                    g.edges[src, name]["ports"].append((src_port, port))
                else:
                    g.add_edge(src, name, ports=[(src_port, port)])
        return g


def check_needed_inputs(graph: GraphSpec, node: str, params, connected,
                        overrides=None, culled: dict[str, str] | None = None) -> None:
    """Every optional input that the node's parameters need is among `connected` (its
    ports, or those a plan keeps; `culled` says why a producer is gone), else a
    `MissingInputError` naming the node, the parameter, the input and where it was set."""
    from ..errors import MissingInputError
    from ..core.checks import drop_hint
    spec = graph.nodes[node]
    for port, param in spec.stage_cls.required_inputs(params).items():
        if port in connected:
            continue
        file, line = graph.param_source(node, param, overrides)
        value = getattr(params, param)
        shown = str(value).lower() if isinstance(value, bool) else repr(value)
        src = spec.inputs.get(port, (None, None))[0]
        if culled is not None and src in culled:
            raise MissingInputError(
                f"node {node!r} ({spec.stage}): {param}: {shown} needs input {port!r}, but "
                f"its producer {src!r} is culled ({culled[src]})", file=file, line=line,
                fix=f"{drop_hint(params, param)}, or connect {port} to a node that runs")
        kind = spec.stage_cls.inputs[port].kind
        producers = [f"{n}.{p}" for n, s in graph.nodes.items() if n != node
                     for p, out in s.stage_cls.outputs.items() if p == port and out.kind == kind]
        raise MissingInputError(
            f"node {node!r} ({spec.stage}): {param}: {shown} needs input {port!r}, which is "
            "not connected", file=file, line=line,
            fix=f"add inputs: {{{port}: {producers[0] if producers else 'NODE.PORT'}}} to "
                f"node {node!r}, or {drop_hint(params, param)}")


def _ref(text: Any, file: str, line: int | None, what: str) -> tuple[str, str]:
    if not isinstance(text, str) or text.count(".") < 1 or text.startswith(".") or \
            text.endswith("."):
        raise GraphError(f"{what}: expected NODE.PORT, got {text!r}", file=file, line=line,
                         fix="write the producing node and its port, e.g. gbuffer.depth")
    node, port = text.split(".", 1)
    return node, port


def load_graph(name_or_path: str | Path = "ssao") -> GraphSpec:
    path = resolve_named("graphs", name_or_path)
    if path is None:
        raise GraphError(f"no graph file or packaged graph named {str(name_or_path)!r}",
                         fix=f"give a path or one of: {', '.join(packaged_names('graphs'))}")
    return parse_graph(load_file(path, GraphError), str(path))


def _find_cycle(nodes: dict[str, NodeSpec]) -> list[str] | None:
    """A cycle of nodes in data-flow order, its first node repeated at the end; or None."""
    from graphlib import CycleError, TopologicalSorter
    sorter = TopologicalSorter({name: {src for src, _ in spec.inputs.values()}
                                for name, spec in nodes.items()})
    try:
        sorter.prepare()
    except CycleError as exc:
        return list(exc.args[1])
    return None


def _parse_tune(data, nodes: dict[str, NodeSpec], file: str):
    """The optional `tune: {node.param: [low, high] or [v1, v2, ...]}` section (docs/graph-format.md);
    what it may name is checked further by `clao tune` against the stages' declarations."""
    raw = data.get("tune")
    if raw is None:
        return {}, {}
    line = data.key_line("tune") if isinstance(data, LDict) else None
    if not isinstance(raw, dict):
        raise GraphError("tune: must map NODE.PARAM to [low, high] or a list of choices",
                         file=file, line=line, fix="e.g. tune: {ssao.samples: [8, 32]}")
    tune, lines = {}, {}
    for key, values in raw.items():
        kline = raw.key_line(key) if isinstance(raw, LDict) else line
        node, _, param = str(key).partition(".")
        if node not in nodes:
            raise GraphError(f"tune: {key}: no node {node!r}", file=file, line=kline,
                             fix=did_you_mean(node, nodes) or f"nodes: {', '.join(nodes)}")
        fields = nodes[node].stage_cls.Params.model_fields
        if param not in fields:
            raise GraphError(f"tune: {key}: stage {nodes[node].stage} has no parameter "
                             f"{param!r}", file=file, line=kline,
                             fix=did_you_mean(param, fields) or
                             f"parameters: {', '.join(fields) or 'none'}")
        if not isinstance(values, list) or not values:
            raise GraphError(f"tune: {key} must be [low, high] or a non-empty list of choices",
                             file=file, line=kline, fix=f"e.g. {key}: [8, 32]")
        tune[str(key)] = list(values)
        lines[str(key)] = kline
    return tune, lines


def graph_from_text(text: str, file: str = "<text>") -> GraphSpec:
    return parse_graph(load_text(text, file, GraphError), file)


def parse_graph(data: Any, file: str) -> GraphSpec:
    if not isinstance(data, dict):
        raise GraphError("a graph file must be a mapping with nodes: and outputs:", file=file,
                         line=getattr(data, "line", 1), fix=GRAPH_FORMAT)
    check_keys(data, GRAPH_KEYS, file=file, what="the graph", error_cls=GraphError)
    nodes_raw = data.get("nodes")
    if not isinstance(nodes_raw, dict) or not nodes_raw:
        raise GraphError("the graph has no nodes", file=file,
                         line=data.key_line("nodes") if isinstance(data, LDict) else None,
                         fix="add a nodes: mapping of name → {stage, inputs, params}")
    nodes: dict[str, NodeSpec] = {}
    for name, raw in nodes_raw.items():
        line = nodes_raw.key_line(name) if isinstance(nodes_raw, LDict) else None
        if not isinstance(name, str) or not name.isidentifier():
            raise GraphError(f"node name {name!r} must be an identifier (letters, digits, _)",
                             file=file, line=line, fix="rename the node")
        if not isinstance(raw, dict):
            raise GraphError(f"node {name!r} must be a mapping with stage:", file=file,
                             line=line, fix=f"write {name}: {{stage: ao.ssao, ...}}")
        check_keys(raw, NODE_KEYS, file=file, what=f"node {name!r}", error_cls=GraphError)
        stage = raw.get("stage")
        if not isinstance(stage, str) or not has_stage(stage):
            raise GraphError(f"node {name!r}: unknown stage {stage!r}", file=file,
                             line=raw.key_line("stage") if "stage" in raw else line,
                             fix=did_you_mean(str(stage), stage_names()) or
                             f"stages: {', '.join(stage_names())}")
        cls = get_stage(stage)
        inputs_raw = raw.get("inputs") or {}
        if not isinstance(inputs_raw, dict):
            raise GraphError(f"node {name!r}: inputs must map port → NODE.PORT", file=file,
                             line=raw.key_line("inputs"), fix="e.g. inputs: {depth: gbuffer.depth}")
        inputs, input_lines = {}, {}
        for port, ref in inputs_raw.items():
            pline = inputs_raw.key_line(port) if isinstance(inputs_raw, LDict) else line
            if port not in cls.inputs:
                raise GraphError(f"node {name!r}: stage {stage} has no input port {port!r}",
                                 file=file, line=pline,
                                 fix=did_you_mean(port, cls.inputs) or
                                 f"input ports: {', '.join(cls.inputs) or 'none'}")
            inputs[port] = _ref(ref, file, pline, f"node {name!r} input {port!r}")
            input_lines[port] = pline
        for port, p in cls.inputs.items():
            if not p.optional and port not in inputs:
                raise GraphError(f"node {name!r}: required input {port!r} of {stage} is not "
                                 "connected", file=file, line=line,
                                 fix=f"add inputs: {{{port}: NODE.PORT}}")
        params = raw.get("params") or {}
        if not isinstance(params, dict):
            raise GraphError(f"node {name!r}: params must be a mapping", file=file,
                             line=raw.key_line("params"), fix="e.g. params: {samples: 32}")
        param_lines = {k: params.key_line(k) for k in params} if isinstance(params, LDict) else {}
        nodes[name] = NodeSpec(name, stage, inputs, dict(params), line, input_lines, param_lines)
    # edges: producers exist, ports exist, kinds match
    for name, spec in nodes.items():
        for port, (src, src_port) in spec.inputs.items():
            pline = spec.input_lines.get(port)
            if src not in nodes:
                raise GraphError(f"node {name!r} input {port!r}: no node {src!r}", file=file,
                                 line=pline, fix=did_you_mean(src, nodes) or
                                 f"nodes: {', '.join(nodes)}")
            outs = nodes[src].stage_cls.outputs
            if src_port not in outs:
                raise GraphError(f"node {name!r} input {port!r}: node {src!r} "
                                 f"({nodes[src].stage}) has no output {src_port!r}", file=file,
                                 line=pline, fix=did_you_mean(src_port, outs) or
                                 f"outputs of {src}: {', '.join(outs)}")
            want, have = spec.stage_cls.inputs[port].kind, outs[src_port].kind
            if want != have:
                raise GraphError(f"node {name!r} input {port!r} takes a {want} image but "
                                 f"{src}.{src_port} is {have}", file=file, line=pline,
                                 fix="connect a port of the same kind")
    outputs_raw = data.get("outputs") or {}
    if not isinstance(outputs_raw, dict) or not outputs_raw:
        raise GraphError("the graph declares no outputs", file=file,
                         line=data.key_line("outputs") if "outputs" in data else data.line,
                         fix="add outputs: {ao: NODE.PORT, ...}")
    outputs, output_lines = {}, {}
    for oname, ref in outputs_raw.items():
        oline = outputs_raw.key_line(oname) if isinstance(outputs_raw, LDict) else None
        node, port = _ref(ref, file, oline, f"output {oname!r}")
        if node not in nodes:
            raise GraphError(f"output {oname!r}: no node {node!r}", file=file, line=oline,
                             fix=did_you_mean(node, nodes) or f"nodes: {', '.join(nodes)}")
        if port not in nodes[node].stage_cls.outputs:
            raise GraphError(f"output {oname!r}: node {node!r} has no output {port!r}",
                             file=file, line=oline,
                             fix=did_you_mean(port, nodes[node].stage_cls.outputs) or
                             f"outputs of {node}: {', '.join(nodes[node].stage_cls.outputs)}")
        outputs[str(oname)] = (node, port)
        output_lines[str(oname)] = oline
    tune, tune_lines = _parse_tune(data, nodes, file)
    spec = GraphSpec(str(data.get("name") or Path(file).stem), str(data.get("description") or ""),
                     file, nodes, outputs, output_lines, tune, tune_lines)
    cycle = _find_cycle(nodes)
    if cycle:
        raise GraphError(f"the graph has a cycle: {' → '.join(cycle)}", file=file,
                         line=nodes[cycle[0]].line,
                         fix="a node cannot depend on its own output; remove one edge")
    roots = [n for n in nodes if nodes[n].stage_cls.family() == "gbuffer"]
    if not roots:
        raise GraphError("the graph has no G-buffer node", file=file, line=data.key_line("nodes"),
                         fix="add gbuffer: {stage: gbuffer.embree}")
    spec.validated_params()   # parameters checked up front too
    return spec
