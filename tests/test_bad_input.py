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
    (None, "not found"),
    (b"not an npz", "cannot read"),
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
