"""`ao.sao` (kernels/sao.cl), its blur `filter.sao_blur` (kernels/sao_blur.cl) and the shared
normals-from-depth header (kernels/depth_normals.h), on every OpenCL device: smoke and
parameters, agreement with the float64 twins, invariants, and the closed-form scenes.

Twin tolerances. SAO: the float32 kernel and the float64 twin pick a tap's pixel by
truncating alpha R_px cos(theta) (and the MIP level by comparing it with powers of two), so a
value within rounding of an integer can move one tap to the next pixel; apart from such
flips they differ by float32 rounding (~1e-6). So: at most 0.5% of pixels differ by more
than 1e-4, and the mean difference is below 1e-5. Blur: float32 rounding only, 1e-5
everywhere. Normals from depth: float32 rounding of positions (depths 0.5-20), 1e-4 in
each component wherever the kernel and twin choose the same neighbour, which they do on
smooth surfaces (ties only where two neighbours are equally near, which rounding may break
either way): at most 0.5% of pixels beyond 1e-4.
"""
from __future__ import annotations


import math

import numpy as np
import pytest
from conftest import synthetic_gbuffer
from pydantic import ValidationError
from helpers import kernel_normals, odd_width_images, on_floor, slot_scene, wall_scene, world
from vectorise import assert_pocl_vectorises

import clao
from clao.graph.spec import graph_from_text
from clao.reference.depth_normals import normals_from_depth, view_rays
from clao.reference.sao import sao_blur_reference, sao_reference
from clao.scene import scene_from_dict
from clao.stages import View, get_stage
from clao.core.params import ROLE_AO_RADIUS, ROLE_LENGTH, ROLE_SEED, param_roles, tuning_space
from clao.stages.depth_mip import depth_mip
from clao.stages.sao import (MAX_SAMPLES, PRESETS, SPIRAL_TURNS, SAOBlurParams, SAOParams,
                             blur_weights, sao, sao_blur, sao_constants, sao_tables,
                             spin_indices)


# --------------------------------------------------------------------------------------
# inputs and helpers
def random_depth_gbuffer(width=41, height=27, seed=0, fov_y=60.0, background=0.1):
    """Blocky random depths (4x4-pixel blocks in [1, 4], plus a little noise), background
    at `background` of the pixels, random camera-facing normals; depth and normal."""
    rng = np.random.default_rng(seed)
    view = View(width, height, fov_y, 0.05, 1000.0)
    blocks = rng.uniform(1.0, 4.0, (height // 4 + 1, width // 4 + 1))
    depth = np.kron(blocks, np.ones((4, 4)))[:height, :width]
    depth = depth + rng.uniform(0, 0.05, depth.shape)
    bg = rng.random((height, width)) < background
    ray = view_rays(height, width, view)
    n = rng.normal(size=(height, width, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where((n * ray).sum(-1, keepdims=True) > 0, -n, n)
    gb = {"depth": np.where(bg, np.inf, depth), "normal": np.where(bg[..., None], 0.0, n)}
    return {k: v.astype(np.float32) for k, v in gb.items()}, view


def twin(depth, view, params: SAOParams, normal=None, mip=None, seed=None):
    """The float64 twin fed exactly what a node with `params` and `seed` uploads."""
    taps, spins = sao_tables(params)
    k = sao_constants(params, view)
    h, w = depth.shape
    return sao_reference(depth, view, taps, spins,
                         spin_indices(h, w, params.seed if seed is None else seed),
                         radius=params.radius, disk_scale=float(k["disk_scale"]),
                         ao_scale=float(k["ao_scale"]), bias=params.bias,
                         epsilon=float(k["epsilon"]), normal=normal, mip=mip,
                         levels=params.max_mip_level + 1,
                         log_max_offset=params.log_max_offset, falloff=params.falloff,
                         contrast=params.contrast)


def assert_close_to_twin(ao, ref, note=""):
    diff = np.abs(ao.astype(np.float64) - ref)
    assert (diff > 1e-4).mean() <= 0.005, f"{(diff > 1e-4).sum()} pixels differ > 1e-4 {note}"
    assert diff.mean() < 1e-5, f"mean difference {diff.mean()} {note}"


def sao_graph(normals: bool = False, **params):
    p = ", ".join(f"{k}: {v}" for k, v in params.items())
    normal = ", normal: gbuffer.normal" if normals else ""
    return graph_from_text(f"""
name: sao_test
nodes:
  gbuffer: {{stage: gbuffer.embree}}
  sao:
    stage: ao.sao
    inputs: {{depth: gbuffer.depth{normal}}}
    params: {{{p}}}
outputs: {{ao: sao.ao}}
""", "<test graph>")


def render_sao(scene, device, size=(64, 64), normals=False, **params):
    res = clao.render(scene, sao_graph(normals, **params), device=device, size=size,
                      outputs=["ao", "gbuffer.position", "gbuffer.normal", "gbuffer.mask",
                               "gbuffer.depth"])
    return res.outputs


def floor_scene(size=60.0):
    return scene_from_dict({
        "camera": {"position": [0.0, 1.6, 3.0], "look_at": [0.0, 0.0, -2.0], "fov_y": 60,
                   "near": 0.01, "far": 200},
        "objects": [{"primitive": "plane", "size": [size, size]}]})


# --------------------------------------------------------------------------------------
class TestParams:
    def test_registered_and_ports(self):
        cls = get_stage("ao.sao")
        assert cls.inputs["depth"].kind == "scalar"
        assert cls.inputs["normal"].optional and cls.inputs["mip"].optional
        assert cls.inputs["mip"].kind == "mip"
        assert get_stage("filter.sao_blur").outputs["out"].kind == "scalar"

    def test_presets_are_taps_per_pixel(self):
        assert PRESETS == {"low": 8, "medium": 16, "high": 32}
        assert SAOParams().tap_count == 16
        assert SAOParams(preset="low").tap_count == 8
        assert SAOParams(preset="high", samples=11).tap_count == 11
        assert SAOParams(samples=11).turns == SPIRAL_TURNS[10]
        assert SAOParams(samples=11, spiral_turns=7).turns == 7
        assert len(SPIRAL_TURNS) == MAX_SAMPLES == 98

    @pytest.mark.parametrize("bad", [{"radius": 0}, {"radius": float("inf")}, {"samples": 0},
                                     {"samples": 99}, {"epsilon": 0}, {"intensity": 0},
                                     {"bias": -1e-3}, {"contrast": 0}, {"preset": "ultra"},
                                     {"falloff": "linear"}, {"sampels": 4}])
    def test_rejected(self, bad):
        with pytest.raises(ValidationError):
            SAOParams(**bad)

    def test_roles_and_tuning(self):
        roles = param_roles(SAOParams)
        assert roles == {"radius": ROLE_AO_RADIUS, "seed": ROLE_SEED}
        space = tuning_space(SAOParams)
        assert "radius" not in space and "seed" not in space
        assert {"samples", "intensity", "contrast", "bias", "epsilon", "falloff"} <= set(space)
        assert param_roles(SAOBlurParams) == {"depth_tolerance": ROLE_LENGTH}

    def test_blur_weights_are_saos_table(self):
        np.testing.assert_allclose(blur_weights(4, 3.0),
                                   [0.153170, 0.144893, 0.122649, 0.092902, 0.062970],
                                   atol=1e-6)


# --------------------------------------------------------------------------------------
class TestAgainstTwin:
    @pytest.mark.parametrize("params", [
        {}, {"preset": "low"}, {"preset": "high", "falloff": "smooth"},
        {"samples": 11, "contrast": 3, "bias": 0.03, "intensity": 2.0},
        {"radius": 2.5, "max_mip_level": 3, "log_max_offset": 1},   # coarse levels read
        {"radius": 0.3, "max_mip_level": 0, "epsilon": 0.001}])
    @pytest.mark.parametrize("normals", [False, True])
    def test_random_gbuffer(self, device, params, normals):
        gb, view = random_depth_gbuffer(seed=len(params) + 7 * normals)
        p = SAOParams(seed=5, **params)
        normal = gb["normal"] if normals else None
        ao = sao(gb["depth"], view, normal=normal, device=device, seed=5, **params)
        assert_close_to_twin(ao, twin(gb["depth"], view, p, normal=normal), f"{params}")

    def test_synthetic_and_real_gbuffers(self, device):
        gb, view = synthetic_gbuffer(96, 64)
        p = SAOParams(seed=2, radius=0.8)
        assert_close_to_twin(sao(gb["depth"], view, device=device, seed=2, radius=0.8),
                             twin(gb["depth"], view, p), "synthetic")
        scene = clao.scene.load_scene("demo")
        out = render_sao(scene, device, size=(96, 54), seed=4, radius=1.0)
        view = View(96, 54, scene.camera.fov_y)
        ref = twin(out["gbuffer.depth"], view, SAOParams(seed=4, radius=1.0))
        assert_close_to_twin(out["ao"], ref, "demo scene")
        assert (ref < 0.9).mean() > 0.01            # the comparison covers occluded pixels

    @pytest.mark.parametrize("mesh, camera, radius", [
        ("cornell_box.obj", {"position": [0.0, 1.0, 3.9], "look_at": [0.0, 1.0, 0.0],
                             "fov_y": 39}, 0.5),
        ("spot.obj", {"position": [1.6, 0.6, 2.2], "look_at": [0.0, 0.0, 0.0],
                      "fov_y": 45}, 0.2)])
    def test_real_meshes(self, device, shared_scenes, mesh, camera, radius):
        objects = [{"mesh": str(shared_scenes / mesh)}]
        if mesh == "spot.obj":                          # a floor the cow stands on
            objects.append({"primitive": "plane", "size": [20, 20],
                            "transform": {"translate": [0, -0.737, 0]}})
        scene = scene_from_dict({"camera": camera, "objects": objects})
        out = render_sao(scene, device, size=(80, 60), seed=6, radius=radius)
        view = View(80, 60, scene.camera.fov_y)
        d = out["gbuffer.depth"]
        assert np.isfinite(d).mean() > 0.2
        ref = twin(d, view, SAOParams(seed=6, radius=radius))
        assert_close_to_twin(out["ao"], ref, mesh)
        assert (ref < 0.95).mean() > 0.005, "the mesh shows no occlusion at this radius"

    def test_derived_seed_matches(self, device):
        import zlib
        gb, view = random_depth_gbuffer(seed=3)
        ao = sao(gb["depth"], view, device=device)            # node "sao", run seed 0
        derived = zlib.crc32(b"0:sao") & 0x7FFFFFFF
        assert_close_to_twin(ao, twin(gb["depth"], view, SAOParams(), seed=derived))

    def test_given_chain_is_what_is_read(self, device):
        """A tampered chain changes the result as the twin says it must (taps beyond
        2^(LOG_MAX_OFFSET+1) pixels read level >= 1)."""
        gb, view = synthetic_gbuffer(96, 64)
        chain = depth_mip(gb["depth"], levels=6, device=device)
        chain[1] = np.where(np.isfinite(chain[1]), chain[1] * 0.9, chain[1])
        p = SAOParams(seed=1, radius=1.5)
        ao = sao(gb["depth"], view, mip=chain, device=device, seed=1, radius=1.5)
        assert_close_to_twin(ao, twin(gb["depth"], view, p, mip=chain))
        plain = sao(gb["depth"], view, device=device, seed=1, radius=1.5)
        assert np.abs(ao - plain).max() > 1e-3

    @pytest.mark.parametrize("axis", ["x", "y"])
    @pytest.mark.parametrize("params", [{}, {"radius": 2, "scale": 1, "sigma": 1.0},
                                        {"radius": 6, "scale": 3, "offset": 0.0,
                                         "depth_tolerance": 0.5}])
    def test_blur(self, device, axis, params):
        gb, _ = random_depth_gbuffer(seed=11)
        rng = np.random.default_rng(1)
        src = rng.uniform(0, 1, gb["depth"].shape).astype(np.float32)
        src[0, 3] = np.nan
        p = SAOBlurParams(axis=axis, **params)
        out = sao_blur(src, gb["depth"], device=device, axis=axis, **params)
        ref = sao_blur_reference(src, gb["depth"], axis, blur_weights(p.radius, p.sigma),
                                 p.scale, p.depth_tolerance, p.offset)
        np.testing.assert_allclose(out, ref, atol=1e-5, equal_nan=True)
        bg = ~np.isfinite(gb["depth"])
        np.testing.assert_array_equal(out[bg], src[bg])           # background passes through

    @pytest.mark.parametrize("pixels_per_item", [1, 8])
    def test_blur_lanes_at_odd_widths(self, device, pixels_per_item):
        """Both schedules (one pixel a work-item, eight in float8 lanes), both axes, on
        widths that are not multiples of 8, with background and NaN holes (seed 13,
        printed)."""
        from clao.core.runner import run_stage_class
        from clao.stages.sao import SAOBlur
        p = SAOBlurParams()
        for w, h, depth, src in odd_width_images(13, nan_share=0.05):
            for axis in ("x", "y"):
                out = run_stage_class(SAOBlur, {"src": src, "depth": depth}, None, device,
                                      axis=axis, pixels_per_item=pixels_per_item)
                assert out["_schedule"]["pixels_per_item"] == pixels_per_item
                ref = sao_blur_reference(src, depth, axis, blur_weights(p.radius, p.sigma),
                                         p.scale, p.depth_tolerance, p.offset)
                np.testing.assert_allclose(out["out"], ref, atol=1e-5, equal_nan=True,
                                           err_msg=f"{w}x{h} {axis}")

    def test_blur_keeps_uniform_exactly(self, device):
        gb, _ = random_depth_gbuffer(seed=12)
        src = np.full(gb["depth"].shape, 0.625, np.float32)
        out = sao_blur(src, gb["depth"], device=device, axis="x")
        assert (out == 0.625).all()


# --------------------------------------------------------------------------------------
class TestNormalsFromDepth:
    def test_kernel_matches_twin(self, device):
        gb, view = synthetic_gbuffer(96, 64)
        n = kernel_normals(gb["depth"], view, device)
        ref = normals_from_depth(gb["depth"], view)
        bad = (np.abs(n - ref) > 1e-4).any(-1)
        assert bad.mean() <= 0.005, f"{bad.sum()} pixels differ"
        assert (n[~np.isfinite(gb["depth"])] == 0).all()

    def test_random_depth_matches_twin(self, device):
        rng = np.random.default_rng(4)
        view = View(37, 29, 55.0)
        d = rng.uniform(0.5, 20.0, (29, 37)).astype(np.float32)
        d[rng.random(d.shape) < 0.1] = np.inf
        n = kernel_normals(d, view, device)
        ref = normals_from_depth(d, view)
        bad = (np.abs(n - ref) > 1e-4).any(-1)
        assert bad.mean() <= 0.005
        fg = np.isfinite(d)
        np.testing.assert_allclose(np.linalg.norm(n[fg], axis=-1), 1.0, atol=1e-5)
        assert ((n[fg] * view_rays(29, 37, view)[fg]).sum(-1) <= 1e-6).all()  # face camera

    @pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (0.3, 0.5, 0.81), (-0.7, 0.1, 0.7),
                                        (0.0, 0.95, 0.312)])
    def test_planes_exact(self, device, normal):
        """A plane n.P = -c seen through every pixel: the analytic normal, to float32."""
        n = np.asarray(normal) / np.linalg.norm(normal)
        view = View(48, 32, 60.0)
        rays = view_rays(32, 48, view)
        depth = 3.0 / -(rays @ n)                    # plane n.P = -3, P = depth * ray
        depth = np.where(depth > 0, depth, np.inf)
        assert np.isfinite(depth).mean() > 0.5
        got = kernel_normals(depth.astype(np.float32), view, device)
        fg = np.isfinite(depth)
        err = np.abs(got[fg] - n).max()
        assert err < 2e-3, f"max component error {err}"
        np.testing.assert_allclose(normals_from_depth(depth, view)[fg], np.broadcast_to(
            n, got[fg].shape), atol=1e-9)

    def test_sphere(self, device):
        """On a sphere the one-sided difference follows a chord, not the tangent: its normal
        is off by about half the arc theta = chord / r to the neighbour used, in each axis.
        Inside the silhouette (2 pixels in) the error stays below 0.75 theta_max, theta_max
        the largest arc to a 4-neighbour (2-7 degrees at this size)."""
        gb, view = synthetic_gbuffer(160, 120)
        c, r = np.array([0.0, -0.7, -4.0]), 0.8
        p = gb["position"].astype(np.float64)
        on_sphere = (np.abs(np.linalg.norm(p - c, axis=-1) - r) < 1e-4) & (gb["mask"] > 0)
        from scipy.ndimage import binary_erosion
        inner = binary_erosion(on_sphere, iterations=2)
        assert inner.sum() > 300
        exact = (p - c) / r
        got = kernel_normals(gb["depth"], view, device).astype(np.float64)
        ang = np.arccos(np.clip((got * exact).sum(-1), -1, 1))
        chord = np.zeros(ang.shape)
        for axis in (0, 1):
            for step in (1, -1):
                chord = np.maximum(chord, np.linalg.norm(np.roll(p, step, axis) - p, axis=-1))
        with np.errstate(divide="ignore", invalid="ignore"):   # background: chord 0
            ratio = (ang / (chord / r))[inner]
        assert ratio.max() < 0.75, ratio.max()
        assert np.degrees(ang[inner]).max() < 5.0


# --------------------------------------------------------------------------------------
class TestInvariants:
    @pytest.mark.parametrize("params", [{}, {"falloff": "smooth", "contrast": 4},
                                        {"intensity": 4.0, "radius": 3.0, "bias": 0.0},
                                        {"radius": 1e-6}, {"radius": 1e6}])
    def test_finite_range_background(self, device, params):
        gb, view = random_depth_gbuffer(seed=2, background=0.3)
        for normal in (None, gb["normal"]):
            ao = sao(gb["depth"], view, normal=normal, device=device, **params)
            assert ao.dtype == np.float32 and ao.shape == gb["depth"].shape
            assert np.isfinite(ao).all() and (ao >= 0).all() and (ao <= 1).all()
            assert (ao[~np.isfinite(gb["depth"])] == 1.0).all()
        if params == {"radius": 1e-6}:
            assert (ao == 1.0).all()             # a vanishing radius sees no occluders

    def test_all_background(self, device):
        view = View(20, 10, 60.0)
        ao = sao(np.full((10, 20), np.inf, np.float32), view, device=device)
        assert (ao == 1.0).all()

    def test_deterministic_and_seeded(self, device):
        gb, view = synthetic_gbuffer(64, 48)
        a = sao(gb["depth"], view, device=device, seed=1, radius=1.0)
        b = sao(gb["depth"], view, device=device, seed=1, radius=1.0)
        c = sao(gb["depth"], view, device=device, seed=2, radius=1.0)
        np.testing.assert_array_equal(a, b)
        assert np.abs(a - c).max() > 1e-3

    def test_scale_invariant(self, device):
        """Scaling the scene and the radius by L leaves AO unchanged: every parameter but
        the radius is relative (sigma = intensity r, eps = epsilon r^2, beta per depth)."""
        gb, view = synthetic_gbuffer(64, 48)
        a = sao(gb["depth"], view, device=device, seed=3, radius=0.7)
        for L in (1e-3, 256.0):
            b = sao(gb["depth"] * np.float32(L), view, device=device, seed=3, radius=0.7 * L)
            diff = np.abs(a - b)
            assert (diff > 1e-4).mean() < 0.005 and diff.mean() < 1e-4, (L, diff.max())

    def test_radius_cut_drops_far_taps(self, device):
        """Taps farther than `radius` from p are dropped: floor points whose distance to
        the sphere exceeds the radius see no occluder at all (the floor's own taps have
        v.n = 0 and the bias)."""
        gb, view = synthetic_gbuffer(96, 64)
        ao = sao(gb["depth"], view, device=device, radius=0.3, seed=0)
        floor = (gb["normal"][..., 1] > 0.999) & (gb["mask"] > 0)
        c = np.array([0.0, -0.7, -4.0])
        far = floor & (np.linalg.norm(gb["position"] - c, axis=-1) > 0.8 + 0.3 + 0.05)
        assert far.sum() > 500
        assert (ao[far] > 0.999).all()


# --------------------------------------------------------------------------------------
class TestScenes:
    @pytest.mark.parametrize("normals", [False, True])
    def test_open_floor_mean_is_one(self, device, normals):
        out = render_sao(floor_scene(), device, size=(96, 64), normals=normals, radius=0.5)
        m = out["gbuffer.mask"] > 0
        assert m.mean() > 0.3
        assert abs(out["ao"][m].mean() - 1.0) <= 0.02, out["ao"][m].mean()
        assert (out["ao"][~m] == 1.0).all()

    def test_deeper_slot_is_darker(self, device):
        w = 1.0
        means = []
        for h in (0.3, 0.7, 1.4):
            scene = slot_scene(w, h)
            out = render_sao(scene, device, radius=1.0, samples=32)
            p, n, mask = world(scene, out)
            x = p[..., 0]
            inside = on_floor(p, n, mask) & (x > 0.1) & (x < w - 0.1)
            assert inside.sum() > 200
            means.append(float(out["ao"][inside].mean()))
        print("slot floor mean AO, h = 0.3, 0.7, 1.4:", means)
        assert means[0] > means[1] > means[2], means
        assert means[2] < 0.9

    def test_nearer_wall_is_darker(self, device):
        scene = wall_scene(1.0)
        out = render_sao(scene, device, size=(96, 96), radius=0.8, samples=32)
        p, n, mask = world(scene, out)
        floor = on_floor(p, n, mask) & (np.abs(p[..., 2]) < 1.5)
        d = np.abs(p[..., 0])
        bands = [floor & (d > lo) & (d < lo + 0.15) for lo in (0.05, 0.25, 0.45, 1.0)]
        assert all(b.sum() > 30 for b in bands)
        means = [float(out["ao"][b].mean()) for b in bands]
        print("floor mean AO by distance to the wall:", means)
        assert means[0] < means[1] < means[2] < means[3], means
        assert means[3] > 0.99            # beyond the radius the wall is not seen


# --------------------------------------------------------------------------------------
class TestPackagedGraph:
    def test_renders(self, device):
        scene = clao.scene.load_scene("demo")
        res = clao.render(scene, "sao", device=device, size=(96, 54))
        assert set(res.outputs) == {"ao_raw", "ao", "image", "image_no_ao"}
        mask = np.isfinite(clao.render(scene, "sao", device=device, size=(96, 54),
                                       outputs=["gbuffer.depth"]).outputs["gbuffer.depth"])
        for name in ("ao_raw", "ao"):
            a = res.outputs[name]
            assert np.isfinite(a).all() and (a >= 0).all() and (a <= 1).all()
            assert (a[~mask] == 1.0).all()
        nodes = [s["node"] for s in res.report["stages"]]
        assert nodes[:5] == ["gbuffer", "depth_mip", "sao", "blur_x", "blur_y"]
        assert res.report["stages"][2]["params"]["radius"] == 0.5
        # the AO radius is the graph's: --set sao.radius means the reference's max_distance
        res2 = clao.render(scene, "sao", device=device, size=(96, 54), outputs=["ao_raw"],
                           overrides={"sao.radius": 1.5})
        assert res2.outputs["ao_raw"][mask].mean() < res.outputs["ao_raw"][mask].mean()
        assert math.isclose(res2.report["stages"][2]["params"]["radius"], 1.5)


# --------------------------------------------------------------------------------------
VECTORISE_SCRIPT = r"""
import sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from conftest import synthetic_gbuffer
from helpers import kernel_normals
from clao.device import get_device, show_build_logs
from clao.stages.depth_mip import depth_mip
from clao.stages.sao import sao, sao_blur
show_build_logs(True)         # what the compiler says to stderr, as --debug shows it
dev = get_device(sys.argv[2])
gb, view = synthetic_gbuffer(40, 24)
sao(gb["depth"], view, device=dev)
sao(gb["depth"], view, normal=gb["normal"], device=dev, preset="high", falloff="smooth",
    contrast=2)
depth_mip(gb["depth"], device=dev)
kernel_normals(gb["depth"], view, dev)
"""


def test_pocl_vectorises_every_kernel(device):
    """PoCL's work-group vectoriser takes every loop of sao.cl (medium from depth; high
    with normals, smooth falloff, contrast 2), depth_mip.cl and depth_normals.cl (sao_blur.cl
    runs eight pixels a work-item in float8 lanes on CPUs and does not need it): a kernel it
    cannot vectorise runs several times slower on the CPU. Read from PoCL's own remarks
    (POCL_VECTORIZER_REMARKS), with its kernel cache off so that everything is compiled."""
    assert_pocl_vectorises(device, VECTORISE_SCRIPT)
