"""The memory check before a run: device buffers, host copies and declared scratch, against
the memory the host has available now (on a CPU device its buffers are host memory too);
exit 3 before anything is allocated. And streaming: a sweep or render over a sequence of
imported frames never holds more than two frames' G-buffers at once."""
from __future__ import annotations

import numpy as np
import pytest

from clao.cli import main
from clao.device import Device, available_host_memory
from clao.graph.plan import make_plan
from clao.graph.spec import graph_from_text, load_graph

GiB = 1 << 30


def _need(graph, w, h, triangles=0):
    g = load_graph(graph) if isinstance(graph, str) else graph
    return make_plan(g).memory_needed(g.validated_params(), w, h, triangles)


def test_the_issue_sizes_against_a_23_gb_host(monkeypatch, device):
    """16384x16384 on a 23 GB machine (PoCL said 21.5 GiB of device memory) grew past the
    RAM; 16384x8192 ran. The check must refuse the first and let the second through."""
    monkeypatch.setattr("clao.device.available_host_memory", lambda: (23 * 10**9, "test"))
    monkeypatch.setattr(Device, "memory_limits", lambda self: (int(21.5 * GiB), 8 * GiB))
    monkeypatch.setattr(Device, "type", property(lambda self: "CPU"))
    from clao.errors import HostMemoryError
    with pytest.raises(HostMemoryError, match="host memory"):
        device.check_run_memory(_need("ssao", 16384, 16384), "ssao at 16384x16384")
    device.check_run_memory(_need("ssao", 16384, 8192), "ssao at 16384x8192")


def test_host_copies_count_on_a_gpu_too(monkeypatch, device):
    """On a GPU the device buffers are not host memory, but the host copies still are."""
    monkeypatch.setattr(Device, "type", property(lambda self: "GPU"))
    monkeypatch.setattr(Device, "memory_limits", lambda self: (1 << 50, 1 << 50))
    need = _need("ssao", 4096, 4096)
    host = max(need.host, need.host_after)
    assert host < need.host + need.device          # the device's buffers are not counted
    monkeypatch.setattr("clao.device.available_host_memory", lambda: (host, "test"))
    device.check_run_memory(need, "x")
    monkeypatch.setattr("clao.device.available_host_memory", lambda: (host - 1, "test"))
    with pytest.raises(Exception, match="host memory"):
        device.check_run_memory(need, "x")


def test_cli_exits_3_before_any_allocation(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr("clao.device.available_host_memory", lambda: (256 << 20, "test"))

    def no_alloc(*a, **k):
        raise AssertionError("allocated before the memory check")

    monkeypatch.setattr(Device, "empty", no_alloc)
    monkeypatch.setattr(Device, "upload", no_alloc)
    monkeypatch.setattr("clao.embree.embree_scene", no_alloc)
    code = main(["render", "--size", "4096x4096", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 3 and "host memory" in err and "--size" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_declared_scratch_is_counted():
    """ao.rtao allocates origins, world normals and hit counts (36 B a pixel) beyond its
    outputs; the need includes them."""
    from clao.stages import get_stage
    rtao = get_stage("ao.rtao")
    assert rtao.scratch_bytes(None, 100, 10) >= 36 * 1000
    g = load_graph("rtao")
    plan = make_plan(g)
    images, _ = plan.peak_image_bytes(640, 360)
    assert _need(g, 640, 360).device >= images + 36 * 640 * 360


def test_scene_triangles_are_counted():
    assert _need("rtao", 64, 64, 10**6).device - _need("rtao", 64, 64, 0).device >= 10**8


def test_gbuffer_load_is_checked_at_the_file_size(tmp_path, monkeypatch, device):
    """A gbuffer.load graph's images are the file's size, whatever the scene says."""
    import clao
    np.savez(tmp_path / "gb.npz", depth=np.full((30, 40), 2.0, np.float32), fov_y=60.0)
    g = graph_from_text(f"nodes:\n  gbuffer: {{stage: gbuffer.load, params: {{path: "
                        f"'{tmp_path / 'gb.npz'}'}}}}\noutputs: {{m: gbuffer.mask}}\n", "g.yaml")
    seen = {}
    real = Device.check_run_memory

    def spy(self, need, what):
        seen["what"] = what
        return real(self, need, what)

    monkeypatch.setattr(Device, "check_run_memory", spy)
    r = clao.render("demo", graph=g, size=(4000, 3000), device=device)
    assert "40x30" in seen["what"] and r.outputs["m"].shape == (30, 40)


def test_available_host_memory_reads_the_machine():
    available, source = available_host_memory()
    if available is None:
        pytest.skip("no /proc/meminfo or cgroup here")
    assert available > 0 and source


def _frame_tracker(monkeypatch):
    """Wrap gbuffer.load's reader: each frame's arrays are watched through weak references,
    and at every load the number of distinct frames still alive (garbage collected first),
    the one being loaded included, is recorded."""
    import gc
    import weakref
    from clao.stages import gbuffer_load
    real = gbuffer_load.load_gbuffer
    watched: list[tuple[str, weakref.ref]] = []
    seen = {"loads": 0, "most": 0}

    def tracked(path, *args, **kwargs):
        gc.collect()
        alive = {p for p, ref in watched if ref() is not None} | {str(path)}
        seen["most"] = max(seen["most"], len(alive))
        seen["loads"] += 1
        out = real(path, *args, **kwargs)
        gb, _, _, extras = out
        for a in (*gb.values(), *(v for v in extras.values() if v is not None)):
            watched.append((str(path), weakref.ref(a)))
        return out
    monkeypatch.setattr(gbuffer_load, "load_gbuffer", tracked)
    return seen


def _sequence(folder, n: int, device, truth_every: int = 0, motion: bool = False):
    """n copies of the demo's G-buffer at 64x48 as f0000.exr ..., every `truth_every`-th
    with an ao_truth channel (0: none), with zero motion vectors where `motion`."""
    import clao
    from clao.io.export import write_outputs_exr
    ports = ("position", "depth", "normal", "albedo", "mask")
    r = clao.render("demo", size=(64, 48), device=device, outputs=[f"gbuffer.{p}" for p in ports])
    gb = {p: r.outputs[f"gbuffer.{p}"] for p in ports}
    if motion:
        gb["motion"] = np.zeros((48, 64, 2), np.float32)
    folder.mkdir()
    for k in range(n):
        truth = np.full((48, 64), 0.5, np.float32) if truth_every and k % truth_every == 0 \
            else None
        write_outputs_exr(folder, {}, {}, gb, r.view.fov_y, reference=truth)
        (folder / "outputs.exr").rename(folder / f"f{k:04d}.exr")


def test_imported_sweep_streams_frames(tmp_path, monkeypatch, capsys, device):
    """A sweep over 4 imported frames (two against ao_truth, two against the
    screen-space reference, each computed on its frame) holds at most two frames'
    G-buffers at any load: a row keeps nothing of its frame."""
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    _sequence(tmp_path / "seq", 4, device, truth_every=2)
    seen = _frame_tracker(monkeypatch)
    code = main(["sweep", "--gbuffer", str(tmp_path / "seq" / "f%04d.exr"), "--graph", "gtao",
                 "--grid", "gtao.quality=high", "--device", device.info()["name"],
                 "--runs", "5", "--out", str(tmp_path / "sw"), "--no-progress"])
    assert code == 0, capsys.readouterr().err
    assert seen["loads"] >= 4 and seen["most"] <= 2, seen


def test_imported_render_streams_frames_with_temporal_state(tmp_path, monkeypatch, capsys,
                                                            device):
    """`render --gbuffer PATTERN` through a temporal graph: the history carried from frame
    to frame is the filter's own state, not the frames, so at most two frames' G-buffers
    are alive at any load."""
    _sequence(tmp_path / "seq", 4, device, motion=True)    # zero motion: a still camera
    seen = _frame_tracker(monkeypatch)
    code = main(["render", "--gbuffer", str(tmp_path / "seq" / "f%04d.exr"), "--graph",
                 "gtao_temporal", "--device", device.info()["name"], "--out",
                 str(tmp_path / "out"), "--output", "history_length", "--no-progress"])
    assert code == 0, capsys.readouterr().err
    last = np.load(tmp_path / "out" / "frames" / "0003" / "history_length.npy")
    assert last.max() == 4                      # the state did carry over
    assert seen["loads"] == 4 and seen["most"] <= 2, seen
