"""A new user's first hour: a clean first run (nothing on stderr, the load in wall_ms),
kernels that build from a folder with a space, progress bars only on a terminal, a bare
mesh that renders framed, outputs people read (stderr.png), `Result.view`, and a repo
without stray files or dead code."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import clao
from clao.cli import main

REPO = Path(__file__).resolve().parents[1]


def _run(args, capsys):
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


# ---- dependencies, and a quiet stderr ----------------------------------------------------
def test_scipy_is_a_dependency():
    """trimesh computes vertex normals through scipy.sparse; without it a Python loop and a
    logged traceback per object."""
    try:
        import tomllib
    except ImportError:                         # Python 3.10
        tomllib = pytest.importorskip("tomli")
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    assert any(d.split(">")[0].split("=")[0].strip() == "scipy" for d in deps)


def test_plain_render_writes_nothing_to_stderr(tmp_path):
    """A fresh process, as a user runs it: no tracebacks, logs or compiler chatter."""
    env = dict(os.environ, PYTHONWARNINGS="default")
    proc = subprocess.run([sys.executable, "-m", "clao", "render", "--size", "32x20",
                           "--out", str(tmp_path / "o")], capture_output=True, text=True,
                          env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""


# ---- load_ms and wall_ms -----------------------------------------------------------------
def test_wall_ms_counts_the_scene_load(tmp_path, capsys, monkeypatch):
    import clao.scene
    real = clao.scene._load_scene_file

    def slow(path):
        time.sleep(0.3)
        return real(path)

    monkeypatch.setattr(clao.scene, "_load_scene_file", slow)
    code, out, err = _run(["render", "--size", "16x8", "--out", str(tmp_path)], capsys)
    assert code == 0, err
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["load_ms"] >= 300
    assert rep["wall_ms"] >= rep["load_ms"] + rep["stages"][0]["host_ms"]
    assert "scene load" in out


def test_api_wall_ms_counts_a_scene_loaded_beforehand():
    from clao.scene import load_scene
    scene = load_scene("demo")
    scene.load_ms = 5000.0                      # as if loading it had taken 5 s
    rep = clao.render(scene, size=(16, 8), outputs=["ao_raw"]).report
    assert rep["load_ms"] == 5000.0 and rep["wall_ms"] >= 5000.0


# ---- no stray files or dead code ---------------------------------------------------------
def _tracked_files() -> list[str]:
    try:
        out = subprocess.run(["git", "-C", str(REPO), "ls-files"], capture_output=True,
                             text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return out.splitlines()


def test_no_wheels_or_dead_files_committed():
    files = _tracked_files()
    assert not [f for f in files if f.endswith(".whl")]
    assert "kernels/rng.h" not in files


def test_gitignore_covers_the_readme_venv():
    lines = (REPO / ".gitignore").read_text().split()
    assert "/.venv/" in lines or ".venv/" in lines or ".venv" in lines


def test_dead_names_are_gone():
    import clao.device
    import clao.errors
    assert not hasattr(clao.device, "LOCAL_1D")
    assert not hasattr(clao.errors, "ParamError")


# ---- an install path with a space --------------------------------------------------------
def test_kernels_build_from_a_folder_with_a_space(tmp_path, monkeypatch, device):
    """Headers are written into the source on the host: no `-I` path reaches the compiler,
    so a space in the install folder cannot split it; compiler messages keep the file and
    line."""
    from clao.errors import KernelBuildError
    from clao.resources import kernels_dir
    folder = tmp_path / "my kernels" / "clao kernels"
    shutil.copytree(kernels_dir(), folder)
    (folder / "probe.cl").write_text('#include "common.h"\n#include "sampling.h"\n'
                                     "__kernel void probe(__global float* x) { x[0] = 1.0f; }\n")
    (folder / "broken.cl").write_text('#include "common.h"\n'
                                      "__kernel void k(__global float* x) { x[0] = y; }\n")
    monkeypatch.setattr("clao.device.kernels_dir", lambda: folder)
    assert device.program("probe.cl", {"SPACE_TEST": 1}).probe is not None
    # the real kernels with their headers (ssao.cl's defines are the stage's own)
    assert device.kernel("bilateral.cl", "bilateral_x", {"SPACE_TEST": 1}) is not None
    with pytest.raises(KernelBuildError) as info:
        device.program("broken.cl", {"SPACE_TEST": 1})
    assert "broken.cl:2" in str(info.value)


# ---- progress ----------------------------------------------------------------------------
def test_progress_only_on_a_terminal_without_the_flag():
    from clao import progress

    class Tty:
        def isatty(self):
            return True

    class Pipe:
        def isatty(self):
            return False

    assert progress.wanted(False, Tty())
    assert not progress.wanted(True, Tty())       # --no-progress
    assert not progress.wanted(False, Pipe())


def test_long_steps_show_progress(monkeypatch, capsys):
    """A BVH build, an Embree build and mesh loading show an elapsed-time line once they
    take longer than SHOW_AFTER_S; nothing while progress is off."""
    from clao import progress
    from clao.accel.upload import scene_bvh
    from clao.embree import embree_scene
    from clao.scene import scene_from_dict
    monkeypatch.setattr(progress, "SHOW_AFTER_S", 0.0)
    import clao.accel.bvh as bvh_mod
    real = bvh_mod.build_bvh

    def slow_build(*a, **k):
        time.sleep(0.4)
        return real(*a, **k)

    monkeypatch.setattr(bvh_mod, "build_bvh", slow_build)
    scene = scene_from_dict({"objects": [{"primitive": "box"}]})
    scene_bvh(scene)
    assert capsys.readouterr().err == ""          # off by default (API, tests, pipes)
    scene = scene_from_dict({"objects": [{"primitive": "box"}]})
    with progress.enabled_for(True):
        scene_bvh(scene)
        embree_scene(scene)
    err = capsys.readouterr().err
    assert "BVH build" in err


def test_render_cli_has_a_no_progress_flag(tmp_path, capsys):
    code, _, err = _run(["render", "--size", "8x8", "--no-progress", "--out", str(tmp_path)],
                        capsys)
    assert code == 0 and err == ""


# ---- a bare mesh renders -----------------------------------------------------------------
@pytest.fixture
def bunny_like(tmp_path):
    """A small, off-centre, 15 cm mesh file (an ellipsoid), as a user's scan would be."""
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.075)
    m.apply_scale([1.0, 0.8, 0.6])
    m.apply_translation([3.0, 1.2, -2.0])
    path = tmp_path / "my scan.obj"
    m.export(path)
    return path, np.asarray(m.vertices)


def test_bare_mesh_is_framed(bunny_like):
    from clao.scene import load_scene
    path, vertices = bunny_like
    scene = load_scene(path)
    assert len(scene.objects) == 2 and scene.lights
    ground = scene.objects[1]
    assert np.allclose(ground.vertices[:, 1], vertices[:, 1].min())     # under the mesh
    assert np.ptp(ground.vertices[:, 0]) > 10 * np.ptp(vertices[:, 0])
    # seen from above, from a three-quarter angle
    c = scene.camera
    look = c.look_at - c.position
    assert look[1] < 0 and abs(look[0]) > 0.2 * np.linalg.norm(look) and \
        abs(look[2]) > 0.2 * np.linalg.norm(look)
    # every vertex in view, and the mesh fills a good part of it
    view = c.view_matrix
    v = vertices @ view[:3, :3].T + view[:3, 3]
    t = np.tan(np.radians(c.fov_y) / 2)
    x = v[:, 0] / (-v[:, 2] * t * scene.width / scene.height)
    y = v[:, 1] / (-v[:, 2] * t)
    assert np.all(np.abs(x) < 1) and np.all(np.abs(y) < 1)
    assert np.ptp(y) > 0.5 and np.all(-v[:, 2] > c.near)


def test_bare_mesh_render_writes_its_scene(bunny_like, tmp_path, capsys):
    path, _ = bunny_like
    out = tmp_path / "out"
    code, stdout, err = _run(["render", str(path), "--size", "48x32", "--out", str(out),
                              "--output", "ao", "--output", "gbuffer.mask"], capsys)
    assert code == 0, err
    assert (out / "scene.yaml").is_file() and "scene.yaml" in stdout
    mask = np.load(out / "gbuffer.mask.npy")
    assert mask.mean() > 0.3                       # the mesh and the ground fill the view
    # the written scene renders the same image
    again = tmp_path / "again"
    code, _, err = _run(["render", str(out / "scene.yaml"), "--out", str(again), "--output",
                         "ao", "--output", "gbuffer.mask"], capsys)
    assert code == 0, err
    for name in ("ao", "gbuffer.mask"):
        assert np.array_equal(np.load(out / f"{name}.npy"), np.load(again / f"{name}.npy"))


# ---- stderr.png --------------------------------------------------------------------------
def test_stderr_png_is_normalised_with_its_range(tmp_path, capsys):
    import imageio.v3 as iio
    code, _, err = _run(["render", "--graph", "rtao", "--size", "24x16", "--set",
                         "rtao.samples=16", "--output", "ao", "--output", "rtao.stderr",
                         "--out", str(tmp_path)], capsys)
    assert code == 0, err
    rep = json.loads((tmp_path / "report.json").read_text())
    lo, hi = rep["png_ranges"]["rtao.stderr"]
    se = np.load(tmp_path / "rtao.stderr.npy")
    assert 0 <= lo < hi <= 0.2 and np.isclose(hi, se.max())
    png = iio.imread(tmp_path / "rtao.stderr.png")
    assert png.max() == 255


# ---- Result.view -------------------------------------------------------------------------
def test_result_gives_the_view(tmp_path):
    from clao.stages import run_stage
    r = clao.render("demo", size=(40, 24), outputs=["gbuffer.position", "gbuffer.normal",
                                                     "gbuffer.depth", "ao_raw"], seed=0)
    v = r.view
    assert (v.width, v.height) == (40, 24) and v.fov_y == 55 and v.near == 0.05
    again = run_stage("ao.ssao", {"position": r.outputs["gbuffer.position"],
                                  "normal": r.outputs["gbuffer.normal"],
                                  "depth": r.outputs["gbuffer.depth"]}, r.view,
                      base_seed=0, node="ssao")
    assert np.array_equal(again["ao"], r.outputs["ao_raw"])


def test_validate_a_bare_mesh(bunny_like, capsys):
    path, _ = bunny_like
    code, out, err = _run(["validate", str(path)], capsys)
    assert code == 0 and "valid mesh" in out and "320 triangles" in out, err


def test_library_warnings_are_one_line_without_traceback(tmp_path):
    """Without scipy, trimesh logs a traceback per mesh ("unable to use sparse matrix");
    a normal run shows each library warning once, as one line."""
    code = ("import sys; sys.modules['scipy'] = None; sys.modules['scipy.sparse'] = None\n"
            "from clao.cli import main\n"
            f"sys.exit(main(['render', '--size', '16x8', '--out', {str(tmp_path / 'o')!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == len(set(lines)) and all(l.startswith("clao: warning:") for l in lines)


def test_progress_bar_shows_on_request(monkeypatch, capsys):
    from clao import progress
    monkeypatch.setattr(progress, "SHOW_AFTER_S", 0.0)
    with progress.bar(4, "rays", enabled=False) as b:
        b.update(4)
    assert capsys.readouterr().err == ""
    with progress.bar(4, "rays", enabled=True) as b:
        b.update(4)
    assert "rays" in capsys.readouterr().err
