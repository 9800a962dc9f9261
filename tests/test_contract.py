"""The contract as a user and an acceptance check see it, at tiny sizes: flags the command
line must accept and what they mean, files `clao validate` takes, nothing left in --out
after a failure, and README and pyproject telling the truth (every import declared and
listed, the suite collecting on Python 3.10). docs/ against the code: tests/test_docs.py."""
from __future__ import annotations

import json
import textwrap

import numpy as np
from clao.cli import main

SMALL = "48x32"


def _two_camera_scene(tmp_path):
    path = tmp_path / "two.yaml"
    path.write_text(textwrap.dedent("""\
        cameras:
          - {position: [0, 1, 4], look_at: [0, 0.5, 0], fov_y: 60}
          - {position: [4, 3, 0], look_at: [0, 0, 0], fov_y: 40}
        image: {width: 48, height: 32}
        objects:
          - primitive: plane
            size: [6, 6]
          - primitive: box
            extents: [1, 1, 1]
            transform: {translate: [0, 0.5, 0]}
        """))
    return path


def test_render_camera_picks_the_view(tmp_path, capsys):
    scene = _two_camera_scene(tmp_path)
    depths = []
    for k in (0, 1):
        out = tmp_path / f"cam{k}"
        code = main(["render", str(scene), "--graph", "rtao", "--camera", str(k),
                     "--set", "rtao.samples=4", "--output", "gbuffer.depth",
                     "--out", str(out), "--device", "cpu"])
        assert code == 0, capsys.readouterr().err
        rep = json.loads((out / "report.json").read_text())
        assert rep["camera"] == k
        depths.append(np.load(out / "gbuffer.depth.npy"))
    assert not np.array_equal(depths[0], depths[1])


def test_render_camera_out_of_range_is_a_user_error(tmp_path, capsys):
    scene = _two_camera_scene(tmp_path)
    out = tmp_path / "out"
    code = main(["render", str(scene), "--camera", "2", "--size", SMALL, "--out", str(out),
                 "--device", "cpu"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "two.yaml" in err and "0..1" in err
    assert not out.exists()


def test_tune_unknown_device_leaves_no_out_folder(tmp_path, capsys):
    out = tmp_path / "tuned"
    code = main(["tune", "ssao", "--budget-ms", "1", "--device", "nosuchdevice", "--trials",
                 "1", "--size", "16x8", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "nosuchdevice" in err
    assert not out.exists()


def _toml():
    try:
        import tomllib
    except ImportError:                         # Python 3.10
        import pytest
        tomllib = pytest.importorskip("tomli")
    return tomllib


# import names whose distribution is spelt otherwise
_DISTRIBUTION = {"yaml": "pyyaml", "skimage": "scikit-image", "PIL": "pillow",
                 "distributed": "dask", "pocl_binary_distribution": "pocl-binary-distribution",
                 "flip_evaluator": "flip-evaluator"}


def test_every_third_party_import_is_a_declared_dependency():
    """What clao imports at run time is in pyproject's dependencies (and so in README's
    list, which test_readme_lists_every_dependency checks)."""
    import ast
    import re
    import sys
    from pathlib import Path

    tomllib = _toml()

    root = Path(__file__).resolve().parents[1]
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    declared = {re.split(r"[\[<>=!~ ]", d, maxsplit=1)[0].lower()
                for d in project["dependencies"]}
    imported = set()
    for path in (root / "clao").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split(".")[0])
    third_party = {m for m in imported if m not in sys.stdlib_module_names and m != "clao"}
    missing = {m for m in third_party if _DISTRIBUTION.get(m, m).lower() not in declared}
    assert not missing, f"imported but not in pyproject dependencies: {sorted(missing)}"


def test_readme_lists_every_dependency():
    """Each of pyproject's dependencies (extras too) has a row in README's table."""
    import re
    from pathlib import Path

    tomllib = _toml()

    root = Path(__file__).resolve().parents[1]
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    section = (root / "README.md").read_text().split("## Dependencies", 1)[1]
    first_cells = " ".join(re.findall(r"^\| ([^|]+) \|", section, flags=re.M)).lower()
    words = set(re.split(r"[\s,\[\]()]+", first_cells))
    names = [re.split(r"[\[<>=!~ ]", d, maxsplit=1)[0].lower()
             for d in project["dependencies"]
             + [d for extra in project["optional-dependencies"].values() for d in extra]]
    missing = [n for n in names if n not in words]
    assert not missing, f"pyproject dependencies without a row in README: {missing}"


def test_tests_run_on_the_oldest_python_pyproject_allows():
    """requires-python is >= 3.10, which has no tomllib: every test that reads TOML falls
    back to tomli, so `python -m pytest -q` (README's second set-up command) collects."""
    import ast
    from pathlib import Path

    here = Path(__file__).resolve().parent
    unguarded = []
    for path in here.glob("*.py"):
        tree = ast.parse(path.read_text())
        guarded = {id(n) for t in ast.walk(tree) if isinstance(t, ast.Try)
                   and any("ImportError" in ast.dump(h) for h in t.handlers)
                   for stmt in t.body for n in ast.walk(stmt)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import) and any(a.name == "tomllib" for a in node.names) \
                    and id(node) not in guarded:
                unguarded.append(f"{path.name}:{node.lineno}")
    assert not unguarded, f"`import tomllib` without a Python 3.10 fallback: {unguarded}"


def test_validate_accepts_a_sweep_file_and_names_its_mistakes(tmp_path, capsys):
    good = tmp_path / "sweep.yaml"
    good.write_text("scenes: [demo]\ngraphs: [ssao]\ngrid: {ssao.samples: [8, 16]}\n"
                    "sizes: [32x20]\nruns: 1\nreference_samples: 8\n")
    assert main(["validate", str(good)]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "valid sweep file" in out and "2 combinations" in out
    bad = tmp_path / "bad_sweep.yaml"
    bad.write_text("scenes: [demo]\ngraphs: [ssao]\ngrid:\n  ssao.nosuch: [1, 2]\n")
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad_sweep.yaml:4" in err and "nosuch" in err


def test_a_scene_seen_through_camera_k_keeps_it(tmp_path):
    """Sweep, tune and the reference pass `scene.with_camera(k)` to `clao.render`: the
    default camera=0 must not reset the view to the first camera."""
    import clao
    from clao.scene import load_scene
    scene = load_scene(_two_camera_scene(tmp_path))
    kw = dict(graph="rtao", device="cpu", overrides={"rtao.samples": 1},
              outputs=["gbuffer.depth"])
    seen = clao.render(scene.with_camera(1), **kw)
    asked = clao.render(scene, camera=1, **kw)
    first = clao.render(scene, **kw)
    assert seen.report["camera"] == asked.report["camera"] == 1
    assert first.report["camera"] == 0
    assert np.array_equal(seen.outputs["gbuffer.depth"], asked.outputs["gbuffer.depth"])
    assert not np.array_equal(seen.outputs["gbuffer.depth"], first.outputs["gbuffer.depth"])


def test_every_flag_has_help_and_version_prints(capsys):
    import argparse

    import pytest

    import clao
    from clao.cli import build_parser

    def parsers(p):
        yield p
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for child in action.choices.values():
                    yield from parsers(child)

    undocumented = [f"{p.prog} {a.dest}" for p in parsers(build_parser()) for a in p._actions
                    if a.help is None and not isinstance(a, argparse._SubParsersAction)]
    assert not undocumented, undocumented
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and clao.__version__ in capsys.readouterr().out


def test_bench_devices_that_name_nothing_are_refused(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--devices", ",", "--size", "8x8", "--runs", "1",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--devices" in err
    assert not out.exists()
