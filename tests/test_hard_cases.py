"""Hard cases stay finite and correct on every AO stage: the scene suite of hardcases.py,
invariances (scale, rigid motion of scene and camera together), tiny and odd image sizes,
one sample, tiny and huge radii, NaN in a user's G-buffer, and the blur's edge cases.

The techniques are not listed here: `hardcases.TECHNIQUES` is every `ao.*` stage with a
packaged graph, and each stage declares its own open-plane tolerance (`Stage` docstring)."""
from __future__ import annotations

import annotated_types
import numpy as np
import pytest

import clao
from clao.graph.spec import graph_from_text
from clao.core.params import ROLE_AO_RADIUS, ROLE_SEED, param_roles, params_with_role
from hardcases import (AO_GRAPH, AO_OUTPUTS, CASES, GRAPHS_ENV, REFERENCES, TECHNIQUES,
                       ao_graph_text, build, graph_sources, length_overrides)

GRAPH = graph_from_text(AO_GRAPH, "hard_cases.yaml")
AO_NODES = [t.node for t in TECHNIQUES] + list(REFERENCES)


def render_case(scene, device, L=1.0, **extra):
    overrides = {**length_overrides(L, GRAPH), **extra}
    return clao.render(scene, GRAPH, device=device, overrides=overrides).outputs


def check_invariants(out, names=AO_OUTPUTS):
    bg = out["mask"] == 0
    for name in names:
        ao = out[name]
        assert np.isfinite(ao).all(), f"{name}: non-finite values"
        assert ao.min() >= 0.0 and ao.max() <= 1.0, f"{name}: outside [0, 1]"
        assert (ao[bg] == 1.0).all(), f"{name}: background is not exactly 1"


def test_every_packaged_technique_is_in_the_suite():
    """The suite is driven by the packaged graphs (or those of $CLAO_HARDCASE_GRAPHS): each
    one with an AO node that is not a reference contributes a technique, and of the
    packaged ones the seed's SSAO is among them."""
    import os

    from clao.graph.spec import load_graph
    graphs = {t.graph for t in TECHNIQUES}
    from hardcases import is_sequence_graph
    for source in graph_sources():
        g = load_graph(source)
        stages = {s.stage for s in g.nodes.values()}
        if any(st.startswith("ao.") and st not in REFERENCES.values() for st in stages):
            assert (g.name in graphs) != is_sequence_graph(g), source
    if not os.environ.get(GRAPHS_ENV):
        assert "ao.ssao" in {t.stage.name for t in TECHNIQUES}
    assert TECHNIQUES and len(set(AO_OUTPUTS)) == len(AO_OUTPUTS)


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


def _open_plane_deficit(out, name, m) -> float:
    """Mean of 1 − AO over the plane: 0 exactly when every pixel is 1 (AO <= 1)."""
    return float(np.mean(1.0 - out[name][m].astype(np.float64)))


@pytest.mark.parametrize("case", ["grazing_0.01deg", "grazing_89.99deg"])
def test_open_plane_is_unoccluded(case, tmp_path, device):
    """Nothing occludes an open plane: RT AO exactly 1 (no self-shadowing at grazing), and
    each technique within its own `open_plane_tolerance`: exactly 1 for SSAO, a mean within
    2e-3 of 1 for the slice methods, 1e-4 for SAO. At grazing incidence a technique may need its
    `open_plane_params` (SSAO's seed nearest-pixel depth test, `depth_test: nearest`, sees
    the plane's own depth steps as occluders, a known limit in docs/hard_cases.md; its
    default `gradient` test and `plane` remove it)."""
    scene, L = build(case, tmp_path)
    out = render_case(scene, device, L)
    m = out["mask"] > 0
    assert m.any()
    assert (out["rtao"][m] == 1.0).all() and (out["rtao_embree"][m] == 1.0).all()
    check_invariants(out)
    tuned = {f"{t.node}.{k}": v for t in TECHNIQUES for k, v in t.stage.open_plane_params.items()}
    if tuned:
        out_tuned = render_case(scene, device, L, **tuned)
        check_invariants(out_tuned)
    for t in TECHNIQUES:
        tol = t.stage.open_plane_tolerance
        for name in t.outputs:
            got = _open_plane_deficit(out_tuned if t.stage.open_plane_params else out, name, m)
            assert got <= tol, f"{name} ({t.stage.name}): mean 1 - AO = {got:.4g} > {tol}"
            if case == "grazing_89.99deg":        # seen from above, the defaults suffice
                got = _open_plane_deficit(out, name, m)
                assert got <= tol, f"{name} ({t.stage.name}), defaults: {got:.4g} > {tol}"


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
    tol_screen = {"far_1e5": 0.05, "far_1e6": 0.1}.get(case, 0.02)
    assert np.abs(out["rtao"][m] - base["rtao"][m]).mean() < tol_rt
    assert np.abs(out["rtao_embree"][m] - base["rtao"][m]).mean() < tol_rt + 0.01
    for t in TECHNIQUES:
        for name in t.outputs:
            assert np.abs(out[name][m] - base[name][m]).mean() < tol_screen, name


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
    for name in [o for t in TECHNIQUES for o in t.outputs] + ["rtao"]:
        assert np.abs(oa[name][m] - ob[name][m]).mean() < 0.02, name


def _rot_y(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    m = np.eye(4)
    m[0, 0], m[0, 2], m[2, 0], m[2, 2] = c, s, -s, c
    return m


def _matrix(t):
    from clao.scene import TransformSpec, transform_matrix
    return transform_matrix(TransformSpec(**t))


def _smallest_counts() -> dict:
    """Every integer parameter of every AO node at its smallest allowed value (one sample,
    one slice, one step, ...): read from the models' bounds, seeds aside."""
    out = {}
    for node in AO_NODES:
        params = GRAPH.nodes[node].stage_cls.Params
        roles = param_roles(params)
        for name, f in params.model_fields.items():
            if f.annotation is not int or roles.get(name) == ROLE_SEED:
                continue
            for bound in f.metadata:
                if isinstance(bound, annotated_types.Ge):
                    out[f"{node}.{name}"] = int(bound.ge)
                elif isinstance(bound, annotated_types.Gt):
                    out[f"{node}.{name}"] = int(bound.gt) + 1
    return out


def _radii(value: float) -> dict:
    """The AO radius (`ao_radius` role) of every AO node, references included, at `value`."""
    return {f"{node}.{name}": value for node in AO_NODES
            for name in params_with_role(GRAPH.nodes[node].stage_cls.Params, ROLE_AO_RADIUS)}


@pytest.mark.parametrize("extra", ["fewest", "radius_1e-6", "radius_1e6"])
def test_extreme_parameters(extra, tmp_path, device):
    scene, L = build("inside_box", tmp_path)
    overrides = {"fewest": _smallest_counts, "radius_1e-6": lambda: _radii(1e-6),
                 "radius_1e6": lambda: _radii(1e6)}[extra]()
    if extra == "fewest":
        assert "rtao.samples" in overrides            # the bounds were found
    out = render_case(scene, device, 1.0, **overrides)
    check_invariants(out)
    if extra == "radius_1e-6":
        m = out["mask"] > 0
        for t in TECHNIQUES:          # a vanishing radius sees no occluders
            for name in t.outputs:
                assert out[name][m].mean() > 0.95, name
        assert out["rtao"][m].mean() > 0.99 and out["rtao_embree"][m].mean() > 0.99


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
    from clao.core.view import view_directions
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
    """A user's G-buffer with NaN and inf: those pixels become background, and every
    technique's AO (raw and denoised) is finite there and 1."""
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
    text = ao_graph_text({"stage": "gbuffer.load", "params": {"path": str(tmp_path / "gb.npz")}},
                         references=False)
    out = clao.render("demo", graph_from_text(text, "g.yaml"), device=device).outputs
    names = [o for t in TECHNIQUES for o in t.outputs]
    check_invariants(out, names)
    for name in names:
        for i, j in [(3, 4), (5, 6), (7, 8), (9, 10)]:
            assert out["mask"][i, j] == 0 and out[name][i, j] == 1, name
