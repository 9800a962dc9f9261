"""`GraphSpec` + requested outputs + scene effects → `Plan`: what runs, in which order,
and when each intermediate buffer can be released.

Culling is by reference, as in a frame graph: only ancestors of the requested outputs run;
then the scene's effects switch families off (`ao: false` culls `ao` nodes, `shading: false`
culls `shade` nodes), and a node whose required input comes from a culled node is culled
with it (the AO blurs). An optional input from a culled node is simply left unconnected
(shading then uses AO = 1).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import networkx as nx

from .spec import GraphSpec

EFFECT_FAMILIES = {"ao": "ao", "shading": "shade"}


@dataclass
class Step:
    node: str
    stage: str
    inputs: dict[str, tuple[str, str]]     # port → (node, port), culled producers removed
    release_after: list[tuple[str, str]] = field(default_factory=list)


@dataclass
class Plan:
    graph: GraphSpec
    steps: list[Step]
    culled: dict[str, str]                   # node → reason
    outputs: dict[str, tuple[str, str]]      # requested outputs that will be produced
    dropped_outputs: dict[str, str]          # requested outputs not produced → reason

    def peak_image_bytes(self, width: int, height: int) -> tuple[int, int]:
        """(peak bytes of images alive at once, largest single image) for a W x H run,
        from the plan's lifetimes; stages' small tables and scratch buffers are extra."""
        live: dict[tuple[str, str], int] = {}
        peak = largest = 0
        for step in self.steps:
            for port, p in self.graph.nodes[step.node].stage_cls.outputs.items():
                nbytes = p.nbytes(width, height)        # a MIP chain counts all its levels
                live[(step.node, port)] = nbytes
                largest = max(largest, nbytes)
            peak = max(peak, sum(live.values()))
            for ref in step.release_after:
                live.pop(ref, None)
        return peak, largest

    @property
    def order(self) -> list[str]:
        return [s.node for s in self.steps]

    def to_dot(self) -> str:
        lines = [f'digraph "{self.graph.name}" {{', "  rankdir=LR;",
                 '  node [shape=box, fontname="Helvetica"];']
        running = set(self.order)
        for name, spec in self.graph.nodes.items():
            label = f"{name}\\n{spec.stage}"
            if name in running:
                lines.append(f'  "{name}" [label="{label}"];')
            else:
                why = self.culled.get(name, "culled").replace('"', "'")
                lines.append(f'  "{name}" [label="{label}\\n(culled: {why})", style=dashed, '
                             'color=gray, fontcolor=gray];')
        for name, spec in self.graph.nodes.items():
            for port, (src, sport) in spec.inputs.items():
                style = "" if name in running and src in running else ", style=dashed, color=gray"
                lines.append(f'  "{src}" -> "{name}" [label="{sport}→{port}"{style}];')
        for oname, (node, port) in self.graph.outputs.items():
            shown = oname in self.outputs
            lines.append(f'  "out:{oname}" [shape=ellipse, label="{oname}"'
                         f'{"" if shown else ", style=dashed, color=gray"}];')
            lines.append(f'  "{node}" -> "out:{oname}" [label="{port}"];')
        lines.append("}")
        return "\n".join(lines) + "\n"

    def describe(self) -> str:
        out = [f"graph {self.graph.name}: {self.graph.description}".rstrip(": ")]
        out.append("runs, in order:")
        for i, s in enumerate(self.steps, 1):
            ins = ", ".join(f"{p}←{n}.{q}" for p, (n, q) in s.inputs.items()) or "-"
            rel = ", ".join(f"{n}.{q}" for n, q in s.release_after)
            out.append(f"  {i}. {s.node} [{s.stage}] inputs: {ins}"
                       + (f"; then releases {rel}" if rel else ""))
        if self.culled:
            out.append("culled:")
            for n, why in self.culled.items():
                out.append(f"  - {n} [{self.graph.nodes[n].stage}]: {why}")
        out.append("outputs: " + ", ".join(f"{k} ← {n}.{p}" for k, (n, p) in self.outputs.items()))
        for k, why in self.dropped_outputs.items():
            out.append(f"  not written: {k} ({why})")
        return "\n".join(out)


def _root_reason(node: str, culled: dict[str, str], graph: GraphSpec) -> str:
    """Why `node` is culled, followed back through culled producers to the first cause."""
    first = culled[node]
    while culled[node].startswith("its input"):     # the graph is acyclic: this ends
        sources = [src for src, _ in graph.nodes[node].inputs.values() if src in culled]
        if not sources:
            break
        node = sources[0]
    return first if culled[node] == first else f"{first}; at the root, {node!r}: {culled[node]}"


def make_plan(graph: GraphSpec, outputs: list[str] | None = None,
              effects: dict | None = None) -> Plan:
    effects = {"ao": True, "shading": True, **(effects or {})}
    requested = {name: graph.resolve_output(name) for name in (outputs or list(graph.outputs))}
    g = graph.digraph()
    needed: set[str] = set()
    for node, _ in requested.values():
        needed |= nx.ancestors(g, node) | {node}
    culled: dict[str, str] = {}
    for name in graph.nodes:
        if name not in needed:
            culled[name] = "no requested output needs it"
    order = list(nx.lexicographical_topological_sort(
        g, key=lambda n: list(graph.nodes).index(n)))
    off_families = {fam: eff for eff, fam in EFFECT_FAMILIES.items() if not effects.get(eff, True)}
    steps: list[Step] = []
    for name in order:
        if name in culled:
            continue
        spec = graph.nodes[name]
        cls = spec.stage_cls
        fam = cls.family()
        if fam in off_families:
            culled[name] = f"the scene turns its effect off (effects.{off_families[fam]}: false)"
            continue
        inputs = {}
        for port, (src, sport) in spec.inputs.items():
            if src in culled:
                if cls.inputs[port].optional:
                    continue
                culled[name] = (f"its input {port!r} comes from culled node {src!r} "
                                f"({culled[src]})" if not culled[src].startswith("its input")
                                else f"its input {port!r} comes from culled node {src!r}")
                break
            inputs[port] = (src, sport)
        else:
            steps.append(Step(name, spec.stage, inputs))
    running = {s.node for s in steps}
    produced = {k: v for k, v in requested.items() if v[0] in running}
    dropped = {k: f"node {v[0]!r} is culled: {_root_reason(v[0], culled, graph)}"
               for k, v in requested.items() if v[0] not in running}
    # a node whose only readers were culled by an effect is no longer needed either
    still_needed: set[str] = {node for node, _ in produced.values()}
    for s in reversed(steps):
        if s.node in still_needed:
            still_needed |= {src for src, _ in s.inputs.values()}
    for s in steps:
        if s.node not in still_needed:
            culled[s.node] = "no requested output needs it (its readers are culled)"
    steps = [s for s in steps if s.node in still_needed]
    # lifetimes: release every intermediate after its last reader, keep requested outputs
    keep = set(produced.values())
    last_use: dict[tuple[str, str], int] = {}
    for i, s in enumerate(steps):
        for ref in s.inputs.values():
            last_use[ref] = i
        for port in graph.nodes[s.node].stage_cls.outputs:
            last_use.setdefault((s.node, port), i)   # unread outputs go right away
    for ref, i in last_use.items():
        if ref not in keep:
            steps[i].release_after.append(ref)
    culled_ordered = {n: culled[n] for n in graph.nodes if n in culled}
    return Plan(graph, steps, culled_ordered, produced, dropped)
