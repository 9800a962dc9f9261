"""Bad input and a failing environment: one line, the right exit status, nothing left
half-written. (Scene and graph file mistakes are in test_scene.py / test_graph.py.)"""
from __future__ import annotations

import json

import numpy as np
import pytest

import clao.output
from clao.cli import main
from clao.device import Device
from clao.errors import KernelBuildError


def _run(args, capsys):
    code = main(args)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return code, cap.out, cap.err


def test_image_too_large_for_device(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(Device, "memory_limits", lambda self: (64 << 20, 16 << 20))
    code, _, err = _run(["render", "--size", "4096x4096", "--out", str(tmp_path / "o")], capsys)
    assert code == 3
    assert "MiB" in err and "needs" in err and "--size" in err
    assert not (tmp_path / "o").exists()


def test_kernel_build_failure_names_file(monkeypatch, tmp_path, device):
    (tmp_path / "broken.cl").write_text("__kernel void k(__global float* x) { x[0] = y; }\n")
    monkeypatch.setattr("clao.device.kernels_dir", lambda: tmp_path)
    with pytest.raises(KernelBuildError) as info:
        device.program("broken.cl", {"BROKEN_TEST": 1})
    assert info.value.exit_code == 3 and "broken.cl" in str(info.value)


def test_no_opencl_platform(monkeypatch, capsys):
    monkeypatch.setattr("clao.device.all_devices", lambda: [])
    monkeypatch.delenv("CLAO_DEVICE", raising=False)
    code, _, err = _run(["render", "--device", "cpu"], capsys)
    assert code == 3 and "pocl" in err.lower()


def test_unknown_device_env(monkeypatch, capsys):
    monkeypatch.setenv("CLAO_DEVICE", "no-such-device")
    code, _, err = _run(["devices"], capsys)      # listing does not select
    assert code == 0
    code, _, err = _run(["render", "--size", "8x8"], capsys)
    assert code == 2 and "no-such-device" in err


def test_interrupt_while_writing_leaves_nothing_half_written(monkeypatch, tmp_path, capsys):
    out = tmp_path / "o"
    calls = {"n": 0}
    real = clao.output._save_npy

    def flaky(path, arr):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        real(path, arr)

    assert _run(["render", "--size", "16x8", "--out", str(out)], capsys)[0] == 0
    monkeypatch.setattr(clao.output, "_save_npy", flaky)
    code, _, err = _run(["render", "--size", "16x8", "--out", str(out)], capsys)
    assert code == 130
    assert not list(out.glob(".*.tmp")) and not list(out.glob("*.tmp"))
    assert not (out / "report.json").exists()      # no report describing a half run


def test_report_lists_only_files_that_exist(tmp_path, capsys):
    assert _run(["render", "--size", "16x8", "--out", str(tmp_path)], capsys)[0] == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    for files in rep["files"].values():
        for f in files:
            assert (tmp_path / f).exists() or __import__("os").path.exists(f)


def test_rtao_on_loaded_gbuffer_is_a_user_error(tmp_path, capsys):
    gb = tmp_path / "gb.npz"
    np.savez(gb, depth=np.full((4, 4), 2.0, np.float32), fov_y=60.0)
    graph = tmp_path / "g.yaml"
    graph.write_text(f"""\
nodes:
  gbuffer: {{stage: gbuffer.load, params: {{path: '{gb}'}}}}
  rtao:
    stage: ao.rtao
    inputs: {{position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}}
outputs: {{ao: rtao.ao}}
""")
    code, _, err = _run(["render", "--graph", str(graph), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "gbuffer.load" in err and "g.yaml:3" in err
    assert not (tmp_path / "o" / "ao.npy").exists()


@pytest.mark.parametrize("content,needle", [
    (None, "no such file"),
    (b"not an npz", "not an .npz"),
])
def test_gbuffer_load_bad_file(tmp_path, capsys, content, needle):
    gb = tmp_path / "gb.npz"
    if content is not None:
        gb.write_bytes(content)
    graph = tmp_path / "g.yaml"
    graph.write_text(f"nodes:\n  gbuffer: {{stage: gbuffer.load, params: {{path: '{gb}'}}}}\n"
                     "outputs: {m: gbuffer.mask}\n")
    code, _, err = _run(["render", "--graph", str(graph), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and needle in err


def test_gbuffer_load_without_fov(tmp_path, capsys):
    gb = tmp_path / "gb.npz"
    np.savez(gb, depth=np.ones((3, 5), np.float32))
    graph = tmp_path / "g.yaml"
    graph.write_text(f"nodes:\n  gbuffer: {{stage: gbuffer.load, params: {{path: '{gb}'}}}}\n"
                     "outputs: {m: gbuffer.mask}\n")
    code, _, err = _run(["render", "--graph", str(graph), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "fov_y" in err


def test_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    code, _, err = _run(["render", "--size", "8x8", "--out", str(f)], capsys)
    assert code == 2 and "not a folder" in err


def test_dot_unwritable(tmp_path, capsys):
    code, _, err = _run(["graph", "show", "ssao", "--dot", str(tmp_path / "no" / "g.dot")],
                        capsys)
    assert code == 2 and "--dot" in err


def test_bad_env_device_is_named(monkeypatch, capsys):
    monkeypatch.setenv("CLAO_DEVICE", "no-such-device")
    code, _, err = _run(["render", "--size", "8x8"], capsys)
    assert code == 2 and "$CLAO_DEVICE" in err


def test_validate_scene_with_stray_nodes_key(tmp_path, capsys):
    p = tmp_path / "s.yaml"
    p.write_text("nodes: [1, 2]\ncamera: {fov_y: 40}\n")
    code, _, err = _run(["validate", str(p)], capsys)
    assert code == 2 and "'nodes'" in err and "scene" in err


def test_gbuffer_load_silhouettes_and_far_clip(tmp_path):
    """A loaded depth-only G-buffer keeps every silhouette pixel, reconstructs normals that
    agree with the renderer's, and clips on its near/far parameters."""
    import clao
    from clao.graph.spec import graph_from_text
    from clao.scene import scene_from_dict
    s = scene_from_dict({"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0]},
                         "image": {"width": 65, "height": 41},
                         "objects": [{"primitive": "sphere", "radius": 0.5,
                                      "subdivisions": 4}]})
    r = clao.render(s, outputs=["gbuffer.depth", "gbuffer.normal", "gbuffer.mask"]).outputs
    np.savez(tmp_path / "gb.npz", depth=r["gbuffer.depth"], fov_y=60.0)
    for far, expect_fewer in ((None, False), (2.8, True)):
        extra = f", far: {far}" if far else ""
        text = (f"nodes:\n  gbuffer: {{stage: gbuffer.load, params: {{path: "
                f"'{tmp_path / 'gb.npz'}'{extra}}}}}\noutputs: {{m: gbuffer.mask, "
                "n: gbuffer.normal}\n")
        o = clao.render(s, graph_from_text(text, "g.yaml")).outputs
        m, mt = o["m"] > 0, r["gbuffer.mask"] > 0
        if expect_fewer:
            assert 0 < m.sum() < mt.sum()
        else:
            assert np.array_equal(m, mt)
        cos = (o["n"] * r["gbuffer.normal"]).sum(-1)[m & mt]
        assert cos.min() > 0.95


# ---- broken mesh files: one line naming the file and what is wrong, exit 2 ---------------
OBJ_OK = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n"


@pytest.mark.parametrize("content,needles", [
    (bytes(range(256)) * 8, ["binary"]),                                        # binary
    (OBJ_OK.encode()[:-3], ["line 6", "three vertices"]),                       # truncated
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1\nf 1 2 3\n".encode(), ["line 4", "three numbers"]),
    (OBJ_OK.replace("f 2 4 3", "f 2 7 3").encode(), ["line 6", "vertex 7"]),   # corrupt
    (OBJ_OK.replace("v 1 1 0", "v 1 nan 0").encode(), ["line 4", "NaN or infinite", "v 1 nan 0"]), # NaN
])
def test_broken_obj(tmp_path, capsys, content, needles):
    (tmp_path / "m.obj").write_bytes(content)
    (tmp_path / "s.yaml").write_text("camera: {position: [0, 0, 3]}\nobjects:\n"
                                     "  - mesh: m.obj\n")
    code, _, err = _run(["render", str(tmp_path / "s.yaml"), "--size", "8x8", "--out",
                         str(tmp_path / "o")], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "m.obj" in err and "s.yaml:3" in err
    for needle in needles:
        assert needle in err
    assert not (tmp_path / "o").exists()


def test_non_utf8_obj_without_the_encoding_guesser(tmp_path, capsys, monkeypatch):
    """trimesh guesses a non-UTF-8 file's encoding with an optional package; without it the
    message says what is wrong with the file, not which module is missing."""
    import sys
    monkeypatch.setitem(sys.modules, "charset_normalizer", None)
    (tmp_path / "m.obj").write_bytes(("# mod\xe8le\n" + OBJ_OK).encode("latin-1"))
    (tmp_path / "s.yaml").write_text("objects:\n  - mesh: m.obj\n")
    code, _, err = _run(["render", str(tmp_path / "s.yaml"), "--size", "8x8", "--out",
                         str(tmp_path / "o")], capsys)
    if code == 0:
        pytest.skip("this trimesh reads latin-1 without charset_normalizer")
    assert code == 2 and "UTF-8" in err and "m.obj" in err


# ---- empty scenes, scenes with no objects, objects out of view ---------------------------
@pytest.mark.parametrize("text,needle", [("", "empty"), ("# nothing yet\n", "empty"),
                                         ("camera: {fov_y: 40}\n", "no objects"),
                                         ("objects: []\n", "no objects")])
def test_empty_scene_is_a_user_error(tmp_path, capsys, text, needle):
    (tmp_path / "s.yaml").write_text(text)
    code, _, err = _run(["render", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "o")],
                        capsys)
    assert code == 2 and needle in err and "s.yaml" in err
    assert not (tmp_path / "o").exists()


def test_objects_out_of_view_warn(tmp_path, capsys):
    (tmp_path / "s.yaml").write_text("camera: {position: [0, 0, 3], look_at: [0, 0, 6]}\n"
                                     "objects:\n  - {primitive: sphere}\n")
    code, _, err = _run(["render", str(tmp_path / "s.yaml"), "--size", "8x8", "--out",
                         str(tmp_path / "o")], capsys)
    assert code == 0 and "warning" in err and "view" in err


def test_objects_in_view_is_conservative():
    from clao.scene import scene_from_dict
    s = scene_from_dict({"camera": {"position": [0, 2, 3], "look_at": [0, 0, 0]},
                         "objects": [{"primitive": "plane", "size": [100, 100]},  # corners out
                                     {"primitive": "sphere", "transform":
                                      {"translate": [0, 0, 10]}},               # behind
                                     {"primitive": "sphere", "transform":
                                      {"translate": [30, 0, 0]}}]})             # to the side
    assert s.objects_in_view() == [True, False, False]


# ---- gbuffer.load ------------------------------------------------------------------------
def _load_graph(folder, path_text, extra=""):
    g = folder / "g.yaml"
    g.write_text("nodes:\n"
                 f"  gbuffer: {{stage: gbuffer.load, params: {{path: '{path_text}'{extra}}}}}\n"
                 "outputs: {m: gbuffer.mask, n: gbuffer.normal}\n")
    return g


def test_gbuffer_load_path_is_relative_to_the_graph(tmp_path, capsys, monkeypatch):
    (tmp_path / "graphs").mkdir()
    np.savez(tmp_path / "graphs" / "gb.npz", depth=np.full((4, 6), 2.0, np.float32),
             fov_y=60.0)
    g = _load_graph(tmp_path / "graphs", "gb.npz")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    code, _, err = _run(["render", "--graph", str(g), "--out", "o"], capsys)
    assert code == 0, err
    assert np.load(elsewhere / "o" / "m.npy").shape == (4, 6)
    # a --set path is the command line's: relative to the working folder
    code, _, err = _run(["render", "--graph", str(g), "--set", "gbuffer.path=gb.npz",
                         "--out", "o"], capsys)
    assert code == 2 and str(elsewhere / "gb.npz") in err and "--set gbuffer.path" in err


def test_gbuffer_load_missing_file_names_path_and_line_before_any_device(tmp_path, capsys,
                                                                         monkeypatch):
    def no_device(*a, **k):
        raise AssertionError("a device was chosen before the file was checked")

    monkeypatch.setattr("clao.rendering.get_device", no_device)
    monkeypatch.setattr("clao.device.get_device", no_device)
    g = _load_graph(tmp_path, "missing.npz")
    code, _, err = _run(["render", "--graph", str(g), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and str(tmp_path / "missing.npz") in err and "g.yaml:2" in err


def test_gbuffer_load_text_file_as_npz(tmp_path, capsys):
    (tmp_path / "gb.npz").write_text("depth,normal\n1,2\n")
    g = _load_graph(tmp_path, "gb.npz")
    code, _, err = _run(["render", "--graph", str(g), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "not an .npz" in err and "pickle" not in err


def test_gbuffer_load_counts_nan_normals(tmp_path, capsys):
    depth = np.full((10, 20), 2.0, np.float32)
    normal = np.zeros((10, 20, 3), np.float32)
    normal[..., 2] = 1.0
    depth[0, :] = np.nan                    # 20 pixels with a NaN depth
    normal[5:7, :] = np.nan                 # 40 more with a NaN normal
    np.savez(tmp_path / "gb.npz", depth=depth, normal=normal, fov_y=60.0)
    g = _load_graph(tmp_path, "gb.npz")
    code, _, err = _run(["render", "--graph", str(g), "--out", str(tmp_path / "o")], capsys)
    assert code == 0 and " 60 pixels" in err


def test_gbuffer_load_all_nan_is_an_error(tmp_path, capsys):
    np.savez(tmp_path / "gb.npz", depth=np.full((4, 4), np.nan, np.float32), fov_y=60.0)
    g = _load_graph(tmp_path, "gb.npz")
    code, _, err = _run(["render", "--graph", str(g), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "no valid pixel" in err
    assert not (tmp_path / "o").exists()


# ---- validate reports every file ---------------------------------------------------------
def test_validate_reports_every_file(tmp_path, capsys):
    from clao.resources import scenes_dir
    bad1 = tmp_path / "a.yaml"
    bad1.write_text("camera: {fov_y: 500}\nobjects: [{primitive: box}]\n")
    bad2 = tmp_path / "c.yaml"
    bad2.write_text("nodes:\n  g: {stage: gbuffer.nope}\noutputs: {m: g.mask}\n")
    code, out, err = _run(["validate", str(bad1), str(scenes_dir() / "demo.yaml"), str(bad2)],
                          capsys)
    assert code == 2
    assert "a.yaml:1" in err and "c.yaml:2" in err and "2 of 3" in err
    assert "valid scene 'demo'" in out


# ---- exit codes --------------------------------------------------------------------------
def test_every_seed_parameter_rejects_negatives():
    from pydantic import ValidationError

    from clao.stages import get_stage, stage_names
    from clao.core.params import ROLE_SEED, params_with_role
    checked = 0
    for name in stage_names():
        model = get_stage(name).Params
        for p in params_with_role(model, ROLE_SEED):
            with pytest.raises(ValidationError):
                model(**{p: -1})
            checked += 1
    assert checked >= 2


def test_negative_seed_on_the_command_line(tmp_path, capsys):
    code, _, err = _run(["render", "--set", "ssao.seed=-1", "--out", str(tmp_path)], capsys)
    assert code == 2 and "seed" in err


def test_run_stage_errors_are_user_errors(device):
    from clao.errors import InputShapeError, UserError
    from clao.stages import View, run_stage
    view = View(8, 6, 60.0)
    good = {"position": np.zeros((6, 8, 3), np.float32), "normal": np.zeros((6, 8, 3),
            np.float32), "depth": np.ones((6, 8), np.float32)}
    with pytest.raises(UserError, match="ao.ssoa"):
        run_stage("ao.ssoa", good, view, device)
    with pytest.raises(UserError, match="'depth'"):
        run_stage("ao.ssao", {k: v for k, v in good.items() if k != "depth"}, view, device)
    with pytest.raises(UserError, match="'colour'"):
        run_stage("ao.ssao", {**good, "colour": good["depth"]}, view, device)
    with pytest.raises(InputShapeError, match="'depth'"):
        run_stage("ao.ssao", {**good, "depth": np.ones((6, 7), np.float32)}, view, device)
    with pytest.raises(InputShapeError, match="view"):
        run_stage("ao.ssao", good, View(9, 6, 60.0), device)
    with pytest.raises(InputShapeError, match="'normal'"):
        run_stage("ao.ssao", {**good, "normal": good["depth"]}, view, device)


def test_opencl_logic_error_is_a_bug_not_the_environment(monkeypatch, tmp_path, capsys):
    import pyopencl as cl

    def broken(*a, **k):
        raise cl.LogicError("clEnqueueNDRangeKernel failed: INVALID_WORK_GROUP_SIZE")

    monkeypatch.setattr("clao.rendering.run_plan", broken)
    code, _, err = _run(["render", "--size", "8x8", "--out", str(tmp_path)], capsys)
    assert code == 1 and "bug" in err and "--debug" in err and "--size" not in err


def test_work_group_size_is_checked_before_launch(device):
    from clao.errors import InternalError
    from clao.core.context import RunContext
    prog = device.cl.Program(device.context, """
        __kernel __attribute__((reqd_work_group_size(4, 4, 1)))
        void small_groups(__global float* x) { x[get_global_id(0)] = 1.0f; }""").build()
    kernel = prog.small_groups
    ctx = RunContext(device=device)
    buf = device.empty(4 * 64 * 64)
    with pytest.raises(InternalError, match="small_groups") as info:
        ctx.launch_image(kernel, 64, 64, buf)
    assert info.value.exit_code == 1 and "requires 4x4" in str(info.value)
    assert not ctx.events                    # nothing was enqueued


def test_kernel_warnings_shown_with_debug(tmp_path, monkeypatch, device, capsys):
    import uuid

    from clao import device as device_mod
    tag = uuid.uuid4().hex[:8]
    (tmp_path / "warn.cl").write_text(f"#warning clao-test-{tag}\n"
                                      "__kernel void k(__global float* x) { x[0] = 1.0f; }\n")
    monkeypatch.setattr("clao.device.kernels_dir", lambda: tmp_path)
    device.program("warn.cl", {"QUIET": tag})
    assert f"clao-test-{tag}" not in capsys.readouterr().err
    device_mod.show_build_logs(True)
    try:
        device.program("warn.cl", {"LOUD": tag})
    finally:
        device_mod.show_build_logs(False)
    assert f"clao-test-{tag}" in capsys.readouterr().err


def test_mesh_format_needing_a_missing_package_is_the_environment(tmp_path, capsys,
                                                                  monkeypatch):
    import trimesh

    def needs_lxml(*a, **k):
        raise ModuleNotFoundError("No module named 'lxml'", name="lxml")

    monkeypatch.setattr(trimesh, "load_scene", needs_lxml)     # what clao's loader calls
    (tmp_path / "m.dae").write_text("<COLLADA/>")
    (tmp_path / "s.yaml").write_text("objects:\n  - mesh: m.dae\n")
    code, _, err = _run(["render", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "o")],
                        capsys)
    assert code == 3 and "pip install lxml" in err


def test_obj_checks_accept_what_trimesh_reads(tmp_path):
    """Comments that spell nan or inf, vertex colours, CRLF line ends and a missing final
    newline are not errors."""
    from clao.scene import check_obj_vertices
    text = ("# info: nan-free\r\nv 0 0 0 # inference\r\nv 1 0 0 0.5 0.5 0.5\r\nv 0 1 0\r\n"
            "vn 0 0 1\r\nf 1 2 3")
    (tmp_path / "ok.obj").write_bytes(text.encode())
    check_obj_vertices(tmp_path / "ok.obj")


# ---- the run's seed ----------------------------------------------------------------------
def _no_device(monkeypatch):
    def no_device(*a, **k):
        raise AssertionError("a device was chosen before the seed was checked")
    monkeypatch.setattr("clao.rendering.get_device", no_device)
    monkeypatch.setattr("clao.device.get_device", no_device)
    monkeypatch.setattr("clao.device.select_device", no_device)


@pytest.mark.parametrize("args", [
    ["render", "--size", "8x8", "--seed", "-1"],
    ["sweep", "--size", "8x8", "--seed", "-1"],
    ["tune", "ssao", "--budget-ms", "1", "--seed", "-1"],
])
def test_negative_run_seed_is_refused_before_any_device(args, tmp_path, capsys, monkeypatch):
    _no_device(monkeypatch)
    code, _, err = _run(args + ["--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "--seed" in err and "-1 is out of range" in err, err
    assert not (tmp_path / "o").exists()


def test_sweep_file_seed_names_its_line(tmp_path, capsys, monkeypatch):
    _no_device(monkeypatch)
    f = tmp_path / "s.yaml"
    f.write_text("scenes: [demo]\nsizes: [8x8]\nseed: -3\n")
    code, _, err = _run(["sweep", str(f), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "s.yaml:3" in err and "seed -3" in err, err


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_python_api_seed_is_checked(seed, monkeypatch):
    import clao
    from clao.errors import UserError
    _no_device(monkeypatch)
    with pytest.raises(UserError, match="seed"):
        clao.render("demo", "ssao", size="8x8", seed=seed)


# ---- inputs a stage's parameters need, and input shapes ---------------------------------
GTAO_NO_ALBEDO = """\
nodes:
  gbuffer: {stage: gbuffer.embree}
  gtao:
    stage: ao.gtao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
    params: {multibounce: MB}
outputs: {ao: gtao.ao}
"""


def _no_device_at_all(monkeypatch):
    def no_device(*a, **k):
        raise AssertionError("a device was chosen before the graph was checked")
    monkeypatch.setattr("clao.rendering.get_device", no_device)
    monkeypatch.setattr("clao.device.get_device", no_device)
    monkeypatch.setattr("clao.device.select_device", no_device)


@pytest.mark.parametrize("how", ["validate", "render", "--set"])
def test_multibounce_without_albedo_exit_2_before_any_device(how, tmp_path, capsys,
                                                             monkeypatch):
    _no_device_at_all(monkeypatch)
    g = tmp_path / "g.yaml"
    g.write_text(GTAO_NO_ALBEDO.replace("MB", "false" if how == "--set" else "true"))
    out = tmp_path / "o"
    args = {"validate": ["validate", str(g)],
            "render": ["render", "--graph", str(g), "--size", "8x8", "--out", str(out)],
            "--set": ["render", "--graph", str(g), "--set", "gtao.multibounce=true",
                      "--size", "8x8", "--out", str(out)]}[how]
    code, _, err = _run(args, capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "'gtao'" in err and "multibounce" in err and "'albedo'" in err
    where = "--set gtao.multibounce" if how == "--set" else "g.yaml:6"
    assert where in err and "internal error" not in err
    assert not out.exists()


def _inputs_of(cls, height=6, width=8, odd=None):
    """Images for every input port of `cls`, H x W, except `odd` one column narrower."""
    from clao.core.image import Image
    images = {}
    for port, p in cls.inputs.items():
        w = width - 1 if port == odd else width
        if p.kind == "mip":
            images[port] = Image.from_levels([np.ones((height, w), np.float32)])
        else:
            shape = (height, w, 3) if p.kind == "vec3" else (height, w)
            images[port] = Image.from_host(np.ones(shape, np.float32))
    return images


def _stages_with_inputs(least=1):
    from clao.stages import get_stage, stage_names
    return [n for n in stage_names() if len(get_stage(n).inputs) >= least]


@pytest.mark.parametrize("name", _stages_with_inputs(2))
def test_every_stage_refuses_inputs_of_different_sizes(name):
    """One shared check before every run, whoever calls it: InputShapeError (exit 2) naming
    the port, before any device work (the context has no device at all)."""
    from clao.errors import InputShapeError
    from clao.stages import View, get_stage
    from clao.core.context import RunContext
    cls = get_stage(name)
    odd = list(cls.inputs)[-1]
    ctx = RunContext(device=None, view=View(8, 6, 60.0), node="n")
    with pytest.raises(InputShapeError, match=f"'{odd}'") as info:
        cls().run(ctx, _inputs_of(cls, odd=odd), cls.Params())
    assert info.value.exit_code == 2 and "node 'n'" in str(info.value)


@pytest.mark.parametrize("name", _stages_with_inputs(1))
def test_every_stage_refuses_an_input_of_the_wrong_kind(name):
    from clao.errors import InputShapeError
    from clao.stages import View, get_stage
    from clao.core.context import RunContext
    from clao.core.image import Image
    cls = get_stage(name)
    images = _inputs_of(cls)
    port = list(cls.inputs)[0]
    wrong = (6, 8) if cls.inputs[port].kind == "vec3" else (6, 8, 3)
    images[port] = Image.from_host(np.ones(wrong, np.float32))
    with pytest.raises(InputShapeError, match=f"'{port}'"):
        cls().run(RunContext(device=None, view=View(8, 6, 60.0)), images, cls.Params())


def test_run_stage_mip_levels_that_do_not_halve(device):
    from clao.errors import InputShapeError
    from clao.stages import View, run_stage
    depth = np.ones((8, 8), np.float32)
    with pytest.raises(InputShapeError, match="do not halve"):
        run_stage("ao.sao", {"depth": depth, "mip": [depth, np.ones((3, 3), np.float32)]},
                  View(8, 8, 60.0), device)


@pytest.mark.parametrize("arrays,channel", [
    ({"position": (4, 6, 3), "normal": (4, 5, 3)}, "normal"),
    ({"depth": (4, 6), "mask": (3, 6)}, "mask"),
    ({"depth": (4, 6), "albedo": (4, 6)}, "albedo"),
    ({"position": (4, 6)}, "position"),
])
def test_gbuffer_load_channels_of_other_shapes_before_any_device(arrays, channel, tmp_path,
                                                                 capsys, monkeypatch):
    _no_device_at_all(monkeypatch)
    np.savez(tmp_path / "gb.npz", fov_y=60.0,
             **{k: np.full(shape, 2.0, np.float32) for k, shape in arrays.items()})
    g = _load_graph(tmp_path, "gb.npz")
    code, _, err = _run(["render", "--graph", str(g), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert str(tmp_path / "gb.npz") in err and "g.yaml:2" in err
    assert f"{channel} has shape" in err
    assert not (tmp_path / "o").exists()
