"""What starting a command imports: `clao --help` only the standard library, and commands
that resolve stages only the modules of the stages they use, none of numba, Embree or
OpenCL. Each case runs in a fresh interpreter, since this one has imported everything.
(How long start-up takes is measured by bench/bench_startup.py, not here.)"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from clao.stages.index import builtin_index

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("numpy", "networkx", "pydantic", "yaml", "numba", "llvmlite", "pyopencl", "embreex",
         "scipy", "trimesh", "skimage", "matplotlib")
RUN_TIME_ONLY = ("numba", "llvmlite", "pyopencl", "embreex", "scipy", "trimesh", "skimage",
                 "matplotlib")


def _imports_after(code: str) -> dict:
    """Run `code` in a fresh interpreter; what it left in sys.modules: the heavy libraries
    and the stage modules (`loaded`), with what `code` put in `result`."""
    script = f"""\
import json, sys
result = None
{code}
print(json.dumps({{"result": result, "heavy": [m for m in {HEAVY!r} if m in sys.modules],
                  "stages": sorted(m for m in sys.modules if m.startswith("clao.stages."))}}))
"""
    res = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def _stage_modules(names) -> set[str]:
    index = builtin_index()
    return {index[n].module for n in names}


def test_help_imports_only_the_standard_library():
    got = _imports_after("""\
import contextlib, io
import clao.cli
out = io.StringIO()
codes = []
for argv in (["--help"], ["validate", "--help"], ["graph", "show", "--help"],
             ["sweep", "--help"], ["--version"]):
    with contextlib.redirect_stdout(out):
        try:
            clao.cli.main(argv)
        except SystemExit as exc:
            codes.append(exc.code)
result = [codes, out.getvalue()]
""")
    codes, text = got["result"]
    assert codes == [0] * 5 and "usage: clao" in text and "clao 0." in text
    assert got["heavy"] == [] and got["stages"] == []


def test_render_help_lists_the_registry_without_importing_a_stage():
    """`clao render --help` ends with every stage and packaged graph: it reads the registry
    (its index, and the plugins), but imports no stage module and none of the run-time
    libraries."""
    got = _imports_after("""\
import contextlib, io
import clao.cli
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        clao.cli.main(["render", "--help"])
    except SystemExit as exc:
        code = exc.code
result = [code, out.getvalue()]
""")
    code, text = got["result"]
    assert code == 0 and "usage: clao render" in text
    listed = text.split("stages (a graph node's `stage:`)", 1)[1]
    for name in builtin_index():
        assert name in listed, name
    assert "ssao" in listed.split("packaged graphs", 1)[1]
    defining = set(got["stages"]) & _stage_modules(builtin_index())
    assert not defining and not set(got["heavy"]) & set(RUN_TIME_ONLY)


def test_import_clao_is_light_and_its_api_loads_on_use():
    got = _imports_after("""\
import clao
light = [m for m in ("numpy", "networkx", "pydantic") if m in sys.modules]
result = [light, callable(clao.render), clao.scene.__name__]
""")
    assert got["result"] == [[], True, "clao.scene"]


def test_resolving_a_stage_imports_its_module_alone():
    got = _imports_after("""\
from clao.stages import get_stage, stage_names
names = stage_names()
result = [len(names), get_stage("ao.gtao").__name__]
""")
    assert got["result"] == [len(builtin_index()), "GTAO"]
    defining = set(got["stages"]) & _stage_modules(builtin_index())
    assert defining == {"clao.stages.gtao"}
    assert not set(got["heavy"]) & set(RUN_TIME_ONLY)


def test_stage_modules_import_their_heavy_dependencies_where_they_run():
    got = _imports_after("""\
from clao.stages import load_builtins
result = len(load_builtins())
""")
    assert got["result"] == len(builtin_index())
    assert _stage_modules(builtin_index()) <= set(got["stages"])
    assert not set(got["heavy"]) & set(RUN_TIME_ONLY), got["heavy"]


@pytest.mark.parametrize("argv, graph, absent", [
    (["validate", "graphs/gtao.yaml"], "graphs/gtao.yaml", RUN_TIME_ONLY + ("networkx",)),
    (["graph", "show", "ssao"], "graphs/ssao.yaml", RUN_TIME_ONLY),
])
def test_commands_import_only_their_graphs_stages(argv, graph, absent):
    got = _imports_after(f"""\
import contextlib, io
import clao.cli
with contextlib.redirect_stdout(io.StringIO()):
    result = clao.cli.main({argv!r})
""")
    assert got["result"] == 0
    used = [node["stage"] for node in yaml.safe_load((ROOT / graph).read_text())["nodes"].values()]
    assert set(got["stages"]) & _stage_modules(builtin_index()) == _stage_modules(used)
    assert not set(got["heavy"]) & set(absent), got["heavy"]
