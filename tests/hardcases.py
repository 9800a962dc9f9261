"""The hard-case scene suite: procedural scenes that break AO kernels in known ways.

Each case is a scene dict (the scene YAML's shape, for `clao.scene.scene_from_dict`), an
image size, and the length scale `L` of the scene, so AO parameters can be scaled with it.
Mesh-file cases (degenerate triangles, inconsistent winding) write their OBJ into `tmp`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml


def _cam(pos, look, fov=60.0, near=0.05, far=1000.0, up=(0, 1, 0)):
    return {"position": list(pos), "look_at": list(look), "up": list(up), "fov_y": fov,
            "near": near, "far": far}


def _floor_with_sphere(L=1.0, offset=(0.0, 0.0, 0.0)):
    ox, oy, oz = offset
    return [
        {"primitive": "plane", "size": [40 * L, 40 * L],
         "transform": {"translate": [ox, oy, oz]}},
        {"primitive": "sphere", "radius": 0.5 * L, "subdivisions": 2,
         "transform": {"translate": [ox, oy + 0.5 * L, oz]}},
        {"primitive": "box", "extents": [L, L, L],
         "transform": {"translate": [ox + 1.2 * L, oy + 0.5 * L, oz - 0.4 * L]}},
    ]


def grazing(angle_deg: float):
    """A plane seen with the view axis `angle_deg` below the horizon (0.01°: the centre
    pixels meet the plane at grazing incidence; 89.99°: looking straight down)."""
    a = math.radians(angle_deg)
    look = (0.0, 1.0 - 1e3 * math.sin(a), -1e3 * math.cos(a))
    up = (0, 1, 0) if angle_deg < 80 else (0, 0, -1)
    return {"camera": _cam((0.0, 1.0, 0.0), look, up=up, far=1e7),
            "objects": [{"primitive": "plane", "size": [1e6, 1e6]}]}


def inside_box():
    return {"camera": _cam((0, 0, 0), (1, 0.3, -1)),
            "objects": [{"primitive": "box", "extents": [4, 3, 5]},
                        {"primitive": "sphere", "radius": 0.4,
                         "transform": {"translate": [0.8, -1.1, -1.5]}}]}


def far_away(distance: float):
    """Geometry at `distance` units from the origin (1e5–1e6), near plane 0.01."""
    d = distance
    return {"camera": _cam((d, d * 0.5 + 3, d + 6), (d, d * 0.5, d), near=0.01, far=1e7),
            "objects": _floor_with_sphere(1.0, offset=(d, d * 0.5, d))}


def scaled(L: float):
    """The floor-and-sphere scene at length scale L (1e-4 … 1e4)."""
    return {"camera": _cam((2 * L, 2 * L, 3 * L), (0, 0.3 * L, 0), near=0.01 * L, far=1e3 * L),
            "objects": _floor_with_sphere(L)}


def thin_sheets_and_needles():
    return {"camera": _cam((0, 1.5, 3), (0, 0.5, 0)),
            "objects": [{"primitive": "plane", "size": [20, 20]},
                        {"primitive": "box", "extents": [2.0, 1.0, 1e-4],
                         "transform": {"translate": [-0.5, 0.5, 0]}},
                        {"primitive": "cylinder", "radius": 1e-3, "height": 2.0, "sections": 6,
                         "transform": {"translate": [0.7, 1.0, 0.3]}},
                        {"primitive": "cylinder", "radius": 2e-3, "height": 3.0, "sections": 5,
                         "transform": {"rotate": [80, 0, 30], "translate": [0.2, 0.3, 0.5]}}]}


def silhouettes():
    """Objects against the background, no floor: every edge is a depth jump to +inf."""
    return {"camera": _cam((0, 0, 4), (0, 0, 0)),
            "objects": [{"primitive": "sphere", "radius": 1.0, "subdivisions": 3},
                        {"primitive": "box", "extents": [0.3, 2.5, 0.3],
                         "transform": {"translate": [1.3, 0, 0.5]}}]}


def depth_jump():
    """A near plate in front of a wall 1000× farther: depth discontinuities of 1000×."""
    return {"camera": _cam((0, 0, 0), (0, 0, -1), near=0.01, far=1e5),
            "objects": [{"primitive": "box", "extents": [0.5, 0.5, 0.1],
                         "transform": {"translate": [0.2, 0, -1]}},
                        {"primitive": "plane", "size": [5000, 5000],
                         "transform": {"rotate": [90, 0, 0], "translate": [0, 0, -1000]}}]}


def degenerate_mesh(tmp: Path):
    """Coplanar overlapping, zero-area and duplicated triangles, inconsistent winding."""
    v = [(-2, 0, -2), (2, 0, -2), (2, 0, 2), (-2, 0, 2),          # floor quad
         (-2, 0, -2), (2, 0, -2), (2, 0, 2),                      # duplicated vertices
         (0, 0, 0), (1, 0, 0), (2, 0, 0),                         # collinear: zero area
         (0.5, 0, 0.5), (0.5, 0, 0.5), (0.5, 0, 0.5),             # a point triangle
         (-1, 0, -1), (-1, 1, -1), (-1, 1, 1), (-1, 0, 1)]        # a wall quad
    f = [(1, 2, 3), (1, 3, 4),            # floor
         (5, 6, 7),                        # coplanar duplicate of the first triangle
         (3, 2, 1),                        # the same triangle, opposite winding
         (8, 9, 10), (11, 12, 13),         # zero-area triangles
         (14, 15, 16), (14, 17, 16)]       # wall with inconsistent winding
    path = tmp / "degenerate.obj"
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v)
                    + "".join(f"f {a} {b} {c}\n" for a, b, c in f))
    return {"camera": _cam((2.5, 2, 3), (-0.5, 0.3, 0)),
            "objects": [{"mesh": str(path), "normals": "face"}]}


CASES = {
    # name: (builder, (width, height), length scale)
    "grazing_0.01deg": (lambda tmp: grazing(0.01), (48, 24), 1.0),
    "grazing_89.99deg": (lambda tmp: grazing(89.99), (24, 24), 1.0),
    "inside_box": (lambda tmp: inside_box(), (40, 30), 1.0),
    "far_1e5": (lambda tmp: far_away(1e5), (40, 24), 1.0),
    "far_1e6": (lambda tmp: far_away(1e6), (40, 24), 1.0),
    "tiny_1e-4": (lambda tmp: scaled(1e-4), (40, 24), 1e-4),
    "huge_1e4": (lambda tmp: scaled(1e4), (40, 24), 1e4),
    "thin_sheets_needles": (lambda tmp: thin_sheets_and_needles(), (48, 32), 1.0),
    "silhouettes": (lambda tmp: silhouettes(), (40, 30), 1.0),
    "depth_jump_1000x": (lambda tmp: depth_jump(), (40, 30), 1.0),
    "degenerate_mesh": (degenerate_mesh, (40, 30), 1.0),
    "size_1x1": (lambda tmp: scaled(1.0), (1, 1), 1.0),
    "size_1xN": (lambda tmp: scaled(1.0), (1, 37), 1.0),
    "size_Nx1": (lambda tmp: scaled(1.0), (37, 1), 1.0),
    "size_997x13": (lambda tmp: scaled(1.0), (997, 13), 1.0),
}


def build(name: str, tmp: Path):
    """(Scene, length scale) for a named case."""
    from clao.scene import scene_from_dict
    builder, (w, h), L = CASES[name]
    data = builder(tmp)
    data["image"] = {"width": w, "height": h}
    return scene_from_dict(data, base=tmp), L


# ---- the AO graph every case renders -------------------------------------------------
# Built from the registry, not from a list: every packaged graph (graphs/*.yaml) that has an
# `ao.*` node brings its AO node and its denoiser (its `ao` and `filter` nodes) with the
# packaged parameters, so a new technique is in the suite as soon as its graph is packaged.
# The two independent ray-traced references are the suite's own ground truth: they are named
# here, with fewer samples than the packaged `rtao` graph, which they replace.
REFERENCES = {"rtao": "ao.rtao", "rtao_embree": "ao.rtao_embree"}
REFERENCE_SAMPLES = 32
GBUFFER_PORTS = ("position", "normal", "depth")


@dataclass(frozen=True)
class Technique:
    graph: str                     # the packaged graph it comes from
    node: str                      # its AO node in the hard-case graph
    stage: type                    # the stage class (its tolerances: Stage docstring)
    outputs: tuple[str, ...]       # hard-case graph outputs holding its AO: raw, denoised


def _renamed(graph: str, node: str) -> str:
    return node if node == graph else f"{graph}_{node}"


def is_sequence_graph(spec) -> bool:
    """A graph with a node that keeps state across frames (`filter.temporal`): its AO is
    made to be accumulated over frames (GTAO at 1 slice, SSAO at 8 samples a frame), so a
    single frame is not what it ships; its techniques are in the suite through their own
    graphs (`gtao`, `ssao`), and tests/test_temporal.py checks the accumulation."""
    return any(s.stage_cls.state for s in spec.nodes.values())


# `CLAO_HARDCASE_GRAPHS=a.yaml:b.yaml` (os.pathsep-separated graph files or packaged names):
# the suite's techniques come from these graphs instead of the packaged ones, so a plugin's
# technique runs through the same suite, unchanged (tests/test_toy_technique.py does so).
GRAPHS_ENV = "CLAO_HARDCASE_GRAPHS"


def graph_sources() -> list[str]:
    """The graphs the techniques come from: $CLAO_HARDCASE_GRAPHS's, else every packaged one."""
    import os
    from clao.resources import packaged_names
    given = [g for g in os.environ.get(GRAPHS_ENV, "").split(os.pathsep) if g.strip()]
    return given or packaged_names("graphs")


def _technique_graphs():
    """[(graph name, GraphSpec)] of every graph of `graph_sources()` with a non-reference AO
    node."""
    from clao.graph.spec import load_graph
    found = []
    for source in graph_sources():
        spec = load_graph(source)
        name = spec.name
        if is_sequence_graph(spec):
            continue
        ao = [n for n, s in spec.nodes.items() if s.stage.startswith("ao.")]
        if ao and not all(spec.nodes[n].stage in REFERENCES.values() for n in ao):
            found.append((name, spec))
    return found


def _compose(gbuffer: dict, references: bool):
    """(graph dict, [Technique]) for the hard-case graph."""
    from clao.stages import get_stage
    nodes = {"gbuffer": gbuffer}
    outputs = {}
    techniques = []
    for gname, spec in _technique_graphs():
        for n, s in spec.nodes.items():
            # the AO and filter nodes, and the G-buffer nodes other than the root (a
            # half-resolution graph's gbuffer.downsample)
            if s.stage.split(".")[0] not in ("ao", "filter") and \
                    not (s.stage.startswith("gbuffer.") and n != "gbuffer"):
                continue
            nodes[_renamed(gname, n)] = {
                "stage": s.stage, "params": dict(s.params),
                "inputs": {port: f"{src if src == 'gbuffer' else _renamed(gname, src)}.{p}"
                           for port, (src, p) in s.inputs.items()}}
        denoised = spec.outputs.get("ao")
        for n, s in spec.nodes.items():
            if not s.stage.startswith("ao."):
                continue
            node = _renamed(gname, n)
            # an AO node fed by a non-root G-buffer node (gbuffer.downsample) runs at another
            # size: the suite checks its graph's full-size `ao` (upsampled) only
            resized = any(src != "gbuffer" and spec.nodes[src].stage.startswith("gbuffer.")
                          for src, _ in s.inputs.values())
            names = []
            if not resized:
                outputs[node] = f"{node}.ao"
                names = [node]
            if denoised is not None and denoised[0] != n:
                outputs[f"{gname}_denoised"] = f"{_renamed(gname, denoised[0])}.{denoised[1]}"
                names.append(f"{gname}_denoised")
            techniques.append(Technique(gname, node, get_stage(s.stage), tuple(names)))
    if references:
        for node, stage in REFERENCES.items():
            nodes[node] = {"stage": stage, "params": {"samples": REFERENCE_SAMPLES},
                           "inputs": {p: f"gbuffer.{p}" for p in GBUFFER_PORTS}}
            outputs[node] = f"{node}.ao"
    for port in ("mask", "depth", "position", "normal"):
        outputs[port] = f"gbuffer.{port}"
    return {"name": "hard_cases", "nodes": nodes, "outputs": outputs}, techniques


def ao_graph_text(gbuffer: dict | None = None, references: bool = True) -> str:
    """The hard-case graph as YAML: G-buffer (Embree unless given), every technique with
    its packaged denoiser, and (unless `references=False`) the two RT references."""
    data, _ = _compose(gbuffer or {"stage": "gbuffer.embree"}, references)
    return yaml.safe_dump(data, sort_keys=False)


def techniques() -> list[Technique]:
    """Every technique of the hard-case graph (found from the packaged graphs)."""
    return _compose({"stage": "gbuffer.embree"}, True)[1]


AO_GRAPH = ao_graph_text()
TECHNIQUES = techniques()
AO_OUTPUTS = tuple(o for t in TECHNIQUES for o in t.outputs) + tuple(REFERENCES)


def length_overrides(L: float, graph=None) -> dict:
    """Every world-space length parameter of the hard-case graph (the `length` and
    `ao_radius` roles its stages declare), at its graph value scaled by L."""
    from clao.graph.spec import graph_from_text
    from clao.core.params import ROLE_LENGTH, params_with_role
    graph = graph or graph_from_text(AO_GRAPH, "hard_cases.yaml")
    out = {}
    for node, params in graph.validated_params().items():
        for name in params_with_role(type(params), ROLE_LENGTH):
            value = getattr(params, name)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                out[f"{node}.{name}"] = value * L
    return out


def view_rows(scene) -> np.ndarray:
    return np.linalg.inv(scene.camera.view_matrix)
