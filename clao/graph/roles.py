"""Which node of a graph plays which part for the evidence: the G-buffer node, and the node
and parameter whose AO radius defines what the graph's `ao` output estimates (found from the
parameter roles the stages declare, never from a stage's name)."""
from __future__ import annotations

from ..core.params import ROLE_AO_RADIUS, params_with_role
from ..errors import GraphError


def gbuffer_node(graph) -> str:
    """The graph's G-buffer node (SPEC: named `gbuffer`; else its one `gbuffer` family node)."""
    if "gbuffer" in graph.nodes:
        return "gbuffer"
    roots = [n for n, s in graph.nodes.items() if s.stage_cls.family() == "gbuffer"]
    return roots[0]


def ao_node(graph, output: str = "ao") -> str:
    """The node whose AO radius defines what `output` estimates: the nearest node upstream
    of `output` (itself included) that declares a parameter of role `ao_radius`."""
    if output not in graph.outputs:
        raise GraphError(f"graph {graph.name!r} has no output {output!r} to compare with the "
                         "reference", file=graph.file,
                         fix=f"give the graph an output named {output!r} (its AO)")
    start = graph.outputs[output][0]
    frontier, seen = [start], set()
    while frontier:                       # breadth first: the nearest declaring node wins
        nxt = []
        for node in frontier:
            if node in seen:
                continue
            seen.add(node)
            spec = graph.nodes[node]
            if params_with_role(spec.stage_cls.Params, ROLE_AO_RADIUS):
                return node
            nxt.extend(src for src, _ in spec.inputs.values())
        frontier = nxt
    raise GraphError(f"graph {graph.name!r}: nothing upstream of output {output!r} declares "
                     "an AO radius (a parameter of role ao_radius)", file=graph.file,
                     fix="declare the AO stage's radius with param(..., role='ao_radius')")


def ao_radius(graph, params: dict) -> tuple[str, str, float]:
    """(node, parameter, value) of the technique's AO radius under validated `params`."""
    node = ao_node(graph)
    name = params_with_role(graph.nodes[node].stage_cls.Params, ROLE_AO_RADIUS)[0]
    return node, name, float(getattr(params[node], name))


def falloff_definition(graph, params: dict) -> float | None:
    """The falloff range the technique's AO node defines its AO by: its `falloff_range`
    where it has GTAO's pair of parameters (a boolean `falloff`, a number `falloff_range`)
    and the falloff is on; None (the hard cut) otherwise."""
    node = ao_node(graph)
    p = params[node]
    on = getattr(p, "falloff", None)
    rng = getattr(p, "falloff_range", None)
    if isinstance(on, bool) and on and isinstance(rng, (int, float)) \
            and not isinstance(rng, bool):
        return float(rng)
    return None
