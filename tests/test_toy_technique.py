"""Adding a technique needs no list edited anywhere: a toy AO technique, written as a plugin
in a temporary package (its stage, its own `.cl` kernel as package data, its float64 twin,
its graph), exposed through the `clao.stages` entry-point group by a hand-written
`*.dist-info` on the PYTHONPATH of subprocesses, is seen by `clao validate`, `clao graph
show`, `clao render --graph`, `clao sweep`, `clao render --help` and the hard-case suite
(`tests/hardcases.py`, through `CLAO_HARDCASE_GRAPHS`), with no other edit to clao.

Also here, the two checks that keep lists from coming back: the contract's fixed names
(../shared/SPEC.md: the stage names and required graphs) each exist or are listed in
docs/README.md's "Not yet implemented", and no test module imports another (shared helpers
live in conftest.py and helpers.py).

Small images throughout (48x32; the hard cases at their own sizes, on one device)."""
from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from helpers import pythonpath

ROOT = Path(__file__).resolve().parent.parent
TESTS = ROOT / "tests"
SIZE = "48x32"
TOY_STAGE = "ao.toy_pairs"

# ---- the plugin's files ------------------------------------------------------------------
TOY_INIT = '''\
"""A toy clao plugin for tests: `ao.toy_pairs`. Importing the package registers it."""
from pathlib import Path

from .stage import ToyPairs, ToyParams  # noqa: F401  (registers)

GRAPH = Path(__file__).resolve().parent / "graphs" / "toy.yaml"
'''

TOY_STAGE_PY = '''\
"""`ao.toy_pairs`: depth-only obscurance from pairs of opposite neighbours. For each of four
directions o at `step` pixels, a pair p + o, p - o on p's surface (both depths within
`radius` of p's) occludes p by how far p lies behind their mean, d - (d_a + d_b) / 2 (beyond
a float32 allowance of TOY_REL_EPS d); AO = clamp01(1 - strength sum / (pairs radius)). A
plane's screen-space depth is convex, so an open plane is exactly 1. Kernel: toy.cl beside
this file (package data); twin: `toy_reference`."""
from __future__ import annotations

import numpy as np

from clao.stages import Image, Port, RunContext, Stage, StageParams, register
from clao.stages import ROLE_AO_RADIUS, param

TOY_REL_EPS = 1e-5
DIRECTIONS = ((1, 0), (0, 1), (1, 1), (1, -1))


class ToyParams(StageParams):
    radius: float = param(0.5, role=ROLE_AO_RADIUS, gt=0, allow_inf_nan=False,
                          description="depth range of occluders, world units")
    strength: float = param(1.0, tune=(0.25, 4.0), log=True, gt=0, allow_inf_nan=False,
                            description="darkening per radius of mean depth offset")
    step: int = param(2, tune=(1, 4), ge=1, le=16, description="pair offset, pixels")


@register
class ToyPairs(Stage):
    name = "ao.toy_pairs"
    doc = "toy depth-only obscurance from opposite neighbour pairs (tests only)"
    kernel_package = "clao_toy_ao"
    inputs = {"depth": Port("scalar", doc="-z of position; +inf at background")}
    outputs = {"ao": Port("scalar", doc="accessibility in [0, 1]; 1 at background")}
    Params = ToyParams

    def run(self, ctx: RunContext, inputs: dict[str, Image], params: ToyParams):
        depth = inputs["depth"]
        height, width = depth.shape[:2]
        out = ctx.alloc((height, width))
        kern = ctx.device.kernel("toy.cl", "toy_pairs", {"TOY_REL_EPS": TOY_REL_EPS})
        ctx.launch_image(kern, width, height, depth.device_buffer(ctx), out.buf,
                         np.int32(width), np.int32(height), np.int32(params.step),
                         np.float32(params.radius), np.float32(params.strength))
        return {"ao": out}


def toy_reference(depth, radius, strength, step):
    """The float64 twin of toy.cl."""
    d = np.asarray(depth, np.float64)
    h, w = d.shape
    fg = np.isfinite(d) & (d > 0)
    occ = np.zeros((h, w))
    pairs = np.zeros((h, w))
    padded = np.pad(d, step, constant_values=np.nan)
    for dx, dy in DIRECTIONS:
        ox, oy = dx * step, dy * step
        a = padded[step + oy:step + oy + h, step + ox:step + ox + w]
        b = padded[step - oy:step - oy + h, step - ox:step - ox + w]
        with np.errstate(invalid="ignore"):
            keep = (np.abs(a - d) <= radius) & (np.abs(b - d) <= radius) & (a > 0) & (b > 0)
            gap = np.where(keep, np.maximum(d - 0.5 * (a + b) - TOY_REL_EPS * d, 0.0), 0.0)
        occ += gap
        pairs += keep
    with np.errstate(invalid="ignore", divide="ignore"):
        ao = np.where(pairs > 0, np.clip(1 - strength * occ / (pairs * radius), 0, 1), 1.0)
    return np.where(fg, ao, 1.0)
'''

TOY_CL = '''\
/* toy.cl — `ao.toy_pairs` (a test plugin's kernel): depth-only obscurance from pairs of
 * opposite neighbours p + o, p - o at `step` pixels in four directions; a pair counts where
 * both depths lie within `radius` of p's, and occludes by max(0, d - (d_a + d_b)/2 -
 * TOY_REL_EPS d). AO = clamp01(1 - strength sum / (pairs radius)); 1 at background.
 * Work-group: any 2-D shape; one work-item per pixel, bounds-checked.
 * Layout: depth and ao float[H*W], row-major, +INFINITY at background.
 * common.h (is_background, clamp01) comes from clao's kernels/. */
#include "common.h"

__kernel void toy_pairs(__global const float* depth, __global float* ao, int width,
                        int height, int step, float radius, float strength)
{
    const int x = get_global_id(0);
    const int y = get_global_id(1);
    if (x >= width || y >= height) return;
    const int idx = y * width + x;
    const float d = depth[idx];
    if (is_background(d)) { ao[idx] = 1.0f; return; }
    const int dxs[4] = {1, 0, 1, 1};
    const int dys[4] = {0, 1, 1, -1};
    float occ = 0.0f;
    int pairs = 0;
    for (int k = 0; k < 4; ++k) {
        const int ox = dxs[k] * step, oy = dys[k] * step;
        const int xa = x + ox, ya = y + oy, xb = x - ox, yb = y - oy;
        if (xa < 0 || xa >= width || ya < 0 || ya >= height ||
            xb < 0 || xb >= width || yb < 0 || yb >= height) continue;
        const float da = depth[ya * width + xa], db = depth[yb * width + xb];
        const int keep = fabs(da - d) <= radius && fabs(db - d) <= radius
                         && da > 0.0f && db > 0.0f;
        if (keep) {
            occ += fmax(d - 0.5f * (da + db) - TOY_REL_EPS * d, 0.0f);
            pairs += 1;
        }
    }
    ao[idx] = pairs > 0 ? clamp01(1.0f - strength * occ / ((float)pairs * radius)) : 1.0f;
}
'''

TOY_GRAPH = '''\
# The toy plugin's technique in a full pipeline: Embree G-buffer -> toy AO -> Blinn-Phong.
name: toy
description: toy pair obscurance (tests only), Blinn-Phong
nodes:
  gbuffer: {stage: gbuffer.embree}
  toy:
    stage: ao.toy_pairs
    inputs: {depth: gbuffer.depth}
    params: {radius: 0.5, strength: 1.0, step: 2}
  shade:
    stage: shade.blinn_phong
    inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
             mask: gbuffer.mask, ao: toy.ao}
outputs:
  ao: toy.ao
  image: shade.color
'''


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """(site folder holding the plugin and its dist-info, the graph's path, env for
    subprocesses). Nothing of clao is edited: the site folder is only on their
    PYTHONPATH."""
    site = tmp_path_factory.mktemp("toy_site")
    pkg = site / "clao_toy_ao"
    (pkg / "graphs").mkdir(parents=True)
    (pkg / "__init__.py").write_text(TOY_INIT)
    (pkg / "stage.py").write_text(TOY_STAGE_PY)
    (pkg / "toy.cl").write_text(TOY_CL)
    (pkg / "graphs" / "toy.yaml").write_text(TOY_GRAPH)
    dist = site / "clao_toy_ao-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: clao-toy-ao\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[clao.stages]\ntoy = clao_toy_ao\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=pythonpath(site, ROOT),
               CLAO_DEVICE=os.environ.get("CLAO_DEVICE", "cpu"),
               CLAO_CACHE=str(tmp_path_factory.mktemp("toy_cache")))
    return site, pkg / "graphs" / "toy.yaml", env


def _clao(env, *args, timeout=300):
    res = subprocess.run([sys.executable, "-m", "clao", *map(str, args)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=timeout)
    return res


def test_the_plugin_is_in_the_registry_through_its_entry_point(toy):
    _, _, env = toy
    res = subprocess.run([sys.executable, "-c", (
        "from clao.stages import stage_names, stage_owner, get_stage; import clao\n"
        f"print(clao.__file__); print({TOY_STAGE!r} in stage_names())\n"
        f"print(stage_owner({TOY_STAGE!r})); print(get_stage({TOY_STAGE!r}).kernel_dirs())")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    clao_file, listed, owner, dirs = res.stdout.splitlines()[:4]
    assert clao_file.startswith(str(ROOT / "clao"))        # this checkout's clao
    assert listed == "True" and owner.startswith("plugin 'toy'") and "clao-toy-ao" in owner
    assert "clao_toy_ao" in dirs


def test_validate_and_graph_show_see_it(toy):
    _, graph, env = toy
    res = _clao(env, "validate", graph)
    assert res.returncode == 0, res.stderr
    assert "toy.yaml" in res.stdout and "valid" in res.stdout
    res = _clao(env, "graph", "show", graph)
    assert res.returncode == 0, res.stderr
    assert f"toy [{TOY_STAGE}]" in res.stdout and "ao ← toy.ao" in res.stdout
    # and a mistake in its parameters is named like any built-in stage's
    bad = graph.parent / "bad.yaml"
    bad.write_text(graph.read_text().replace("step: 2", "stepp: 2"))
    res = _clao(env, "validate", bad)
    assert res.returncode == 2 and "stepp" in res.stderr and "step" in res.stderr


def test_render_help_lists_it(toy):
    _, _, env = toy
    res = _clao(env, "render", "--help")
    assert res.returncode == 0, res.stderr
    listing = res.stdout.split("stages (a graph node's `stage:`)", 1)[1]
    assert TOY_STAGE in listing.split("from plugins", 1)[1]
    assert "ao.ssao" in listing and "packaged graphs" in listing


def test_render_runs_it_and_its_kernel_matches_its_twin(toy, tmp_path):
    """`clao render --graph <its YAML>`: the plugin's kernel, from its own package, gives
    its twin's AO to float32 rounding (the float32 depths it read are also an output)."""
    site, graph, env = toy
    out = tmp_path / "render"
    res = _clao(env, "render", "demo", "--graph", graph, "--size", SIZE, "--out", out,
                "--output", "ao", "--output", "image", "--output", "gbuffer.depth")
    assert res.returncode == 0, res.stdout + res.stderr
    ao = np.load(out / "ao.npy")
    depth = np.load(out / "gbuffer.depth.npy")
    assert ao.shape == (32, 48) and (out / "image.png").is_file()
    report = json.loads((out / "report.json").read_text())
    assert TOY_STAGE in json.dumps(report["stages"])
    sys.path.insert(0, str(site))
    try:
        from clao_toy_ao.stage import toy_reference
    finally:
        sys.path.remove(str(site))
    ref = toy_reference(depth, 0.5, 1.0, 2)
    print(f"toy kernel vs twin: max |diff| {np.abs(ao - ref).max():.2e}, "
          f"AO min {ao.min():.3f} mean {ao.mean():.3f}")
    assert ao.min() < 0.95                         # the demo scene has creases
    np.testing.assert_allclose(ao, ref, atol=1e-4)


def test_sweep_runs_it_against_the_reference(toy, tmp_path):
    _, graph, env = toy
    out = tmp_path / "sweep"
    res = _clao(env, "sweep", "demo", "--graph", graph, "--grid", "toy.step=1,2", "--size",
                SIZE, "--runs", "1", "--reference-samples", "16", "--workers", "0",
                "--no-progress", "--out", out, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    rows = json.loads((out / "sweep.json").read_text())["rows"]
    assert {r["params"]["toy.step"] for r in rows} == {1, 2}
    for r in rows:
        assert r["ao_node"] == "toy" and r["radius"] == 0.5      # its ao_radius role
        assert 0 <= r["mae"] <= r["rmse"] < 1 and r["time_ms"] > 0


def test_the_hard_case_suite_runs_it(toy):
    """tests/test_hard_cases.py, unchanged, on the toy's graph (CLAO_HARDCASE_GRAPHS), on
    one device: the suite finds its AO node from the graph and holds it to the invariants
    (finite, in [0, 1], background 1, open plane, scale, rigid motion, extreme parameters,
    a user's G-buffer with NaN). The SSAO-only kernel checks of that file are left out."""
    from clao.device import all_devices
    _, graph, env = toy
    devices = [f"{pi}:{di}" for pi, di, _, _ in all_devices()]
    if not devices:
        pytest.skip("no OpenCL device present")
    env = dict(env, CLAO_HARDCASE_GRAPHS=str(graph),
               CLAO_TEST_DEVICES=os.environ.get("CLAO_TEST_DEVICES", devices[0]).split(",")[0])
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs",
         str(TESTS / "test_hard_cases.py"), "-k",
         "not float32_kernel and not plane_depth_test and not normals_parallel "
         "and not BlurEdges"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    print(res.stdout[-2000:])
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert " passed" in res.stdout and "skipped" not in res.stdout.splitlines()[-1]
    collected = subprocess.run(
        [sys.executable, "-c", "import sys; sys.path.insert(0, 'tests'); import hardcases; "
         "print([(t.graph, t.stage.name, t.outputs) for t in hardcases.TECHNIQUES])"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert collected.returncode == 0, collected.stderr
    assert collected.stdout.strip() == f"[('toy', {TOY_STAGE!r}, ('toy',))]"


# ---- the lists that stay: the contract's own names ------------------------------------------
SPEC_STAGES = ("gbuffer.embree", "gbuffer.raycast", "gbuffer.load", "ao.ssao", "ao.rtao",
               "ao.rtao_embree", "ao.hbao", "ao.gtao", "ao.sao", "ao.vbao", "ao.ssrt",
               "filter.bilateral", "filter.depth_mip", "filter.temporal", "filter.upsample",
               "gbuffer.downsample", "shade.blinn_phong")
SPEC_REQUIRED_GRAPHS = ("ssao", "rtao", "hbao", "gtao", "sao", "vbao", "ssrt",
                        "gtao_temporal", "ssao_temporal", "gtao_half")


def _not_yet_implemented() -> str:
    text = (ROOT / "docs" / "README.md").read_text(encoding="utf-8")
    return text.split("## Not yet implemented", 1)[1]


def test_the_contracts_names_exist_or_are_listed_as_not_yet_implemented():
    """../shared/SPEC.md fixes these stage and graph names: that list IS the contract, so it
    is written here; what clao adds beyond it is found from the registry and graphs/."""
    from clao.resources import packaged_names
    from clao.stages import has_stage
    not_yet = _not_yet_implemented()
    stages = re.search(r"^- Stages: (.*)$", not_yet, flags=re.M)
    graphs = re.search(r"^- Packaged graphs: (.*)$", not_yet, flags=re.M)
    stages_line, graphs_line = (stages.group(1) if stages else ""), (graphs.group(1) if graphs
                                                                     else "")
    for name in SPEC_STAGES:
        assert has_stage(name) or f"`{name}`" in stages_line, name
    for name in SPEC_REQUIRED_GRAPHS:
        assert name in packaged_names("graphs") or f"`{name}`" in graphs_line, name


def test_no_test_module_imports_another():
    """Shared helpers and fixtures live in conftest.py and the helper modules (helpers.py,
    hardcases.py, ...), never in a test_*.py another test imports: code strings run in
    subprocesses included."""
    modules = {p.stem for p in TESTS.glob("test_*.py")}
    found = []
    for path in sorted(TESTS.glob("*.py")):
        source = path.read_text(encoding="utf-8")
        trees = [ast.parse(source)]
        trees += [ast.parse(textwrap.dedent(s)) for s in _code_strings(trees[0])]
        for tree in trees:
            for node in ast.walk(tree):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                    [node.module or ""] if isinstance(node, ast.ImportFrom) else []
                found += [f"{path.name}: {n}" for n in names if n.split(".")[0] in modules]
    assert not found, found


def _code_strings(tree) -> list[str]:
    """String constants that parse as Python with an import in them (scripts that tests
    hand to a subprocess)."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and \
                "import " in node.value:
            try:
                ast.parse(textwrap.dedent(node.value))
            except SyntaxError:
                continue
            out.append(node.value)
    return out
