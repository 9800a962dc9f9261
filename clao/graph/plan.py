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
from pathlib import Path

import networkx as nx

from .spec import GraphSpec, check_needed_inputs

EFFECT_FAMILIES = {"ao": "ao", "shading": "shade"}


@dataclass
class Step:
    node: str
    stage: str
    inputs: dict[str, tuple[str, str]]     # port → (node, port), culled producers removed
    release_after: list[tuple[str, str]] = field(default_factory=list)


@dataclass(frozen=True)
class ParamSource:
    """Where a node's parameters were written: the graph file and the node's YAML lines,
    and which of them a `--set` gave instead (relative paths in those start from the
    working folder; in the file's, from the file's folder)."""
    file: str
    node: str
    line: int | None = None
    param_lines: dict = field(default_factory=dict)
    from_set: frozenset = frozenset()
    base_dir: Path = Path(".")

    def where(self, param: str) -> tuple[str, int | None, Path]:
        """(file or `--set NODE.PARAM`, line, folder that a relative path starts from)."""
        if param in self.from_set:
            return f"--set {self.node}.{param}", None, Path(".")
        return self.file, self.param_lines.get(param, self.line), self.base_dir


# The scene's triangles as the tracers hold them: world-space vertices, corner normals,
# Embree's copy and a BVH (nodes and reordered triangles), rounded up.
BYTES_PER_TRIANGLE = 256


@dataclass(frozen=True)
class MemoryNeed:
    device: int      # device buffers at the peak
    largest: int     # the largest single device buffer
    host: int        # host arrays while the graph runs, beyond the device's own
    host_after: int = 0  # host arrays while the outputs are encoded and written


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
            for port, p in self._counted_outputs(step):
                nbytes = p.nbytes(width, height)        # a MIP chain counts all its levels
                live[(step.node, port)] = nbytes
                largest = max(largest, nbytes)
            peak = max(peak, sum(live.values()))
            for ref in step.release_after:
                live.pop(ref, None)
        return peak, largest

    def _counted_outputs(self, step):
        """The output ports of `step` that can hold an image in this plan: every required
        one, and an optional one (a second depth layer, bent normals) only where a later
        step reads it or it is a requested output; others are not made unless their
        parameters ask, and nothing would keep them."""
        used = {ref for s in self.steps for ref in s.inputs.values()} | set(
            self.outputs.values())
        return [(port, p) for port, p in self.graph.nodes[step.node].stage_cls.outputs.items()
                if not p.optional or (step.node, port) in used]

    def memory_needed(self, params: dict, width: int, height: int,
                      triangles: int = 0) -> "MemoryNeed":
        """Device and host bytes a W x H run of this plan needs at its peak: the images
        alive at once (from the lifetimes), each stage's declared scratch, the host copies
        (host stages' outputs, the downloads of the requested outputs and their PNG
        encoding) and the scene's triangles with their acceleration structures."""
        pixels = width * height
        image_peak, largest = self.peak_image_bytes(width, height)
        scratch = host_work = host_outputs = 0
        for step in self.steps:
            cls = self.graph.nodes[step.node].stage_cls
            p = params[step.node]
            scratch = max(scratch, cls.scratch_bytes(p, width, height))
            host_work = max(host_work, cls.host_bytes(p, width, height))
            if cls.on_host:
                host_outputs += sum(4 * pixels * port.channels
                                    for _, port in self._counted_outputs(step))
        downloads = sum(4 * pixels * self.graph.nodes[n].stage_cls.outputs[p].channels
                        for n, p in self.outputs.values())
        # PNG encoding (after the device buffers are released): one output at a time in
        # float32 with up to five temporaries of its size, and the 8-bit pixels of every
        # output, kept until all are written
        widest = max((self.graph.nodes[n].stage_cls.outputs[p].channels
                      for n, p in self.outputs.values()), default=0)
        encoding = 5 * 4 * pixels * widest + downloads // 4
        scene_bytes = triangles * BYTES_PER_TRIANGLE if any(
            self.graph.nodes[s.node].stage_cls.needs_scene for s in self.steps) else 0
        return MemoryNeed(device=image_peak + scratch + scene_bytes, largest=largest,
                          host=host_outputs + host_work + downloads + scene_bytes,
                          host_after=downloads + encoding)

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


def prepare_params(plan: Plan, params: dict, overrides: dict | None = None) -> dict:
    """Each running node's parameters after its stage's `prepare` (files checked, paths
    made relative to the file that names them: the graph file, or the working folder for
    a `--set`), before any device is chosen."""
    graph = plan.graph
    graph_dir = Path(graph.file).parent if graph.file and not graph.file.startswith("<") \
        else Path(".")
    out = dict(params)
    for step in plan.steps:
        spec = graph.nodes[step.node]
        # an optional input whose producer is culled is dropped: unless a parameter needs it
        check_needed_inputs(graph, step.node, params[step.node], step.inputs, overrides,
                            plan.culled)
        from_set = frozenset(k.split(".", 1)[1] for k in (overrides or {})
                             if k.split(".", 1)[0] == step.node)
        source = ParamSource(graph.file, step.node, spec.line, dict(spec.param_lines),
                             from_set, graph_dir)
        out[step.node] = spec.stage_cls.prepare(params[step.node], source)
    return out
