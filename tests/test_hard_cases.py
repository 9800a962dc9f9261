"""Hard cases stay finite and correct on every AO stage: the scene suite of hardcases.py,
invariances (scale, rigid motion of scene and camera together), tiny and odd image sizes,
one sample, tiny and huge radii, NaN in a user's G-buffer, and the blur's edge cases."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import clao
from clao.graph.spec import graph_from_text
from hardcases import AO_GRAPH, AO_OUTPUTS, CASES, build, length_overrides

GRAPH = graph_from_text(AO_GRAPH, "hard_cases.yaml")


def render_case(scene, device, L=1.0, **extra):
    overrides = {**length_overrides(L), **extra}
    return clao.render(scene, GRAPH, device=device, overrides=overrides).outputs


def check_invariants(out):
    bg = out["mask"] == 0
    for name in AO_OUTPUTS:
        ao = out[name]
        assert np.isfinite(ao).all(), f"{name}: non-finite values"
        assert ao.min() >= 0.0 and ao.max() <= 1.0, f"{name}: outside [0, 1]"
        assert (ao[bg] == 1.0).all(), f"{name}: background is not exactly 1"


@pytest.mark.parametrize("case", sorted(CASES))
def test_case_finite_in_range_background_one(case, tmp_path, device):
    scene, L = build(case, tmp_path)
    out = render_case(scene, device, L)
    check_invariants(out)
    # the two independent RT references agree within Monte Carlo error on every case
    m = out["mask"] > 0
    if m.sum() > 20:
        diff = out["rtao"][m].astype(np.float64) - out["rtao_embree"][m]
        assert abs(diff.mean()) < 0.02 and np.mean(np.abs(diff) > 0.25) < 0.02, case


@pytest.mark.parametrize("case", ["grazing_0.01deg", "grazing_89.99deg"])
def test_open_plane_is_unoccluded(case, tmp_path, device):
    """Nothing occludes an open plane: RT AO exactly 1 (no self-shadowing at grazing)."""
    scene, L = build(case, tmp_path)
    out = render_case(scene, device, L)
    m = out["mask"] > 0
    assert m.any()
    assert (out["rtao"][m] == 1.0).all() and (out["rtao_embree"][m] == 1.0).all()
    if case == "grazing_89.99deg":
        assert (out["ssao"][m] == 1.0).all()
    # at grazing incidence the seed's nearest-pixel depth test sees the plane's own depth
    # steps as occluders (a known screen-space limitation, in docs/hard_cases.md): finite
    # and in range is what is promised there, checked by check_invariants ...
    check_invariants(out)
    # ... and `depth_test: plane` (the tap's tangent-plane depth) removes it exactly
    plane = render_case(scene, device, L, **{"ssao.depth_test": "plane"})
    assert (plane["ssao"][m] == 1.0).all()


@pytest.mark.parametrize("case,ref", [("tiny_1e-4", 1.0), ("huge_1e4", 1.0),
                                      ("far_1e5", None), ("far_1e6", None)])
def test_scale_and_translation_invariance(case, ref, tmp_path, device):
    """Scaling (with every length parameter) or moving scene and camera together leaves AO
    unchanged within tolerance: the unit scene at the origin is the baseline."""
    from hardcases import far_away, scaled
    from clao.scene import scene_from_dict
    unit = scaled(1.0)
    unit["image"] = {"width": 40, "height": 24}
    base = render_case(scene_from_dict(unit), device, 1.0)
    scene, L = build(case, tmp_path)
    if ref is None:                       # translation: same unit scene, far from the origin
        moved = far_away(1e5 if case == "far_1e5" else 1e6)
        moved["camera"] = dict(moved["camera"])
        d = 1e5 if case == "far_1e5" else 1e6
        moved["camera"]["position"] = [d + 2, d * 0.5 + 2, d + 3]
        moved["camera"]["look_at"] = [d, d * 0.5 + 0.3, d]
        moved["camera"]["near"], moved["camera"]["far"] = 0.01, 1e3
        moved["image"] = {"width": 40, "height": 24}
        scene, L = scene_from_dict(moved), 1.0
    out = render_case(scene, device, L)
    same_mask = (base["mask"] > 0) == (out["mask"] > 0)
    assert same_mask.mean() > 0.99
    m = (base["mask"] > 0) & (out["mask"] > 0)
    # far from the origin float32 itself quantises the scene: ulp(1e5) = 0.008 and
    # ulp(1e6) = 0.06 of a unit-sized scene, so the bound grows with the distance
    tol_rt = {"far_1e5": 0.01, "far_1e6": 0.05}.get(case, 0.01)
    tol_ssao = {"far_1e5": 0.05, "far_1e6": 0.1}.get(case, 0.02)
    assert np.abs(out["rtao"][m] - base["rtao"][m]).mean() < tol_rt
    assert np.abs(out["rtao_embree"][m] - base["rtao"][m]).mean() < tol_rt + 0.01
    assert np.abs(out["ssao"][m] - base["ssao"][m]).mean() < tol_ssao


def test_rotation_invariance(tmp_path, device):
    """Rotating the scene and the camera together leaves AO unchanged."""
    from hardcases import scaled
    from clao.scene import scene_from_dict
    a = scaled(1.0)
    a["image"] = {"width": 40, "height": 24}
    b = scaled(1.0)
    b["image"] = a["image"]
    for obj in b["objects"]:
        t = obj.get("transform", {})
        obj["transform"] = {"matrix": (_rot_y(37.0) @ _matrix(t)).tolist()}
    R = _rot_y(37.0)[:3, :3]
    b["camera"] = dict(b["camera"], position=(R @ a["camera"]["position"]).tolist(),
                       look_at=(R @ np.array(a["camera"]["look_at"], float)).tolist())
    oa = render_case(scene_from_dict(a), device)
    ob = render_case(scene_from_dict(b), device)
    m = (oa["mask"] > 0) & (ob["mask"] > 0)
    assert np.mean((oa["mask"] > 0) == (ob["mask"] > 0)) > 0.99
    assert np.abs(oa["ssao"][m] - ob["ssao"][m]).mean() < 0.02
    assert np.abs(oa["rtao"][m] - ob["rtao"][m]).mean() < 0.02


def _rot_y(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    m = np.eye(4)
    m[0, 0], m[0, 2], m[2, 0], m[2, 2] = c, s, -s, c
    return m


def _matrix(t):
    from clao.scene import TransformSpec, transform_matrix
    return transform_matrix(TransformSpec(**t))


@pytest.mark.parametrize("extra", [{"ssao.samples": 1, "rtao.samples": 1,
                                    "rtao_embree.samples": 1},
                                   {"ssao.radius": 1e-6},
                                   {"ssao.radius": 1e6, "rtao.max_distance": 1e6},
                                   {"rtao.max_distance": 1e-6, "rtao_embree.max_distance": 1e-6}])
def test_extreme_parameters(extra, tmp_path, device):
    scene, L = build("inside_box", tmp_path)
    out = render_case(scene, device, 1.0, **extra)
    check_invariants(out)
    if extra.get("ssao.radius") == 1e-6:
        m = out["mask"] > 0
        assert out["ssao"][m].mean() > 0.95       # a vanishing radius sees no occluders
    if extra.get("rtao.max_distance") == 1e-6:
        m = out["mask"] > 0
        assert out["rtao"][m].mean() > 0.99


def test_float32_kernel_matches_float64_reference_on_hard_cases(tmp_path, device):
    """ssao.cl against its numpy float64 reference on hard G-buffers, not only easy ones."""
    from clao.reference.ssao import ssao_reference
    from clao.stages import run_stage
    from clao.stages.ssao import sample_arrays
    for case in ("grazing_0.01deg", "depth_jump_1000x", "far_1e5", "tiny_1e-4",
                 "size_997x13", "thin_sheets_needles"):
        scene, L = build(case, tmp_path)
        gb = clao.render(scene, GRAPH, device=device, outputs=[
            "position", "normal", "depth"]).outputs
        view = scene.view
        kernel, noise = sample_arrays(16, 4, 7)
        got = run_stage("ao.ssao", {k: gb[k] for k in ("position", "normal", "depth")}, view,
                        device, samples=16, radius=0.5 * L, bias=0.025 * L, seed=7)["ao"]
        ref = ssao_reference(gb["position"], gb["normal"], gb["depth"], view, kernel, noise,
                             0.5 * L, 0.025 * L)
        diff = np.abs(got - ref)
        # float32 vs float64: a sample may flip where the depth test is within rounding
        assert np.mean(diff > 1e-4) < 0.02, case
        assert diff.max() <= 3.0 / 16 + 1e-6, case


@pytest.mark.parametrize("case", ["depth_jump_1000x", "thin_sheets_needles", "tiny_1e-4"])
def test_plane_depth_test_matches_reference(case, tmp_path, device):
    from clao.reference.ssao import ssao_reference
    from clao.stages import run_stage
    from clao.stages.ssao import sample_arrays
    scene, L = build(case, tmp_path)
    gb = clao.render(scene, GRAPH, device=device,
                     outputs=["position", "normal", "depth"]).outputs
    kernel, noise = sample_arrays(16, 4, 2)
    got = run_stage("ao.ssao", dict(gb), scene.view, device, samples=16, radius=0.5 * L,
                    bias=0.025 * L, seed=2, depth_test="plane")["ao"]
    ref = ssao_reference(gb["position"], gb["normal"], gb["depth"], scene.view, kernel, noise,
                         0.5 * L, 0.025 * L, "plane")
    diff = np.abs(got - ref)
    assert np.mean(diff > 1e-4) < 0.02 and diff.max() <= 3.0 / 16 + 1e-6


def test_normals_parallel_to_noise_vectors(device):
    """Normals that equal a noise rotation vector (degenerate Gram–Schmidt) stay finite."""
    from clao.stages import View, run_stage
    from clao.stages.ssao import sample_arrays
    _, noise = sample_arrays(8, 4, 3)
    h, w = 8, 8
    view = View(w, h, 60.0)
    n = np.tile(noise, (2, 2, 1)).astype(np.float64)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n[..., 2] = np.where(n[..., 2] == 0, 1e-9, n[..., 2])     # nearly tangent to the view
    n[0, 0] = [0, 0, 0]                                        # a zero normal
    depth = np.full((h, w), 3.0)
    rows, cols = np.mgrid[0:h, 0:w]
    from clao.stages.gbuffer_embree import view_directions
    d = view_directions(view, rows, cols)
    pos = d * (depth / -d[..., 2])[..., None]
    ao = run_stage("ao.ssao", {"position": pos, "normal": n, "depth": depth}, view, device,
                   samples=8, seed=3)["ao"]
    assert np.isfinite(ao).all() and ao.min() >= 0 and ao.max() <= 1


class TestBlurEdges:
    def test_uniform_image_not_darkened_at_borders(self, device):
        from clao.stages.bilateral import bilateral_2d
        for shape in [(1, 1), (1, 17), (13, 1), (13, 997)]:
            src = np.full(shape, 0.7, np.float32)
            depth = np.full(shape, 5.0, np.float32)
            depth[..., ::3] = np.inf                        # background columns
            out = bilateral_2d(src, depth, radius=6, sigma=3.0, device=device)
            assert np.array_equal(out, src), shape

    def test_no_nan_from_finite_input_and_nan_does_not_spread(self, device):
        from clao.stages.bilateral import bilateral_2d
        rng = np.random.default_rng(1)
        src = rng.uniform(0, 1, (20, 30)).astype(np.float32)
        depth = rng.uniform(1, 1e4, (20, 30)).astype(np.float32)   # wild depth jumps
        depth[rng.uniform(size=depth.shape) < 0.2] = np.inf
        out = bilateral_2d(src, depth, radius=4, sigma=2.0, device=device)
        assert np.isfinite(out).all()
        src[10, 15] = np.nan
        out = bilateral_2d(src, depth, radius=4, sigma=2.0, device=device)
        assert np.isnan(out).sum() <= 1       # only the NaN pixel itself may stay NaN


def test_user_gbuffer_with_nan_never_spreads(tmp_path, device):
    """A user's G-buffer with NaN and inf: those pixels become background, AO finite."""
    rng = np.random.default_rng(0)
    h, w = 24, 32
    depth = rng.uniform(2, 3, (h, w)).astype(np.float32)
    depth[3, 4] = np.nan
    depth[5, 6] = -np.inf
    normal = np.zeros((h, w, 3), np.float32)
    normal[..., 2] = 1
    normal[7, 8] = np.nan
    normal[9, 10] = 0
    np.savez(tmp_path / "gb.npz", depth=depth, normal=normal, fov_y=60.0)
    text = f"""\
nodes:
  gbuffer: {{stage: gbuffer.load, params: {{path: '{tmp_path / 'gb.npz'}'}}}}
  ssao:
    stage: ao.ssao
    inputs: {{position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}}
  blur: {{stage: filter.bilateral, inputs: {{src: ssao.ao, depth: gbuffer.depth}}}}
outputs: {{ao: blur.out, mask: gbuffer.mask}}
"""
    out = clao.render("demo", graph_from_text(text, "g.yaml"), device=device).outputs
    assert np.isfinite(out["ao"]).all()
    for i, j in [(3, 4), (5, 6), (7, 8), (9, 10)]:
        assert out["mask"][i, j] == 0 and out["ao"][i, j] == 1
