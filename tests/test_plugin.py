"""A third-party AO technique, installed the way a user installs one: the example package
`examples/clao-ao-example` and clao are built and installed (offline: no index, no build
isolation, no dependencies) into a fresh venv, and the plugin's stage runs through
`clao render --graph <its graph>` there, with its kernel found in its own package."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "clao-ao-example"


def _clao_sources() -> list[str]:
    """What building clao reads: pyproject, readme, and every folder it maps to a package."""
    try:
        import tomllib
    except ImportError:                         # Python 3.10
        tomllib = pytest.importorskip("tomli")
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    folders = {"clao", *config["tool"]["setuptools"].get("package-dir", {}).values()}
    readme = config["project"].get("readme")
    return sorted(folders) + ["pyproject.toml"] + ([readme] if isinstance(readme, str) else [])


BUILD_LITTER = shutil.ignore_patterns("*.egg-info", "build", "dist", "__pycache__",
                                      ".pytest_cache", "*.pyc")
# clao's pyproject uses an SPDX `license` string; older setuptools cannot build it
MIN_SETUPTOOLS = (77,)


def _setuptools_version() -> tuple:
    try:
        import setuptools
    except ImportError:
        return ()
    return tuple(int(p) for p in setuptools.__version__.split(".")[:2] if p.isdigit())


def _run(cmd, cwd, timeout=300, **kw):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1",
               CLAO_DEVICE=os.environ.get("CLAO_DEVICE", "cpu"))
    return subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, **kw)


@pytest.fixture(scope="module")
def plugin_venv(tmp_path_factory):
    """(python of a fresh venv with clao and the example installed, its folder)."""
    if _setuptools_version() < MIN_SETUPTOOLS:
        pytest.skip("building clao offline needs setuptools >= 77 in the test environment "
                    "(`pip install 'setuptools>=77'`, part of clao[test])")
    tmp = tmp_path_factory.mktemp("plugin")
    venv = tmp / "venv"
    # --without-pip: pip and setuptools come from the environment running the tests
    # (so no download is needed); the venv's own site-packages still comes first
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip",
                    str(venv)], check=True, capture_output=True)
    python = venv / ("Scripts" if os.name == "nt" else "bin") / "python"
    venv_site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], tmp).stdout.strip())
    # the running environment's site folders, in its own order (its setuptools first)
    # and folders that $PYTHONPATH adds outside this checkout (an offline machine's packages
    # unpacked into a folder)
    extra = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
             if p and Path(p).is_dir() and ROOT.resolve() not in (Path(p).resolve(),
                                                                  *Path(p).resolve().parents)]
    running = [p for p in sys.path if (Path(p).name in ("site-packages", "dist-packages")
                                       or p in extra) and Path(p).is_dir()]
    (venv_site / "_clao_test_environment.pth").write_text("\n".join(running) + "\n")
    src = tmp / "src"
    for name in _clao_sources():              # a copy, so the build leaves no litter here
        s = ROOT / name
        if s.is_dir():
            shutil.copytree(s, src / "clao" / name, ignore=BUILD_LITTER)
        else:
            (src / "clao").mkdir(parents=True, exist_ok=True)
            shutil.copy2(s, src / "clao" / name)
    shutil.copytree(EXAMPLE, src / "example", ignore=BUILD_LITTER)
    res = _run([python, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                "--no-index", src / "clao", src / "example"], tmp)
    assert res.returncode == 0, res.stdout + res.stderr
    return python, tmp


def test_installed_not_the_checkout(plugin_venv):
    python, tmp = plugin_venv
    res = _run([python, "-c", "import clao, clao_ao_example, sys; "
                "print(clao.__file__); print(clao_ao_example.__file__); "
                "from clao.stages import stage_owner, get_stage; "
                "print(stage_owner('ao.crease')); print(stage_owner('ao.ssao'))"], tmp)
    assert res.returncode == 0, res.stderr
    clao_file, example_file, owner, ssao_owner = res.stdout.split("\n")[:4]
    venv = str(tmp / "venv")
    assert clao_file.startswith(venv) and example_file.startswith(venv), res.stdout
    assert owner.startswith("plugin 'crease'") and "clao-ao-example 0.1.0" in owner
    assert ssao_owner == "clao"         # clao's own stages through the installed index
    assert (Path(example_file).parent / "crease.cl").is_file()     # kernel is package data


def test_clao_render_runs_the_plugin_graph(plugin_venv):
    python, tmp = plugin_venv
    graph = _run([python, "-m", "clao_ao_example", "graph"], tmp).stdout.strip()
    out = tmp / "render"
    res = _run([python, "-m", "clao", "render", "demo", "--graph", graph, "--size", "64x40",
                "--out", out], tmp)
    assert res.returncode == 0, res.stdout + res.stderr
    ao = np.load(out / "ao.npy")
    assert ao.shape == (40, 64) and np.isfinite(ao).all() and ao.min() >= 0 and ao.max() <= 1
    assert ao.min() < 0.95                  # the demo scene has creases
    assert (out / "image.png").is_file()
    report = json.loads((out / "report.json").read_text())
    assert "ao.crease" in json.dumps(report)


def test_example_package_tests_pass(plugin_venv):
    """The example's own tests (kernel against its twin, open plane, creases), run against
    the installed package from outside its source folder."""
    python, tmp = plugin_venv
    tests = tmp / "src" / "example" / "tests"
    res = _run([python, "-m", "pytest", "-q", "-p", "no:cacheprovider", tests], tmp)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert " passed" in res.stdout and "failed" not in res.stdout
