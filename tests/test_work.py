"""The work each stage states (`Stage.work`), the device peaks (`clao.core.work`) and the
bound `clao bench` prints beside each stage."""
from __future__ import annotations

import json
import math

import pytest

from clao.cli import main
from clao.core.ports import mip_shapes
from clao.core.work import Peaks, Work, bound_of, device_peaks, per_pixel_work
from clao.stages import get_stage, load_builtins

PORT_BYTES = {"scalar": 4, "vec3": 12}


def _builtin(name):
    return next(c for c in load_builtins() if c.name == name)


def test_every_device_stage_states_its_work():
    """Every stage that runs kernels says what it asks of the device; host stages do not."""
    for cls in load_builtins():
        if cls.name == "gbuffer.load":     # needs a file to have parameters; host upload
            continue
        work = cls.work(cls.Params(), 64, 48)
        if cls.on_host:
            assert work is None, cls.name
            continue
        assert isinstance(work, Work), cls.name
        assert work.pixels == 64 * 48
        for v in work.per_pixel().values():
            assert math.isfinite(v) and v >= 0, cls.name
        assert work.bytes_streamed > 0 and work.flops >= 0


@pytest.mark.parametrize("name", ["ao.ssao", "ao.gtao", "ao.hbao", "ao.vbao", "ao.sao",
                                  "filter.bilateral", "filter.hbao_blur", "filter.sao_blur",
                                  "filter.xegtao_denoise", "shade.blinn_phong"])
def test_streamed_bytes_are_the_ports(name):
    """A one-pass stage streams each required per-pixel input once and writes each output
    once: its bytes per pixel are the sum of its ports' (a MIP input is read by taps)."""
    cls = _builtin(name)
    ports = [p for p in cls.inputs.values() if not p.optional and p.kind != "mip"] + \
        [p for k, p in cls.outputs.items() if not p.optional and k != "bent_normal"]
    expect = sum(PORT_BYTES[p.kind] for p in ports)
    connected = {k for k, p in cls.inputs.items() if not p.optional}
    assert cls.work(cls.Params(), 32, 16, None, connected).per_pixel()["bytes_per_pixel"] \
        == expect


def test_optional_ports_add_their_bytes():
    sao = get_stage("ao.sao")
    without = sao.work(sao.Params(), 8, 8, None, {"depth", "mip"}).per_pixel()
    with_n = sao.work(sao.Params(), 8, 8, None, {"depth", "mip", "normal"}).per_pixel()
    assert with_n["bytes_per_pixel"] - without["bytes_per_pixel"] == 12
    assert without["flops_per_pixel"] > with_n["flops_per_pixel"]     # normals rebuilt
    gtao = get_stage("ao.gtao")
    base = gtao.work(gtao.Params(), 8, 8).per_pixel()["bytes_per_pixel"]
    both = gtao.work(gtao.Params(multibounce=True, bent_normal=True), 8, 8).per_pixel()
    assert both["bytes_per_pixel"] == base + 24


@pytest.mark.parametrize("name,sides", [("ao.gtao", 2), ("ao.vbao", 2), ("ao.hbao", 1)])
@pytest.mark.parametrize("quality", ["low", "medium", "high", "ultra"])
def test_slice_taps(name, sides, quality):
    """Slice methods: SIDES x slices x steps taps a pixel (GTAO and VBAO two sides a slice,
    HBAO one a direction), each 16 B (depth and normal), for every preset and override;
    the FLOPs grow by the per-tap count with each extra step."""
    cls = _builtin(name)
    count_name = cls.Params.COUNT
    params = cls.Params(quality=quality)
    count, steps = cls.Params.PRESETS[quality]
    pp = cls.work(params, 20, 10).per_pixel()
    assert pp["taps_per_pixel"] == sides * count * steps
    assert pp["tap_bytes_per_pixel"] == 16 * sides * count * steps
    more = cls.Params(quality=quality, steps=steps + 1, **{count_name: count})
    pp2 = cls.work(more, 20, 10).per_pixel()
    assert pp2["taps_per_pixel"] == sides * count * (steps + 1)
    assert pp2["flops_per_pixel"] - pp["flops_per_pixel"] == \
        pytest.approx(sides * count * cls.FLOPS_PER_TAP)


@pytest.mark.parametrize("samples", [1, 8, 32, 100])
def test_ssao_taps_are_samples(samples):
    cls = get_stage("ao.ssao")
    near = cls.work(cls.Params(samples=samples, depth_test="nearest"), 16, 8).per_pixel()
    grad = cls.work(cls.Params(samples=samples), 16, 8).per_pixel()      # the default
    plane = cls.work(cls.Params(samples=samples, depth_test="plane"), 16, 8).per_pixel()
    assert near["taps_per_pixel"] == grad["taps_per_pixel"] == plane["taps_per_pixel"] \
        == samples
    assert near["tap_bytes_per_pixel"] == grad["tap_bytes_per_pixel"] == 4 * samples  # depth
    assert plane["tap_bytes_per_pixel"] == 28 * samples      # depth, position, normal
    assert plane["flops_per_pixel"] > near["flops_per_pixel"]
    assert grad["flops_per_pixel"] > near["flops_per_pixel"]


def test_sao_taps_are_its_tap_count():
    cls = get_stage("ao.sao")
    for preset, n in (("low", 8), ("medium", 16), ("high", 32)):
        assert cls.work(cls.Params(preset=preset), 16, 8).per_pixel()["taps_per_pixel"] == n
    assert cls.work(cls.Params(samples=11), 16, 8).per_pixel()["taps_per_pixel"] == 11


def test_ssrt_and_raycast_count_their_rays():
    ssrt = get_stage("ao.ssrt")
    for quality, n in (("low", 8), ("medium", 16), ("ultra", 64)):
        w = ssrt.work(ssrt.Params(quality=quality), 16, 8)
        assert w.per_pixel()["taps_per_pixel"] == n and "not counted" in w.note
    assert ssrt.work(ssrt.Params(rays=5), 16, 8).per_pixel()["taps_per_pixel"] == 5
    rc = get_stage("gbuffer.raycast")
    one = rc.work(rc.Params(), 16, 8).per_pixel()
    two = rc.work(rc.Params(layers=2), 16, 8).per_pixel()
    assert (one["taps_per_pixel"], two["taps_per_pixel"]) == (1, 2)
    assert two["bytes_per_pixel"] - one["bytes_per_pixel"] == 12 + 12 + 4   # layer 2


def test_blurs_have_no_scattered_taps_and_flops_grow_with_radius():
    for name in ("filter.bilateral", "filter.hbao_blur", "filter.sao_blur"):
        cls = get_stage(name)
        a = cls.work(cls.Params(radius=2), 16, 8)
        b = cls.work(cls.Params(radius=5), 16, 8)
        assert a.taps == b.taps == 0 and "coherent" in a.note
        assert b.flops > a.flops


@pytest.mark.parametrize("w,h,levels", [(64, 48, 5), (17, 9, 3), (8, 8, 16)])
@pytest.mark.parametrize("reduce", ["pick", "min"])
def test_depth_mip_reads_each_level_once(w, h, levels, reduce):
    """Level 0 copied; each further level reads the one above once and writes its texels
    (counted here by walking the levels: (H >> k) x (W >> k), at least 1, until 1 x 1)."""
    cls = get_stage("filter.depth_mip")
    sizes, k = [h * w], 1
    while k < levels and (max(1, h >> (k - 1)), max(1, w >> (k - 1))) != (1, 1):
        sizes.append(max(1, h >> k) * max(1, w >> k))
        k += 1
    assert sizes == [a * b for a, b in mip_shapes(h, w, levels)]
    work = cls.work(cls.Params(levels=levels, reduce=reduce), w, h)
    assert work.taps == 0
    assert work.bytes_streamed == 8 * w * h + 4 * (sum(sizes[:-1]) + sum(sizes[1:]))
    assert work.flops == (3 * sum(sizes[1:]) if reduce == "min" else 0)


def test_rtao_rays_and_batches():
    cls = get_stage("ao.rtao")
    work = cls.work(cls.Params(samples=16, batch=4), 10, 10)
    pp = work.per_pixel()
    assert pp["taps_per_pixel"] == 16 and "traversal" in work.note
    assert pp["bytes_per_pixel"] == 28 + 32 + 40 * 4 + 16       # four batches


def test_blinn_phong_flops_grow_with_the_scenes_lights():
    from clao.scene import load_scene
    cls = get_stage("shade.blinn_phong")
    scene = load_scene("demo")
    from clao.stages.blinn_phong import scene_lights
    n = len(scene_lights(scene))
    work = cls.work(cls.Params(), 8, 8, scene).per_pixel()
    assert work["flops_per_pixel"] == 30 + 60 * n


def test_bound_takes_the_largest_term():
    peaks = Peaks(bandwidth=100e9, gather_rate=10e9, fma_rate=1e12)
    w = per_pixel_work(1000, 1000, streamed=32, taps=10, flops_per_pixel=100)
    ms, by = bound_of(w, peaks)
    # bytes 32e6 / 100e9 = 0.32 ms; taps 1e7 / 1e10 = 1 ms; flops 1e8 / 1e12 = 0.1 ms
    assert by == "taps" and ms == pytest.approx(1.0)
    ms, by = bound_of(per_pixel_work(1000, 1000, streamed=32, flops_per_pixel=1e4), peaks)
    assert by == "flops" and ms == pytest.approx(10.0)
    ms, by = bound_of(per_pixel_work(1000, 1000, streamed=32), peaks)
    assert by == "bytes" and ms == pytest.approx(0.32)


def test_peaks_positive_finite_and_cached(device, tmp_path, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    import clao.core.work as work_mod
    monkeypatch.setattr(work_mod, "_MEMO", {})
    peaks, cached = device_peaks(device)
    print(f"{device.describe()}: {peaks.bandwidth / 1e9:.1f} GB/s, "
          f"{peaks.gather_rate / 1e9:.2f} G taps/s, {peaks.fma_rate / 1e9:.1f} GFLOP/s, "
          f"measured in {peaks.seconds:.2f} s")
    assert not cached
    for v in (peaks.bandwidth, peaks.gather_rate, peaks.fma_rate):
        assert math.isfinite(v) and v > 0
    data = json.loads((tmp_path / "cache" / "device_peaks.json").read_text())
    assert len(data) == 1 and next(iter(data.values()))["bandwidth"] == peaks.bandwidth
    monkeypatch.setattr(work_mod, "_MEMO", {})          # a new process: read from the file
    again, cached = device_peaks(device)
    assert cached and again.bandwidth == peaks.bandwidth and \
        again.fma_rate == peaks.fma_rate
    # a corrupt cache entry is measured again, not trusted
    key = next(iter(data))
    data[key]["fma_rate"] = -1.0
    (tmp_path / "cache" / "device_peaks.json").write_text(json.dumps(data))
    monkeypatch.setattr(work_mod, "_MEMO", {})
    fresh, cached = device_peaks(device)
    assert not cached and fresh.fma_rate > 0


def test_bench_prints_the_bound(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "b"
    assert main(["bench", "demo", "--graph", "ssao", "--size", "32x16", "--runs", "2",
                 "--set", "ssao.samples=8", "--devices", "cpu", "--out", str(out),
                 ]) == 0
    text = capsys.readouterr().out
    for col in ("taps/px", "B/px", "bound ms", "set by", "of bound", "peaks:"):
        assert col in text
    rows = json.loads((out / "bench.json").read_text())
    ssao = next(r for r in rows if r["node"] == "ssao")
    assert ssao["taps_per_pixel"] == 8 and ssao["bytes_per_pixel"] == 32
    pk = ssao["peaks"]
    terms = {"bytes": ssao["bytes_per_pixel"] * ssao["pixels"] / pk["bandwidth_bytes_per_s"],
             "taps": ssao["taps_per_pixel"] * ssao["pixels"] / pk["gather_taps_per_s"],
             "flops": ssao["flops_per_pixel"] * ssao["pixels"] / pk["fma_flops_per_s"]}
    assert ssao["bound_by"] == max(terms, key=terms.get)
    assert ssao["bound_ms"] == pytest.approx(1e3 * max(terms.values()))
    assert ssao["fraction_of_bound"] == pytest.approx(ssao["bound_ms"] / ssao["median_ms"])
    gb = next(r for r in rows if r["node"] == "gbuffer")        # a host stage: no bound
    assert gb["bound_ms"] is None and gb["taps_per_pixel"] is None


def test_sweep_work_columns():
    """Sweep rows carry the timed nodes' work together (device-independent)."""
    from clao.evidence.jobs import timed_work
    from clao.evidence.sweep import CSV_COLUMNS
    from clao.graph.spec import load_graph
    from clao.scene import load_scene
    assert "taps_per_pixel" in CSV_COLUMNS and "bytes_per_pixel" in CSV_COLUMNS
    graph = load_graph("ssao")
    scene = load_scene("demo")
    params = graph.validated_params({"ssao.samples": 12}, scene=scene)
    cols = timed_work(graph, params, ["ssao", "blur_x", "blur_y"], (40, 30), scene)
    assert cols["taps_per_pixel"] == 12
    assert cols["bytes_per_pixel"] == 32 + 12 + 12
    sao = load_graph("sao")
    params = sao.validated_params({}, scene=scene)
    cols = timed_work(sao, params, ["depth_mip", "sao"], (40, 30), scene)
    levels = [a * b for a, b in mip_shapes(30, 40, 6)]
    assert cols["taps_per_pixel"] == 16
    assert cols["bytes_per_pixel"] == pytest.approx(
        8 + 4 * (sum(levels[:-1]) + sum(levels[1:])) / 1200 + 8)
    assert timed_work(graph, params, ["gbuffer"], (40, 30), scene)["taps_per_pixel"] is None
