"""`ao.vbao`: presets, the float64 twin, the cosine-measure sectors, invariants, ordering and
convergence (thickness -> inf: GTAO with a hard cut, and `ao.rtao` on height fields), on
every OpenCL device.

Twin tolerance: a tap or a sector edge within float32 rounding of a pixel edge, the radius
cut or a sector boundary can flip; a flip moves one slice by at most 2/slices. At most 2%
of pixels may differ by more than 1e-4.

Thickness -> inf: every slab reaches the normal's half-circle edge, so the mask is GTAO's
two horizons quantised to 1/32 of the slice's cosine measure (rounded: at most 1/64 of
A = cos g + g sin g an edge): mean |VBAO - GTAO| <= 0.01 with the same noise and taps.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import synthetic_gbuffer
from seeds import get_seed, seed_note
from pydantic import ValidationError
from scipy.integrate import quad
from slicecases import floor_pixels, on_screen, open_floor, render_nodes, slot, \
    slot_from_above, wall
from helpers import random_gbuffer

import clao
from clao.reference.horizon import slice_arc_angle
from clao.reference.vbao import popcount, sector_bits, sector_of, vbao_reference
from clao.stages import get_stage
from clao.core.params import param_roles
from clao.stages.gtao import gtao
from clao.stages.vbao import DEFAULT_THICKNESS, VBAO, VBAOParams, vbao


def run(device, gb, view, **params):
    return vbao(gb["position"], gb["normal"], gb["depth"], view, device=device, **params)


def reference(gb, view, seed, radius=0.5, thickness=DEFAULT_THICKNESS, **kw):
    s, k = VBAOParams(**kw).slice_steps()
    dirs, jitter = VBAO.noise_tables(s, seed)
    return vbao_reference(gb["position"], gb["normal"], gb["depth"], view, dirs, jitter,
                          radius, steps=k, thickness=thickness)


def assert_close(ao, ref, slices, note=""):
    diff = np.abs(ao.astype(np.float64) - ref)
    assert (diff > 1e-4).mean() <= 0.02, f"{(diff > 1e-4).sum()} pixels differ > 1e-4 {note}"
    assert diff.max() <= 2.0 / slices + 1e-6, f"max diff {diff.max()} {note}"


class TestVBAOParams:
    def test_registered(self):
        cls = get_stage("ao.vbao")
        assert set(cls.inputs) == {"position", "normal", "depth", "mip"}
        assert cls.inputs["mip"].optional and set(cls.outputs) == {"ao"}
        assert VBAOParams().slice_steps() == (1, 8)
        # VBAO's own, from its front over bench/suite.yaml (the stage's docstring)
        assert VBAOParams.PRESETS == {"low": (1, 2), "medium": (1, 3), "high": (1, 8),
                                      "ultra": (1, 16)}
        assert VBAOParams(quality="ultra", slices=2).slice_steps() == (2, 16)
        assert param_roles(VBAOParams) == {"radius": "ao_radius", "thickness": "length",
                                           "seed": "seed"}

    @pytest.mark.parametrize("bad", [{"radius": 0.0}, {"thickness": 0.0}, {"slices": 0},
                                     {"quality": "max"}])
    def test_rejected(self, bad):
        with pytest.raises(ValidationError):
            VBAOParams(**bad)


class TestSectors:
    def test_cosine_measure(self):
        """Sector edges are equal steps of the slice's cosine measure: u(theta) matches the
        quadrature of cos(t - g)|sin t| from the half-circle's start, normalised."""
        rng = np.random.default_rng(0)
        for _ in range(50):
            g = rng.uniform(-1.4, 1.4)
            th = rng.uniform(g - math.pi / 2, g + math.pi / 2)
            total = quad(lambda t: math.cos(t - g) * abs(math.sin(t)), g - math.pi / 2,
                         g + math.pi / 2, points=[0.0])[0]
            assert total == pytest.approx(math.cos(g) + g * math.sin(g), abs=1e-9)
            part = quad(lambda t: math.cos(t - g) * abs(math.sin(t)), g - math.pi / 2, th,
                        points=[0.0] if th > 0 else None)[0]
            side = 1.0 if th >= 0 else -1.0
            f_lo = slice_arc_angle(g - math.pi / 2, g)
            sec = sector_of(np.array(math.cos(th)), side, math.cos(g), math.sin(g), f_lo,
                            1.0 / total)
            assert abs(int(sec) - 32 * part / total) <= 0.5 + 1e-9

    def test_bits(self):
        b = sector_bits(np.array([0, 3, 5, 0]), np.array([32, 7, 5, 1]))
        assert list(popcount(b)) == [32, 4, 0, 1]


class TestVBAOReference:
    def test_synthetic_and_range(self, device):
        gb, view = synthetic_gbuffer()
        ao = run(device, gb, view, seed=7)
        assert ao.shape == (32, 48) and np.isfinite(ao).all()
        assert ao.min() >= 0 and ao.max() <= 1 and (ao[gb["mask"] == 0] == 1).all()
        assert ao[gb["mask"] == 1].min() < 0.9
        assert_close(ao, reference(gb, view, 7), 3)

    @pytest.mark.parametrize("kw", [dict(quality="low"), dict(slices=4, steps=5, thickness=1.0),
                                    dict(quality="ultra", radius=1.5, thickness=math.inf)])
    def test_random_gbuffer(self, device, kw):
        seed = get_seed()
        gb, view = random_gbuffer(seed=seed)
        ao = run(device, gb, view, seed=11, **kw)
        ref = reference(gb, view, 11, **kw)
        slices = VBAOParams(**{k: v for k, v in kw.items() if k != "thickness"}).slice_steps()[0]
        assert_close(ao, ref, slices, note=seed_note(seed))


class TestVBAOInvariants:
    def test_thicker_is_darker(self, device):
        gb, view = synthetic_gbuffer()
        thin = run(device, gb, view, seed=1, thickness=0.05)
        thick = run(device, gb, view, seed=1, thickness=5.0)
        assert (thick <= thin + 1e-5).all() and (thick < thin - 1e-3).any()

    @pytest.mark.parametrize("seed", [0, 1])
    def test_infinite_thickness_is_gtao(self, device, seed):
        gb, view = random_gbuffer(seed=seed)
        kw = dict(slices=4, steps=6, radius=1.0, seed=5)
        v = run(device, gb, view, thickness=math.inf, **kw)
        g = gtao(gb["position"], gb["normal"], gb["depth"], view, device=device,
                 falloff=False, **kw)
        fg = gb["mask"] == 1
        assert np.abs(v - g)[fg].mean() <= 0.01

    def test_degenerate_normals_finite(self, device):
        gb, view = synthetic_gbuffer()
        fg = np.argwhere(gb["mask"] == 1)
        gb["normal"][tuple(fg[::3].T)] = 0.0
        gb["normal"][tuple(fg[1::7].T)] = np.nan
        ao = run(device, gb, view, seed=1)
        assert np.isfinite(ao).all() and ao.min() >= 0.0 and ao.max() <= 1.0

    def test_open_floor_mean(self, device):
        o = render_nodes(open_floor(), device, {"vbao": ("ao.vbao", {"radius": 0.5})}, (64, 40))
        assert abs(o["vbao"][floor_pixels(o)].mean() - 1.0) <= 0.02
        assert (o["vbao"][~o["mask"]] == 1.0).all()

    def test_ordering(self, device):
        means = []
        for h in (0.4, 0.8):
            o = render_nodes(slot(1.0, h, [0.5, 2.5, 1.5], [0.5, 0, 0]), device,
                             {"vbao": ("ao.vbao", {"radius": 1.0})}, (48, 48))
            x = o["p"][..., 0]
            means.append(o["vbao"][floor_pixels(o) & (x > 0.05) & (x < 0.95)].mean())
        assert means[1] < means[0] - 0.02
        o = render_nodes(wall(), device, {"vbao": ("ao.vbao", {"radius": 1.0})}, (48, 48))
        sel, x = floor_pixels(o), o["p"][..., 0]
        assert o["vbao"][sel & (x > 0.02) & (x < 0.3)].mean() \
            < o["vbao"][sel & (x > 1.5)].mean() - 0.02


class TestVBAOConvergence:
    @pytest.mark.parametrize("case", ["slot", "wall"])
    def test_converges_to_rtao(self, device, case):
        scene, radius, fov = {"slot": (slot_from_above(), 0.75, 50.0),
                              "wall": (wall(), 0.5, 60.0)}[case]
        o = render_nodes(scene, device, {
            "vbao": ("ao.vbao", {"slices": 24, "steps": 96, "thickness": "inf",
                                 "radius": radius}),
            "rtao": ("ao.rtao", {"samples": 1024, "max_distance": radius})}, (64, 64))
        sel = floor_pixels(o) & on_screen(o, radius, fov)
        assert sel.sum() >= 200 and o["rtao"][sel].min() < 0.8
        err = o["vbao"][sel].astype(np.float64) - o["rtao"][sel]
        print(f"{case}: {sel.sum()} px, mean error {err.mean():+.4f}, "
              f"MAE {np.abs(err).mean():.4f}")
        assert abs(err.mean()) <= 0.01 and np.abs(err).mean() <= 0.02


class TestVBAOGraph:
    def test_packaged_graph(self, device):
        r = clao.render("demo", graph="vbao", device=device, size=(64, 36),
                        outputs=["ao", "ao_raw", "image"], seed=0)
        for k in ("ao", "ao_raw"):
            a = r.outputs[k]
            assert np.isfinite(a).all() and a.min() >= 0 and a.max() <= 1
        assert r.outputs["image"].shape == (36, 64, 3)
        assert [s["node"] for s in r.report["stages"]][:3] == ["gbuffer", "vbao", "denoise"]
