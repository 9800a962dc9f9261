"""`filter.depth_mip` and the "mip" port kind: the downsample against its numpy twin (exact:
it only picks), the chain's shapes, and how the plan's memory estimate, the memory check,
`run_stage`, `--output` and the graph checks handle a MIP chain.

Tolerance: none. The kernel copies one float of the level above per texel, so kernel and
twin must agree bit for bit."""
from __future__ import annotations

import json

import numpy as np
from helpers import PLANE_SCENE, random_depth
import pytest
from conftest import synthetic_gbuffer

import clao
from clao.errors import DeviceMemoryError, GraphError
from clao.graph.plan import make_plan
from clao.graph.spec import graph_from_text, load_graph
from clao.reference.depth_mip import depth_mip_reference
from clao.stages import get_stage
from clao.core.image import Image
from clao.core.ports import Port, mip_shapes
from clao.stages.depth_mip import depth_mip

class TestChainShapes:
    def test_opengl_sizes(self):
        assert mip_shapes(720, 1280) == [(720 >> k, 1280 >> k) for k in range(8)] + \
            [(2, 5), (1, 2), (1, 1)]
        assert mip_shapes(37, 53, 3) == [(37, 53), (18, 26), (9, 13)]
        assert mip_shapes(1, 1, 5) == [(1, 1)]              # stops at 1 x 1
        assert mip_shapes(5, 1) == [(5, 1), (2, 1), (1, 1)]

    def test_port_bytes_count_every_level(self):
        assert Port("scalar").nbytes(10, 4) == 160
        assert Port("vec3").nbytes(10, 4) == 480
        full = sum(h * w for h, w in mip_shapes(4, 10))
        assert Port("mip").nbytes(10, 4) == 4 * full == 4 * (40 + 10 + 2 + 1)
        with pytest.raises(ValueError, match="port kind"):
            Port("tensor")

    def test_image_from_levels(self):
        levels = depth_mip_reference(random_depth(9, 14, 0), 4)
        img = Image.from_levels(levels)
        assert img.is_mip and img.levels == 4 and img.shape == (9, 14)
        assert img.level_offsets == [0, 126, 126 + 28, 126 + 28 + 6]
        assert img.nbytes == 4 * (126 + 28 + 6 + 1)
        with pytest.raises(ValueError, match="do not halve"):
            Image.from_levels([levels[0], levels[2]])


class TestAgainstTwin:
    @pytest.mark.parametrize("shape", [(37, 53), (64, 64), (1, 17), (23, 2), (360, 640)])
    def test_random_depths(self, device, shape):
        d = random_depth(*shape, seed=shape[0])
        got = depth_mip(d, levels=16, device=device)
        want = depth_mip_reference(d, 16)
        assert [g.shape for g in got] == mip_shapes(*shape)
        for k, (g, w) in enumerate(zip(got, want)):
            np.testing.assert_array_equal(g, w.astype(np.float32), err_msg=f"level {k}")

    def test_real_gbuffer(self, device):
        res = clao.render(clao.scene.scene_from_dict(PLANE_SCENE), "sao", device=device,
                          outputs=["gbuffer.depth", "depth_mip.mip"])
        got, d = res.outputs["depth_mip.mip"], res.outputs["gbuffer.depth"]
        assert np.isinf(d).any() and np.isfinite(d).any()
        for g, w in zip(got, depth_mip_reference(d, 6)):
            np.testing.assert_array_equal(g, w.astype(np.float32))

    def test_picks_never_averages(self, device):
        """A depth step of two values stays two values at every level (no invented depth),
        and every texel comes from its own 2 x 2 block (or the clamped edge)."""
        d = np.where(np.arange(40)[None, :] < 17, 2.0, 7.0) * np.ones((30, 1))
        d[:, 30:] = np.inf
        chain = depth_mip(d.astype(np.float32), levels=5, device=device)
        for lvl in chain:
            assert set(np.unique(lvl)) <= {2.0, 7.0, np.inf}
        # rotated grid: (i, j) picks (2i + (j & 1), 2j + (i & 1)) of the level above
        ramp = np.arange(12 * 16, dtype=np.float32).reshape(12, 16)
        l1 = depth_mip(ramp, levels=2, device=device)[1]
        i, j = np.meshgrid(np.arange(6), np.arange(8), indexing="ij")
        np.testing.assert_array_equal(l1, ramp[2 * i + (j & 1), 2 * j + (i & 1)])


class TestPortKindInGraphs:
    def test_kind_checked_on_edges(self):
        text = """
nodes:
  gbuffer: {stage: gbuffer.embree}
  sao: {stage: ao.sao, inputs: {depth: gbuffer.depth, mip: gbuffer.depth}}
outputs: {ao: sao.ao}
"""
        with pytest.raises(GraphError, match="takes a mip image but gbuffer.depth is scalar"):
            graph_from_text(text, "g.yaml")

    def test_plan_peak_counts_the_chain(self, monkeypatch):
        graph = load_graph("sao")
        w, h = 64, 36
        px = 4 * w * h
        chain = 4 * sum(a * b for a, b in mip_shapes(h, w))
        assert get_stage("filter.depth_mip").outputs["mip"].nbytes(w, h) == chain
        # G-buffer (position, normal, albedo: 3 channels; depth, mask) alive at once first;
        # then depth + chain + ao while sao runs
        peak, largest = make_plan(graph, ["ao_raw"]).peak_image_bytes(w, h)
        assert (peak, largest) == (max(11 * px, 2 * px + chain), 3 * px)
        # a chain bigger than the G-buffer decides the peak and the largest buffer
        real = Port.nbytes
        monkeypatch.setattr(Port, "nbytes", lambda self, ww, hh: 50 * real(self, ww, hh)
                            if self.kind == "mip" else real(self, ww, hh))
        peak, largest = make_plan(graph, ["ao_raw"]).peak_image_bytes(w, h)
        assert (peak, largest) == (2 * px + 50 * chain, 50 * chain)

    def test_memory_check_sees_the_chain(self, device, monkeypatch):
        graph = load_graph("sao")
        w, h = 64, 36
        real = Port.nbytes
        monkeypatch.setattr(Port, "nbytes", lambda self, ww, hh: 50 * real(self, ww, hh)
                            if self.kind == "mip" else real(self, ww, hh))
        scene = clao.scene.scene_from_dict(PLANE_SCENE)
        # what the run's memory check counts: images at their peak (the chain at 50x its
        # size) plus the stages' scratch and the scene's triangles
        peak = make_plan(graph, ["ao_raw"]).memory_needed(graph.validated_params(), w, h,
                                                          scene.triangle_count).device
        monkeypatch.setattr(type(device), "memory_limits", lambda self: (peak - 4, 1 << 40))
        with pytest.raises(DeviceMemoryError, match="device memory"):
            clao.render(clao.scene.scene_from_dict(PLANE_SCENE), graph, device=device,
                        size=(w, h), outputs=["ao_raw"])
        monkeypatch.setattr(type(device), "memory_limits", lambda self: (peak, 1 << 40))
        out = clao.render(clao.scene.scene_from_dict(PLANE_SCENE), graph, device=device,
                          size=(w, h), outputs=["ao_raw"])
        assert out.outputs["ao_raw"].shape == (h, w)

    def test_output_writes_npz_and_level_pngs(self, device, tmp_path):
        import imageio.v3 as iio
        res = clao.render(clao.scene.scene_from_dict(PLANE_SCENE), "sao", device=device,
                          outputs=["depth_mip.mip", "ao"], out_dir=tmp_path)
        chain = res.outputs["depth_mip.mip"]
        assert isinstance(chain, list) and len(chain) == 6
        assert not (tmp_path / "depth_mip.mip.npy").exists()
        with np.load(tmp_path / "depth_mip.mip.npz") as npz:
            assert sorted(npz.files) == [f"level{k}" for k in range(6)]
            for k, lvl in enumerate(chain):
                assert npz[f"level{k}"].dtype == np.float32
                np.testing.assert_array_equal(npz[f"level{k}"], lvl)
        report = json.loads((tmp_path / "report.json").read_text())
        files = report["files"]["depth_mip.mip"]
        assert [p.rsplit("/", 1)[-1] for p in files] == \
            ["depth_mip.mip.npz"] + [f"depth_mip.mip.level{k}.png" for k in range(6)]
        lo, hi = report["png_ranges"]["depth_mip.mip"]
        finite = chain[0][np.isfinite(chain[0])]
        assert lo == pytest.approx(float(finite.min())) and hi == pytest.approx(float(finite.max()))
        for k, lvl in enumerate(chain):        # one range for all levels; background black
            png = iio.imread(tmp_path / f"depth_mip.mip.level{k}.png")
            assert png.shape == lvl.shape and png.dtype == np.uint8
            want = np.round(np.clip((np.where(np.isfinite(lvl), lvl, lo) - lo) / (hi - lo),
                                    0, 1) * 255) * np.isfinite(lvl)
            np.testing.assert_array_equal(png, want.astype(np.uint8))
        assert (tmp_path / "ao.npy").exists() and (tmp_path / "ao.png").exists()

    def test_cli_names_the_files(self, tmp_path, capsys):
        from clao.cli import main
        scene = tmp_path / "s.yaml"
        import yaml
        scene.write_text(yaml.safe_dump(PLANE_SCENE))
        rc = main(["render", str(scene), "--graph", "sao", "--out", str(tmp_path / "o"),
                   "--output", "depth_mip.mip", "--device", "cpu"])
        out = capsys.readouterr().out
        assert rc == 0 and "depth_mip.mip.npz" in out and "depth_mip.mip.level5.png" in out
        assert (tmp_path / "o" / "depth_mip.mip.level5.png").exists()

    def test_run_stage_takes_a_chain(self, device):
        from clao.stages.sao import sao
        gb, view = synthetic_gbuffer(40, 24)
        chain = depth_mip(gb["depth"], levels=6, device=device)
        a = sao(gb["depth"], view, mip=chain, seed=1, device=device)
        b = sao(gb["depth"], view, seed=1, device=device)         # the node builds its own
        np.testing.assert_array_equal(a, b)
