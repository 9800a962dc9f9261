"""`ao.gtao`: presets, the float64 twin, the slice integral, invariants, ordering and
convergence to `ao.rtao`, on every OpenCL device.

Twin tolerance: kernel (float32) and twin (float64) can disagree about a tap that lands
within rounding of a pixel edge or of the radius cut; one such flip moves one slice's
horizon, so AO by at most 2/slices. At most 1% of pixels may differ by more than 1e-4.

Bent normal twin tolerance: the same flips move one slice's term of the sum; at most 1% of
foreground pixels may differ by more than 1e-4 in any component (elsewhere float32 rounding,
~1e-6).

Convergence: on height fields seen from above (a wall, a slot between walls),
with fine sampling, the falloff off and every occluder on screen, GTAO's cosine-weighted
slice integral is exact, so it must match `ao.rtao` (cosine, max_distance = radius).
Checked over the floor pixels whose search disc is on screen: |mean error| <= 0.01 and
mean absolute error <= 0.02 (rtao's own noise at 1024 rays: se <= 0.016 a pixel).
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
from helpers import odd_width_images, random_gbuffer

from clao.reference.gtao import gtao_reference, multibounce
from clao.reference.horizon import slice_arc, slice_arc_angle, slice_bent, slice_integral
from clao.stages import get_stage
from clao.core.params import param_roles, tuning_space
from clao.stages.gtao import GTAO, PRESETS, GTAOParams, gtao


def run(device, gb, view, **params):
    return gtao(gb["position"], gb["normal"], gb["depth"], view, device=device,
                albedo=gb.get("albedo"), **params)


def reference(gb, view, seed, radius=0.5, quality="high", slices=None, steps=None,
              falloff=True, albedo=None, **kw):
    s, k = GTAOParams(quality=quality, slices=slices, steps=steps).slice_steps()
    dirs, jitter = GTAO.noise_tables(s, seed)
    return gtao_reference(gb["position"], gb["normal"], gb["depth"], view, dirs, jitter,
                          radius, steps=k, falloff=falloff, albedo=albedo, **kw)


def assert_close(ao, ref, slices, note=""):
    diff = np.abs(ao.astype(np.float64) - ref)
    assert (diff > 1e-4).mean() <= 0.01, f"{(diff > 1e-4).sum()} pixels differ > 1e-4 {note}"
    assert diff.max() <= 2.0 / slices + 1e-6, f"max diff {diff.max()} {note}"


class TestGTAOParams:
    def test_registered(self):
        cls = get_stage("ao.gtao")
        assert set(cls.inputs) == {"position", "normal", "depth", "albedo", "mip", "depth2"}
        assert all(cls.inputs[k].optional for k in ("mip", "depth2"))
        assert cls.inputs["albedo"].optional and set(cls.outputs) == {"ao", "bent_normal"}
        assert cls.outputs["bent_normal"].optional
        assert cls.outputs["bent_normal"].png_encoding == "normal"

    def test_presets(self):
        # from GTAO's front over bench/suite.yaml (the stage's docstring)
        assert PRESETS == {"low": (1, 2), "medium": (1, 3), "high": (2, 4), "ultra": (3, 8)}
        assert [GTAO.taps_per_pixel(*PRESETS[q]) for q in PRESETS] == [4, 6, 16, 48]
        assert GTAOParams(quality="ultra", steps=5).slice_steps() == (3, 5)

    def test_roles(self):
        assert param_roles(GTAOParams) == {"radius": "ao_radius", "seed": "seed"}
        space = tuning_space(GTAOParams)
        assert "radius" not in space and space["quality"]["choices"] == list(PRESETS)

    @pytest.mark.parametrize("bad", [{"radius": 0.0}, {"slices": 0}, {"steps": 0},
                                     {"quality": "epic"}, {"falloff_range": 0.0},
                                     {"radius": float("inf")}, {"colour": 1}])
    def test_rejected(self, bad):
        with pytest.raises(ValidationError):
            GTAOParams(**bad)


class TestSliceIntegral:
    def test_against_quadrature(self):
        rng = np.random.default_rng(1)
        for _ in range(200):
            g = rng.uniform(-math.pi / 2, math.pi / 2)
            h1 = rng.uniform(g - math.pi / 2, 0.0)
            h2 = rng.uniform(0.0, g + math.pi / 2)
            exact = quad(lambda t: math.cos(t - g) * abs(math.sin(t)), h1, h2,
                         points=[0.0])[0]
            assert slice_integral(h1, h2, g) == pytest.approx(exact, abs=1e-10)
            for h in (h1, h2):      # the kernel's (cos h, sin h) form of F(h)
                assert slice_arc(h, math.cos(h), math.sin(h), math.cos(g), math.sin(g)) \
                    == pytest.approx(slice_arc_angle(h, g), abs=1e-12)

    def test_bent_against_quadrature(self):
        rng = np.random.default_rng(2)
        for _ in range(100):
            g = rng.uniform(-math.pi / 2, math.pi / 2)
            h = rng.uniform(g - math.pi / 2, g + math.pi / 2)
            bv, bo = slice_bent(math.cos(h), math.sin(h), math.cos(g), math.sin(g))
            lo, hi = min(h, 0.0), max(h, 0.0)
            for got, f in ((bv, math.cos), (bo, math.sin)):   # over [h, 0] for h < 0
                exact = quad(lambda t: f(t) * math.cos(t - g) * abs(math.sin(t)), lo, hi)[0]
                assert got == pytest.approx(exact, abs=1e-10)

    def test_open_plane_60deg(self):
        """|n_p| a_hat of one slice is 0.50-1.41 on a plane tilted 60 degrees from the
        view; only its average over slice angles is 1."""
        phi = np.linspace(0, np.pi, 2001)[:-1]
        n = np.array([0.0, math.sin(math.radians(60)), math.cos(math.radians(60))])
        o = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], -1)
        nv, no = n[2], o @ n
        npl = np.hypot(nv, no)
        g = np.arctan2(no, nv)
        vals = npl * slice_integral(g - np.pi / 2, g + np.pi / 2, g)
        assert vals.min() == pytest.approx(0.5, abs=1e-3)
        assert vals.max() == pytest.approx(math.sqrt(2), abs=2e-2)
        assert vals.mean() == pytest.approx(1.0, abs=1e-6)


class TestGTAOReference:
    def test_synthetic_and_range(self, device):
        gb, view = synthetic_gbuffer()
        ao = run(device, gb, view, seed=7)
        assert ao.shape == (32, 48) and ao.dtype == np.float32 and np.isfinite(ao).all()
        assert ao.min() >= 0 and ao.max() <= 1 and (ao[gb["mask"] == 0] == 1).all()
        assert ao[gb["mask"] == 1].min() < 0.9                 # the sphere's contact
        assert_close(ao, reference(gb, view, 7), 3)

    @pytest.mark.parametrize("kw", [dict(quality="low"), dict(slices=4, steps=5, falloff=False),
                                    dict(quality="ultra", radius=1.5)])
    def test_random_gbuffer(self, device, kw):
        seed = get_seed()
        gb, view = random_gbuffer(seed=seed)
        ao = run(device, gb, view, seed=11, **kw)
        ref = reference(gb, view, 11, **kw)
        slices = GTAOParams(**{k: v for k, v in kw.items() if k != "falloff"}).slice_steps()[0]
        assert_close(ao, ref, slices, note=seed_note(seed))
        assert (ao[gb["mask"] == 0] == 1.0).all()

    def test_multibounce(self, device):
        gb, view = synthetic_gbuffer()
        raw = run(device, gb, view, seed=2)
        ao = run(device, gb, view, seed=2, multibounce=True)
        assert (ao >= raw - 1e-6).all() and (ao > raw + 1e-3).any()
        assert_close(ao, reference(gb, view, 2, albedo=gb["albedo"]), 3)
        ref = multibounce(np.array([0.0, 0.5, 1.0]), np.full((3, 3), 0.5))
        assert ref[0] == 0.0 and 0.5 < ref[1] < 1.0 and ref[2] == pytest.approx(1, abs=1e-3)

    def test_multibounce_needs_albedo(self, device):
        """A user error naming the input and the parameter, from the Python API and from a
        direct call of the stage, before any device work."""
        from clao.errors import MissingInputError
        from clao.core.context import RunContext
        from clao.core.image import Image
        from clao.stages.gtao import GTAO
        gb, view = synthetic_gbuffer()
        with pytest.raises(MissingInputError, match="'albedo' for multibounce"):
            gtao(gb["position"], gb["normal"], gb["depth"], view, device=device,
                 multibounce=True)
        images = {k: Image.from_host(gb[k]) for k in ("position", "normal", "depth")}
        with pytest.raises(MissingInputError, match="'albedo' for multibounce"):
            GTAO().run(RunContext(device=None, view=view), images, GTAOParams(multibounce=True))


def assert_bent_close(bent, ref, fg, note=""):
    diff = np.abs(bent.astype(np.float64) - ref).max(-1)
    assert (diff[fg] > 1e-4).mean() <= 0.01, f"{(diff[fg] > 1e-4).sum()} px > 1e-4 {note}"
    assert (bent[~fg] == 0).all()
    np.testing.assert_allclose(np.linalg.norm(bent[fg], axis=-1), 1.0, atol=1e-5)


class TestBentNormal:
    def test_synthetic_against_twin(self, device):
        gb, view = synthetic_gbuffer()
        plain = run(device, gb, view, seed=7)
        ao, bent = run(device, gb, view, seed=7, bent_normal=True)
        np.testing.assert_array_equal(ao, plain)          # ao unchanged by the option
        assert bent.shape == (32, 48, 3) and bent.dtype == np.float32
        _, ref = reference(gb, view, 7, return_bent_normal=True)
        fg = gb["mask"] == 1
        assert_bent_close(bent, ref, fg)
        # occluded pixels bend away from their normal
        n = gb["normal"][fg] / np.linalg.norm(gb["normal"][fg], axis=-1, keepdims=True)
        assert ((bent[fg] * n).sum(-1) < 0.99).any()

    @pytest.mark.parametrize("kw", [dict(quality="low"), dict(slices=4, steps=5, falloff=False),
                                    dict(quality="ultra", radius=1.5)])
    def test_random_against_twin(self, device, kw):
        seed = get_seed()
        gb, view = random_gbuffer(seed=seed)
        ao, bent = run(device, gb, view, seed=11, bent_normal=True, **kw)
        ref_ao, ref = reference(gb, view, 11, return_bent_normal=True, **kw)
        slices = GTAOParams(**{k: v for k, v in kw.items() if k != "falloff"}).slice_steps()[0]
        assert_close(ao, ref_ao, slices, note=seed_note(seed))
        assert_bent_close(bent, ref, np.isfinite(gb["depth"]) & (gb["depth"] > 0),
                          note=seed_note(seed))

    def test_open_plane_is_normal(self, device):
        o = render_bent(open_floor(), device, {"slices": 24, "steps": 4, "radius": 0.5},
                        (64, 40))
        sel = floor_pixels(o)
        assert sel.mean() > 0.9
        err = np.linalg.norm(o["bent"][sel] - o["normal"][sel], axis=-1)
        assert err.max() <= 1e-3, f"max |bent - n| {err.max()}"
        assert (o["bent"][~o["mask"]] == 0).all()

    def test_tilts_away_from_wall(self, device):
        o = render_bent(wall(), device, {"slices": 12, "steps": 8, "radius": 1.0}, (48, 48))
        sel = floor_pixels(o)
        x = o["p"][..., 0]
        inv = np.linalg.inv(o["view_matrix"])
        bent_world = o["bent"].astype(np.float64) @ inv[:3, :3].T
        near = sel & (x > 0.02) & (x < 0.3)
        far = sel & (x > 1.5)
        assert near.sum() >= 10 and far.sum() >= 10
        # the wall is at x = 0 on the floor's -x side: near it the bent normal leans to +x
        assert bent_world[near, 0].mean() > 0.1
        assert bent_world[near, 0].mean() > bent_world[far, 0].mean() + 0.05
        assert (bent_world[near, 1] > 0.5).all()               # still above the floor


def render_bent(scene, device, params, size):
    """G-buffer -> ao.gtao with bent_normal on; outputs plus world `p`, `mask`."""
    import clao
    from clao.graph.spec import graph_from_text
    text = ("name: t\nnodes:\n  gbuffer: {stage: gbuffer.embree}\n  gtao:\n"
            "    stage: ao.gtao\n    inputs: {position: gbuffer.position, normal: "
            "gbuffer.normal, depth: gbuffer.depth}\n    params: {bent_normal: true, "
            + ", ".join(f"{k}: {v}" for k, v in params.items()) + "}\n"
            "outputs: {bent: gtao.bent_normal, position: gbuffer.position, "
            "normal: gbuffer.normal, mask: gbuffer.mask}\n")
    res = clao.render(scene, graph_from_text(text, "<bent normal test graph>"),
                      device=device, size=size, seed=0)
    o = dict(res.outputs)
    o["view_matrix"] = scene.camera.view_matrix
    inv = np.linalg.inv(scene.camera.view_matrix)
    o["p"] = o["position"].astype(np.float64) @ inv[:3, :3].T + inv[:3, 3]
    o["n"] = o["normal"].astype(np.float64) @ inv[:3, :3].T
    o["mask"] = o["mask"] > 0.5
    return o


class TestGTAOInvariants:
    def test_deterministic_and_seeded(self, device):
        gb, view = random_gbuffer(seed=3)
        a, b, c = (run(device, gb, view, seed=s) for s in (5, 5, 6))
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)

    def test_falloff_only_brightens(self, device):
        gb, view = synthetic_gbuffer()
        hard = run(device, gb, view, seed=1, falloff=False)
        soft = run(device, gb, view, seed=1, falloff=True)
        assert (soft >= hard - 1e-5).all()

    def test_degenerate_normals_finite(self, device):
        gb, view = synthetic_gbuffer()
        fg = np.argwhere(gb["mask"] == 1)
        gb["normal"][tuple(fg[::3].T)] = 0.0
        gb["normal"][tuple(fg[1::7].T)] = np.nan
        ao = run(device, gb, view, seed=1)
        assert np.isfinite(ao).all() and ao.min() >= 0.0 and ao.max() <= 1.0

    @pytest.mark.parametrize("quality", ["medium", "high"])
    def test_open_floor_mean(self, device, quality):
        o = render_nodes(open_floor(), device, {"gtao": ("ao.gtao", {"quality": quality,
                                                                      "radius": 0.5})},
                         (64, 40))
        sel = floor_pixels(o)
        assert sel.mean() > 0.9
        assert abs(o["gtao"][sel].mean() - 1.0) <= 0.02
        assert (o["gtao"][~o["mask"]] == 1.0).all()


class TestGTAOOrdering:
    def test_deeper_slot_darker(self, device):
        means = []
        for h in (0.4, 0.8):
            o = render_nodes(slot(1.0, h, [0.5, 2.5, 1.5], [0.5, 0, 0]), device,
                             {"gtao": ("ao.gtao", {"radius": 1.0})}, (48, 48))
            sel = floor_pixels(o) & (o["p"][..., 0] > 0.05) & (o["p"][..., 0] < 0.95)
            means.append(o["gtao"][sel].mean())
        assert means[1] < means[0] - 0.02

    def test_nearer_wall_darker(self, device):
        o = render_nodes(wall(), device, {"gtao": ("ao.gtao", {"radius": 1.0})}, (48, 48))
        sel = floor_pixels(o)
        x = o["p"][..., 0]
        near = o["gtao"][sel & (x > 0.02) & (x < 0.3)].mean()
        mid = o["gtao"][sel & (x > 0.4) & (x < 0.7)].mean()
        far = o["gtao"][sel & (x > 1.5)].mean()
        assert near < mid - 0.02 and mid < far - 0.01


class TestGTAOConvergence:
    FINE = {"slices": 24, "steps": 96, "falloff": "false"}

    @pytest.mark.parametrize("case", ["slot", "wall"])
    def test_converges_to_rtao(self, device, case):
        scene, radius, fov = {"slot": (slot_from_above(), 0.75, 50.0),
                              "wall": (wall(), 0.5, 60.0)}[case]
        o = render_nodes(scene, device, {
            "gtao": ("ao.gtao", dict(self.FINE, radius=radius)),
            "rtao": ("ao.rtao", {"samples": 1024, "max_distance": radius})}, (64, 64))
        sel = floor_pixels(o) & on_screen(o, radius, fov)
        assert sel.sum() >= 200
        err = o["gtao"][sel].astype(np.float64) - o["rtao"][sel]
        assert o["rtao"][sel].min() < 0.8                   # occluded pixels are tested
        print(f"{case}: {sel.sum()} px, mean error {err.mean():+.4f}, "
              f"MAE {np.abs(err).mean():.4f}")
        assert abs(err.mean()) <= 0.01
        assert np.abs(err).mean() <= 0.02


class TestXeGTAODenoise:
    @pytest.mark.parametrize("final", [True, False])
    def test_against_twin(self, device, final):
        from clao.reference.xegtao_denoise import xegtao_denoise_reference
        from clao.stages.xegtao_denoise import xegtao_denoise
        for seed in range(2):
            gb, _ = random_gbuffer(seed=seed)
            src = np.random.default_rng(seed).random(gb["depth"].shape).astype(np.float32)
            out = xegtao_denoise(src, gb["depth"], final=final, device=device)
            ref = xegtao_denoise_reference(src, gb["depth"], 1.2 if final else 0.24)
            np.testing.assert_allclose(out, ref, atol=2e-6)
            bg = ~np.isfinite(gb["depth"])
            assert (out[bg] == src[bg]).all()

    @pytest.mark.parametrize("pixels_per_item", [1, 8])
    def test_lanes_against_twin_at_odd_widths(self, device, pixels_per_item):
        """Both schedules (one pixel a work-item, eight in float8 lanes) on widths that are
        not multiples of 8, with background holes (seed 11, printed)."""
        from clao.core.runner import run_stage_class
        from clao.reference.xegtao_denoise import xegtao_denoise_reference
        from clao.stages.xegtao_denoise import XeGTAODenoise
        for w, h, depth, src in odd_width_images(11):
            out = run_stage_class(XeGTAODenoise, {"src": src, "depth": depth}, None, device,
                                  pixels_per_item=pixels_per_item)
            assert out["_schedule"]["pixels_per_item"] == pixels_per_item
            ref = xegtao_denoise_reference(src.astype(np.float64), depth.astype(np.float64), 1.2)
            np.testing.assert_allclose(out["out"], ref, atol=2e-6, err_msg=f"{w}x{h}")

    def test_smooths_and_keeps_uniform(self, device):
        from clao.reference.xegtao_denoise import xegtao_edges
        from clao.stages.xegtao_denoise import xegtao_denoise
        gb, _ = synthetic_gbuffer()
        fg = gb["mask"] == 1
        src = np.random.default_rng(0).random(fg.shape).astype(np.float32)
        out = xegtao_denoise(src, gb["depth"], device=device)
        assert out[fg].std() < 0.7 * src[fg].std()
        flat = np.where(fg, 0.6, 1.0).astype(np.float32)
        np.testing.assert_allclose(xegtao_denoise(flat, gb["depth"], device=device)[fg], 0.6,
                                   atol=1e-6)
        e = xegtao_edges(gb["depth"].astype(np.float64))
        assert e.min() >= 0 and e.max() <= 1 and (e[~fg] == 0).all()


class TestGTAOGraph:
    def test_packaged_graph(self, device):
        import clao
        r = clao.render("demo", graph="gtao", device=device, size=(64, 36),
                        outputs=["ao", "ao_raw", "image"], seed=0)
        for k in ("ao", "ao_raw"):
            a = r.outputs[k]
            assert np.isfinite(a).all() and a.min() >= 0 and a.max() <= 1
        assert r.outputs["image"].shape == (36, 64, 3)
        assert [s["node"] for s in r.report["stages"]][:3] == ["gbuffer", "gtao", "denoise"]
        assert "bent_normal" not in r.outputs
        r2 = clao.render("demo", graph="gtao", device=device, size=(64, 36), outputs=["ao"],
                         overrides={"gtao.multibounce": True, "gtao.quality": "low"}, seed=0)
        assert np.isfinite(r2.outputs["ao"]).all()


def test_cli_writes_bent_normal(tmp_path):
    import subprocess
    import sys
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "clao", "render", "--graph", "gtao", "--set",
           "gtao.bent_normal=true", "--output", "gtao.bent_normal", "--size", "64x36",
           "--out", str(out), "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    bent = np.load(out / "gtao.bent_normal.npy")
    assert bent.shape == (36, 64, 3) and (out / "gtao.bent_normal.png").is_file()
    length = np.linalg.norm(bent, axis=-1)
    fg = length > 0
    assert fg.any() and np.allclose(length[fg], 1.0, atol=1e-5)
    from PIL import Image
    png = np.asarray(Image.open(out / "gtao.bent_normal.png").convert("RGB"))
    assert png.shape == (36, 64, 3)
    # normal encoding: (n + 1) / 2 per channel
    px = tuple(np.argwhere(fg)[0])
    np.testing.assert_allclose(png[px] / 255.0, (bent[px] + 1) / 2, atol=0.02)
    # without the parameter: one clear line, exit 2, nothing written
    off = subprocess.run(cmd[:6] + cmd[8:12] + ["--out", str(tmp_path / "o2"),
                                                "--no-progress"],
                         capture_output=True, text=True, timeout=300)
    assert off.returncode == 2 and "bent_normal" in off.stderr
    assert "Traceback" not in off.stderr and not (tmp_path / "o2").exists()
