"""Half resolution: `gbuffer.downsample` (a depth-aware pick, exact against its twin, never
an average) and `filter.upsample` (joint bilateral, against its float64 twin), on random
and real G-buffers; the `gtao_half` graph against full-resolution GTAO."""
from __future__ import annotations

import numpy as np
import pytest

import clao
from clao.reference.downsample import downsample_reference, half_size
from clao.reference.upsample import upsample_reference
from clao.stages.downsample import downsample
from clao.stages.upsample import upsample

from seeds import get_seed, seed_note

UP_TOL = 1e-5        # float32 kernel vs float64 twin of a weighted mean of values in [0, 1]


def _odd_gbuffer(seed):
    """The synthetic G-buffer at an odd size, with random motion and depth noise."""
    from conftest import synthetic_gbuffer
    g, view = synthetic_gbuffer(47, 31)
    rng = np.random.default_rng(seed)
    g["motion"] = rng.uniform(-4, 4, g["depth"].shape + (2,)).astype(np.float32)
    g["depth"] = np.where(np.isfinite(g["depth"]),
                          g["depth"] * rng.uniform(0.9, 1.1, g["depth"].shape),
                          np.inf).astype(np.float32)
    return g, view


class TestDownsample:
    @pytest.mark.parametrize("pick", ["auto", "checkerboard", "nearest", "farthest"])
    def test_matches_twin_exactly(self, device, pick):
        seed = get_seed()
        g, _ = _odd_gbuffer(seed)
        got = downsample(g["position"], g["normal"], g["depth"], g["mask"],
                         albedo=g["albedo"], motion=g["motion"], device=device, pick=pick)
        want = downsample_reference(g, pick)
        assert set(got) == set(want)
        hw, hh = half_size(47, 31)
        for k in want:
            assert got[k].shape[:2] == (hh, hw)
            assert np.array_equal(got[k], want[k].astype(np.float32)), f"{k} {seed_note(seed)}"

    def test_picks_never_average(self, device):
        """Every half pixel's depth is one of its 2x2's depths, and its position, normal and
        albedo come from that same pixel."""
        g, _ = _odd_gbuffer(get_seed())
        got = downsample(g["position"], g["normal"], g["depth"], g["mask"],
                         albedo=g["albedo"], device=device)
        h, w = g["depth"].shape
        for i in range(got["depth"].shape[0]):
            for j in range(got["depth"].shape[1]):
                taps = [(a, b) for a in (2 * i, 2 * i + 1) for b in (2 * j, 2 * j + 1)
                        if a < h and b < w]
                src = [t for t in taps if g["depth"][t] == got["depth"][i, j]
                       and np.array_equal(g["position"][t], got["position"][i, j])
                       and np.array_equal(g["normal"][t], got["normal"][i, j])]
                assert src, (i, j)

    def test_checkerboard_keeps_both_sides_of_an_edge(self, device):
        g, _ = _odd_gbuffer(get_seed())
        got = downsample(g["position"], g["normal"], g["depth"], g["mask"], device=device,
                         pick="checkerboard")
        d = got["depth"]
        ii, jj = np.indices(d.shape)
        fg = np.isfinite(d)
        near = downsample(g["position"], g["normal"], g["depth"], g["mask"],
                          device=device, pick="nearest")["depth"]
        even = ((ii + jj) % 2 == 0) & fg
        assert np.array_equal(d[even], near[even])
        assert np.all(d[~even & fg] >= near[~even & fg])


    def test_auto_keeps_a_plane_on_a_regular_grid(self, device):
        """On the floor and the sphere (smooth 2x2s) auto takes the top-left pixel; across
        the silhouette it takes the checkerboard's pick."""
        from conftest import synthetic_gbuffer
        from clao.reference.downsample import pick_indices
        g, _ = synthetic_gbuffer(64, 48)
        idx = pick_indices(g["depth"], "auto", 0.02, g["position"], g["normal"])
        chk = pick_indices(g["depth"], "checkerboard")
        ii, jj = np.indices(idx.shape)
        top_left = idx == (2 * ii) * 64 + 2 * jj
        floor = (g["normal"][::2, ::2, 1] > 0.999) & np.isfinite(g["depth"][::2, ::2])
        interior = floor.copy()
        interior[1:-1, 1:-1] &= floor[:-2, 1:-1] & floor[2:, 1:-1] & floor[1:-1, :-2] & \
            floor[1:-1, 2:]
        assert top_left[interior[:idx.shape[0], :idx.shape[1]]].mean() > 0.95
        assert np.array_equal(idx[~top_left], chk[~top_left])
        got = downsample(g["position"], g["normal"], g["depth"], g["mask"], device=device)
        assert np.array_equal(got["depth"], g["depth"].ravel()[idx])


class TestUpsample:
    def test_matches_twin(self, device):
        seed = get_seed()
        rng = np.random.default_rng(seed)
        g, _ = _odd_gbuffer(seed)
        low = downsample_reference(g)
        src = rng.uniform(0, 1, low["depth"].shape).astype(np.float32)
        got = upsample(src, low["depth"], low["normal"], g["depth"], g["normal"],
                       device=device, depth_sigma=0.05, normal_power=8)
        want = upsample_reference(src, low["depth"], low["normal"], g["depth"], g["normal"])
        err = np.abs(got - want).max()
        assert err < UP_TOL, f"max |diff| {err} {seed_note(seed)}"
        assert np.all(got[g["mask"] == 0] == 1)

    @pytest.mark.parametrize("pixels_per_item", [1, 8])
    def test_both_schedules_match_twin(self, device, pixels_per_item):
        """One full pixel a work-item and eight in float8 lanes, on an odd size (47x31, not
        a multiple of 8) with background."""
        from clao.core.runner import run_stage_class
        from clao.stages.upsample import Upsample
        seed = get_seed()
        rng = np.random.default_rng(seed)
        g, _ = _odd_gbuffer(seed)
        low = downsample_reference(g)
        src = rng.uniform(0, 1, low["depth"].shape).astype(np.float32)
        out = run_stage_class(Upsample, {"src": src, "depth_low": low["depth"],
                                         "normal_low": low["normal"], "depth": g["depth"],
                                         "normal": g["normal"]}, None, device,
                              pixels_per_item=pixels_per_item)
        assert out["_schedule"]["pixels_per_item"] == pixels_per_item
        want = upsample_reference(src, low["depth"], low["normal"], g["depth"], g["normal"])
        err = np.abs(out["out"] - want).max()
        assert err < UP_TOL, f"max |diff| {err} {seed_note(seed)}"
        assert np.all(out["out"][g["mask"] == 0] == 1)

    def test_constant_stays_constant_and_edges_do_not_bleed(self, device):
        from conftest import synthetic_gbuffer
        g, _ = synthetic_gbuffer(64, 48)
        low = downsample_reference(g)
        c = np.full(low["depth"].shape, 0.6, np.float32)
        out = upsample(c, low["depth"], low["normal"], g["depth"], g["normal"], device=device)
        fg = g["mask"] > 0
        np.testing.assert_allclose(out[fg], 0.6, atol=1e-6)
        # AO 0 on the sphere's low pixels, 1 on the floor's: the full-resolution floor next
        # to the sphere's silhouette stays near 1 (depth and normal weights cut it off)
        sphere = (low["normal"][..., 1] < 0.99) & np.isfinite(low["depth"])
        src = np.where(sphere, 0.0, 1.0).astype(np.float32)
        out = upsample(src, low["depth"], low["normal"], g["depth"], g["normal"], device=device)
        floor = (g["normal"][..., 1] > 0.999) & fg
        bilinear_like = upsample(src, low["depth"], low["normal"], g["depth"], g["normal"],
                                 device=device, depth_sigma=10, normal_power=0)
        assert out[floor].mean() > bilinear_like[floor].mean()
        assert out[floor].min() > 0.5

    def test_real_bunny(self, device, shared_scenes):
        from clao.scene import load_scene
        scene = load_scene(shared_scenes / "stanford-bunny.obj")
        r = clao.render(scene, "gtao", device="cpu", size=(64, 48),
                        outputs=["gbuffer.position", "gbuffer.normal", "gbuffer.depth",
                                 "gbuffer.mask", "ao"])
        g = {k.split(".")[-1]: v for k, v in r.outputs.items() if k.startswith("gbuffer.")}
        got = downsample(g["position"], g["normal"], g["depth"], g["mask"], device=device)
        want = downsample_reference(g)
        for k in want:
            assert np.array_equal(got[k], want[k])
        src = got["depth"].copy()
        src = np.where(np.isfinite(src), (src - np.nanmin(src[np.isfinite(src)])) % 1.0, 1.0)
        src = src.astype(np.float32)
        up = upsample(src, got["depth"], got["normal"], g["depth"], g["normal"], device=device)
        ref = upsample_reference(src, got["depth"], got["normal"], g["depth"], g["normal"])
        assert np.abs(up - ref).max() < UP_TOL


class TestHalfGraph:
    def test_gtao_half_is_close_to_full_resolution(self):
        full = clao.render("demo", "gtao", device="cpu", size=(128, 72), outputs=["ao"])
        half = clao.render("demo", "gtao_half", device="cpu", size=(128, 72),
                           outputs=["ao", "ao_half"])
        assert half.outputs["ao"].shape == (72, 128)
        assert half.outputs["ao_half"].shape == (36, 64)
        assert np.abs(half.outputs["ao"] - full.outputs["ao"]).mean() < 0.04
        st = {s["node"]: s for s in half.report["stages"]}
        assert st["gtao"]["device_ms"] > 0 and "upsample" in st
