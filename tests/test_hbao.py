"""`ao.hbao` and `filter.hbao_blur`: presets, float64 twins, invariants, ordering and
convergence to `ao.rtao` with `weighting: uniform`, on every OpenCL device.

Twin tolerance as for GTAO (test_gtao): at most 1% of pixels differ by more than 1e-4,
none by more than 2/directions (a tap flipping across a pixel edge or the radius cut).

Convergence: HBAO with W = 1, no angle bias and fine sampling measures the
occluded solid angle of a height field, so it matches `ao.rtao` `weighting: uniform`
(max_distance = radius) over the floor pixels whose search disc is on screen:
|mean error| <= 0.01, mean absolute error <= 0.02.
"""
from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_gbuffer
from seeds import get_seed, seed_note
from pydantic import ValidationError
from slicecases import floor_pixels, on_screen, open_floor, render_nodes, slot, \
    slot_from_above, wall
from helpers import odd_width_images, random_gbuffer

import clao
from clao.reference.hbao import hbao_reference
from clao.reference.hbao_blur import hbao_blur_reference, spatial_weights
from clao.stages import get_stage
from clao.core.params import param_roles, tuning_space
from clao.stages.hbao import HBAO, PRESETS, HBAOParams, hbao
from clao.stages.hbao_blur import HBAOBlurParams, hbao_blur


def run(device, gb, view, **params):
    return hbao(gb["position"], gb["normal"], gb["depth"], view, device=device, **params)


def reference(gb, view, seed, radius=0.5, angle_bias=0.1, falloff=True, **kw):
    ndir, steps = HBAOParams(**kw).slice_steps()
    dirs, jitter = HBAO.noise_tables(ndir, seed)
    return hbao_reference(gb["position"], gb["normal"], gb["depth"], view, dirs, jitter,
                          radius, steps=steps, angle_bias=angle_bias, falloff=falloff)


def assert_close(ao, ref, directions, note=""):
    diff = np.abs(ao.astype(np.float64) - ref)
    assert (diff > 1e-4).mean() <= 0.01, f"{(diff > 1e-4).sum()} pixels differ > 1e-4 {note}"
    assert diff.max() <= 2.0 / directions + 1e-6, f"max diff {diff.max()} {note}"


class TestHBAOParams:
    def test_registered_and_presets(self):
        cls = get_stage("ao.hbao")
        assert set(cls.inputs) == {"position", "normal", "depth", "mip"}
        assert cls.inputs["mip"].optional and set(cls.outputs) == {"ao"}
        assert [HBAO.taps_per_pixel(*PRESETS[q]) for q in ("low", "medium", "high", "ultra")] \
            == [8, 16, 32, 64]
        assert HBAOParams(quality="high", steps=7).slice_steps() == (2, 7)
        # from HBAO's front over bench/suite.yaml (hbao.py says how)
        assert PRESETS == {"low": (2, 4), "medium": (2, 8), "high": (2, 16), "ultra": (4, 16)}

    def test_roles(self):
        assert param_roles(HBAOParams) == {"radius": "ao_radius", "seed": "seed"}
        assert {"angle_bias", "falloff", "quality"} <= set(tuning_space(HBAOParams))

    @pytest.mark.parametrize("bad", [{"radius": 0.0}, {"directions": 0}, {"steps": 0},
                                     {"angle_bias": -0.1}, {"angle_bias": 2.0}, {"x": 1}])
    def test_rejected(self, bad):
        with pytest.raises(ValidationError):
            HBAOParams(**bad)


class TestHBAOReference:
    def test_synthetic_and_range(self, device):
        gb, view = synthetic_gbuffer()
        ao = run(device, gb, view, seed=7)
        assert ao.shape == (32, 48) and ao.dtype == np.float32 and np.isfinite(ao).all()
        assert ao.min() >= 0 and ao.max() <= 1 and (ao[gb["mask"] == 0] == 1).all()
        assert ao[gb["mask"] == 1].min() < 0.9
        assert_close(ao, reference(gb, view, 7), 4)

    @pytest.mark.parametrize("kw", [dict(quality="low"),
                                    dict(directions=5, steps=7, falloff=False, angle_bias=0.0),
                                    dict(quality="ultra", radius=1.5, angle_bias=0.3)])
    def test_random_gbuffer(self, device, kw):
        seed = get_seed()
        gb, view = random_gbuffer(seed=seed)
        ao = run(device, gb, view, seed=11, **kw)
        assert_close(ao, reference(gb, view, 11, **kw),
                     HBAOParams(**kw).slice_steps()[0], note=seed_note(seed))
        assert (ao[gb["mask"] == 0] == 1.0).all()


class TestHBAOInvariants:
    def test_bias_and_falloff_only_brighten(self, device):
        gb, view = synthetic_gbuffer()
        base = run(device, gb, view, seed=1, falloff=False, angle_bias=0.0)
        assert (run(device, gb, view, seed=1, falloff=True, angle_bias=0.0) >= base - 1e-5).all()
        assert (run(device, gb, view, seed=1, falloff=False, angle_bias=0.3) >= base - 1e-5).all()

    def test_degenerate_normals_finite(self, device):
        gb, view = synthetic_gbuffer()
        fg = np.argwhere(gb["mask"] == 1)
        gb["normal"][tuple(fg[::3].T)] = 0.0
        gb["normal"][tuple(fg[1::7].T)] = np.nan
        ao = run(device, gb, view, seed=1)
        assert np.isfinite(ao).all() and ao.min() >= 0.0 and ao.max() <= 1.0

    def test_open_floor_mean(self, device):
        o = render_nodes(open_floor(), device, {"hbao": ("ao.hbao", {"radius": 0.5})}, (64, 40))
        sel = floor_pixels(o)
        assert abs(o["hbao"][sel].mean() - 1.0) <= 0.02
        assert (o["hbao"][~o["mask"]] == 1.0).all()

    def test_ordering(self, device):
        means = []
        for h in (0.4, 0.8):
            o = render_nodes(slot(1.0, h, [0.5, 2.5, 1.5], [0.5, 0, 0]), device,
                             {"hbao": ("ao.hbao", {"radius": 1.0, "quality": "high"})}, (48, 48))
            x = o["p"][..., 0]
            means.append(o["hbao"][floor_pixels(o) & (x > 0.05) & (x < 0.95)].mean())
        assert means[1] < means[0] - 0.02
        o = render_nodes(wall(), device, {"hbao": ("ao.hbao", {"radius": 1.0,
                                                                "quality": "high"})}, (48, 48))
        sel, x = floor_pixels(o), o["p"][..., 0]
        near = o["hbao"][sel & (x > 0.02) & (x < 0.3)].mean()
        far = o["hbao"][sel & (x > 1.5)].mean()
        assert near < far - 0.02


class TestHBAOConvergence:
    @pytest.mark.parametrize("case", ["slot", "wall"])
    def test_converges_to_uniform_rtao(self, device, case):
        scene, radius, fov = {"slot": (slot_from_above(), 0.75, 50.0),
                              "wall": (wall(), 0.5, 60.0)}[case]
        o = render_nodes(scene, device, {
            "hbao": ("ao.hbao", {"directions": 32, "steps": 64, "falloff": "false",
                                 "angle_bias": 0.0, "radius": radius}),
            "rtao": ("ao.rtao", {"samples": 1024, "max_distance": radius,
                                 "weighting": "uniform"})}, (64, 64))
        sel = floor_pixels(o) & on_screen(o, radius, fov)
        assert sel.sum() >= 200 and o["rtao"][sel].min() < 0.8
        err = o["hbao"][sel].astype(np.float64) - o["rtao"][sel]
        print(f"{case}: {sel.sum()} px, mean error {err.mean():+.4f}, "
              f"MAE {np.abs(err).mean():.4f}")
        assert abs(err.mean()) <= 0.01 and np.abs(err).mean() <= 0.02


class TestHBAOBlur:
    def test_weights(self):
        w = spatial_weights(4)
        assert w[0] == 1.0 and np.all(np.diff(w) < 0)
        assert w[4] == pytest.approx(2 ** (-16 / (2 * 2.5 ** 2)))

    @pytest.mark.parametrize("axis", ["x", "y"])
    @pytest.mark.parametrize("radius,sharpness", [(4, 16.0), (2, 200.0), (1, 0.0)])
    def test_against_twin(self, device, axis, radius, sharpness):
        gb, _ = random_gbuffer(seed=2)
        src = np.random.default_rng(3).random(gb["depth"].shape).astype(np.float32)
        out = hbao_blur(src, gb["depth"], axis=axis, radius=radius, sharpness=sharpness,
                        device=device)
        ref = hbao_blur_reference(src, gb["depth"], axis, radius, sharpness)
        np.testing.assert_allclose(out, ref, atol=2e-5)
        bg = ~np.isfinite(gb["depth"])
        assert (out[bg] == src[bg]).all()

    @pytest.mark.parametrize("pixels_per_item", [1, 8])
    def test_lanes_against_twin_at_odd_widths(self, device, pixels_per_item):
        """Both schedules (one pixel a work-item, eight in float8 lanes), both axes, on
        widths that are not multiples of 8, with background holes (seed 12, printed)."""
        from clao.core.runner import run_stage_class
        from clao.stages.hbao_blur import HBAOBlur
        for w, h, depth, src in odd_width_images(12):
            for axis in ("x", "y"):
                out = run_stage_class(HBAOBlur, {"src": src, "depth": depth}, None, device,
                                      axis=axis, radius=4, sharpness=16.0,
                                      pixels_per_item=pixels_per_item)
                assert out["_schedule"]["pixels_per_item"] == pixels_per_item
                ref = hbao_blur_reference(src, depth, axis, 4, 16.0)
                np.testing.assert_allclose(out["out"], ref, atol=2e-5, err_msg=f"{w}x{h} {axis}")

    def test_uniform_stays_and_radius0_copies(self, device):
        gb, _ = random_gbuffer(seed=4)
        ones = np.full(gb["depth"].shape, 0.7, np.float32)
        np.testing.assert_allclose(hbao_blur(ones, gb["depth"], device=device), 0.7, atol=1e-6)
        src = np.random.default_rng(0).random(gb["depth"].shape).astype(np.float32)
        np.testing.assert_array_equal(hbao_blur(src, gb["depth"], radius=0, device=device), src)

    def test_params(self):
        with pytest.raises(ValidationError):
            HBAOBlurParams(radius=-1)


class TestHBAOGraph:
    def test_packaged_graph(self, device):
        r = clao.render("demo", graph="hbao", device=device, size=(64, 36),
                        outputs=["ao", "ao_raw", "image"], seed=0)
        for k in ("ao", "ao_raw"):
            a = r.outputs[k]
            assert np.isfinite(a).all() and a.min() >= 0 and a.max() <= 1
        assert r.outputs["image"].shape == (36, 64, 3)
        assert [s["node"] for s in r.report["stages"]][:4] == ["gbuffer", "hbao", "blur_x",
                                                                "blur_y"]
