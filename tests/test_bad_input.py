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
