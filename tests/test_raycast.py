"""`gbuffer.raycast` (primary rays through the BVH, on every `device`) against
`gbuffer.embree`, on the demo scene and on real meshes, and its clipping and background.

Both trace the same ray per pixel centre from the near plane, in float32, with different
triangle tests, so they may disagree where a ray passes within rounding of a triangle edge:
  * mask: identical except at most 0.1% of pixels, each on a silhouette (a pixel with a
    neighbour of the other mask value);
  * depth and position: within 1e-5 relative (|Δ| / |value|) on >= 99.9% of the pixels
    both hit (the rest: edge pixels that hit the neighbouring triangle across a depth
    step);
  * normal: dot > 0.999 wherever both hit, except at pixels where the hit point lies on
    (within rounding of) more than one surface: a crease, where the ray meets the edge
    between two faces and either face's normal is right. There each G-buffer's normal must
    be that of a triangle through its hit point (`normals_explained`). The Cornell box's
    floor-wall creases lie on an image diagonal, so a fixed share of the pixels (7 of 9000
    at 96 x 96 on PoCL; more on other CPUs) is such an edge: a share threshold measured
    float32 luck, not correctness;
  * albedo: equal on >= 99.9% of them.
Images are >= 96 pixels across so that a crease seen end-on (the Cornell box's floor edges
lie on image diagonals) stays below 0.1% of the pixels.
The synthetic-scene tests run once per BVH layout (`bvh: binary | wide`, forced), so both
traversals are covered whatever this device would pick; the real-mesh ones use `auto`.
"""
from __future__ import annotations

import numpy as np
import pytest

import clao
from clao.graph.spec import graph_from_text
from clao.scene import load_scene, scene_from_dict
from helpers import real_scene

PORTS = ("position", "normal", "albedo", "depth", "mask")


LAYOUTS = ("binary", "wide")


def gbuffer_graph(stage, layout=None):
    outs = ", ".join(f"{p}: gbuffer.{p}" for p in PORTS)
    params = f", params: {{bvh: {layout}}}" if layout else ""
    return graph_from_text(f"name: gb\nnodes:\n  gbuffer: {{stage: {stage}{params}}}\n"
                           f"outputs: {{{outs}}}\n", "<gbuffer graph>")


def gbuffers(scene, device, size, layout=None):
    """(gbuffer.raycast with BVH `layout` (None: auto), gbuffer.embree) outputs."""
    return [clao.render(scene, gbuffer_graph(s, lay), device=device, size=size).outputs
            for s, lay in (("gbuffer.raycast", layout), ("gbuffer.embree", None))]


def assert_background(out):
    """docs/conventions.md: at background pixels depth +inf, position, normal and albedo 0, mask 0."""
    bg = out["mask"] == 0
    assert np.all(out["mask"][~bg] == 1.0)
    assert np.all(np.isposinf(out["depth"][bg]))
    for k in ("position", "normal", "albedo"):
        assert np.all(out[k][bg] == 0.0), k
    fg = ~bg
    assert np.all(np.isfinite(out["depth"][fg]) & (out["depth"][fg] > 0))
    np.testing.assert_allclose(np.linalg.norm(out["normal"][fg], axis=-1), 1.0, atol=1e-5)
    # depth is -z of the position; normals face the camera
    np.testing.assert_allclose(out["depth"][fg], -out["position"][fg][:, 2], rtol=1e-6)
    assert np.all((out["normal"][fg] * out["position"][fg]).sum(-1) <= 1e-6)
    return bg


def silhouette(mask):
    """Pixels with a 4- or 8-neighbour of the other mask value."""
    m = np.pad(mask, 1, mode="edge")
    h, w = mask.shape
    edge = np.zeros_like(mask)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            edge |= m[1 + di:1 + di + h, 1 + dj:1 + dj + w] != mask
    return edge


def normals_explained(scene, out, pixels, tol=1e-5, bary_tol=1e-4):
    """For each pixel (row, col), whether `out`'s normal is the normal (interpolated where
    smooth, facing the camera) of some triangle that passes through `out`'s hit point."""
    view = scene.camera.view_matrix
    rot = view[:3, :3]
    tris = scene.triangles().astype(np.float64) @ rot.T + view[:3, 3]       # view space
    corners = scene.corner_normals().astype(np.float64) @ rot.T
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    ng = np.cross(e1, e2)
    ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    det = d11 * d22 - d12 * d12
    scale = np.abs(tris).reshape(len(tris), -1).max(1)
    ok = []
    for i, j in pixels:
        p, n = out["position"][i, j].astype(np.float64), out["normal"][i, j]
        q = p - v0
        on_plane = np.abs((q * ng).sum(1)) <= tol * np.maximum(scale, np.abs(p).max())
        b1 = ((q * e1).sum(1) * d22 - (q * e2).sum(1) * d12) / det
        b2 = ((q * e2).sum(1) * d11 - (q * e1).sum(1) * d12) / det
        inside = on_plane & (b1 >= -bary_tol) & (b2 >= -bary_tol) & (b1 + b2 <= 1 + bary_tol)
        k = np.flatnonzero(inside)
        cand = ((1 - b1[k] - b2[k])[:, None] * corners[k, 0] + b1[k, None] * corners[k, 1]
                + b2[k, None] * corners[k, 2])
        cand /= np.maximum(np.linalg.norm(cand, axis=1, keepdims=True), 1e-300)
        cand *= np.where((cand * p).sum(1) > 0, -1.0, 1.0)[:, None]        # face the camera
        ok.append(bool(len(k)) and bool(((cand * n).sum(1) > 0.999).any()))
    return np.array(ok, bool)


def compare(a, b, what, scene=None):
    ma, mb = a["mask"] > 0, b["mask"] > 0
    bad_mask = ma != mb
    assert bad_mask.mean() <= 0.001, f"{what}: {bad_mask.sum()} mask pixels differ"
    assert np.all(silhouette(mb)[bad_mask]), f"{what}: mask differs away from a silhouette"
    both = ma & mb
    assert both.sum() > 0.2 * both.size
    rel_d = np.abs(a["depth"][both] - b["depth"][both]) / b["depth"][both]
    rel_p = (np.linalg.norm(a["position"][both] - b["position"][both], axis=-1)
             / np.linalg.norm(b["position"][both], axis=-1))
    dot = (a["normal"][both] * b["normal"][both]).sum(-1)
    alb = np.all(a["albedo"][both] == b["albedo"][both], axis=-1)
    print(f"{what}: mask differs {bad_mask.sum()} px; depth rel > 1e-5 {np.mean(rel_d > 1e-5):.5f}"
          f" (median {np.median(rel_d):.1e}); normal dot < 0.999 {np.mean(dot < 0.999):.5f};"
          f" albedo differs {1 - alb.mean():.5f}")
    assert np.mean(rel_d <= 1e-5) >= 0.999, f"{what}: depth"
    assert np.mean(rel_p <= 1e-5) >= 0.999, f"{what}: position"
    if scene is None:
        assert np.mean(dot > 0.999) >= 0.999, f"{what}: normals"
    else:
        differ = np.argwhere(both & ((a["normal"] * b["normal"]).sum(-1) <= 0.999))
        for name, out in (("gbuffer.raycast", a), ("gbuffer.embree", b)):
            wrong = differ[~normals_explained(scene, out, differ)]
            assert not len(wrong), (f"{what}: {name}'s normal is no surface's at its hit "
                                    f"point at pixels {wrong[:10].tolist()}")
        assert np.mean(dot > 0.999) >= 0.99, f"{what}: normals differ on many crease pixels"
    assert alb.mean() >= 0.999, f"{what}: albedo"


@pytest.mark.parametrize("layout", LAYOUTS)
def test_demo_matches_embree(device, layout):
    scene = load_scene("demo")
    a, b = gbuffers(scene, device, (160, 90), layout)
    assert_background(a)
    compare(a, b, "demo", scene)


@pytest.mark.parametrize("name,size", [("cornell", (96, 96)), ("bunny", (96, 96)),
                                       ("sponza", (128, 72))])
def test_real_meshes_match_embree(device, shared_scenes, name, size):
    scene = real_scene(shared_scenes, name)
    a, b = gbuffers(scene, device, size)
    assert_background(a)
    assert_background(b)
    compare(a, b, name, scene)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_near_far_clipping(device, layout):
    """Hits with depth outside [near, far] are background; rays start on the near plane, so
    what lies behind a clipped object shows through it, as in gbuffer.embree."""
    scene = scene_from_dict({
        "camera": {"position": [0, 2, 6], "look_at": [0, 0, 0], "fov_y": 60, "near": 3.0,
                   "far": 8.0},
        "objects": [{"primitive": "plane", "size": [40, 40]},
                    # a box straddling the near plane, in front of the floor
                    {"primitive": "box", "extents": [1.5, 1.5, 1.5],
                     "transform": {"translate": [0, 1.2, 3.3]}}]})
    a, b = gbuffers(scene, device, (96, 64), layout)
    bg = assert_background(a)
    fg = ~bg
    assert bg.any() and fg.any()
    assert a["depth"][fg].min() >= 3.0 and a["depth"][fg].max() <= 8.0
    assert a["depth"][fg].min() < 3.3 and a["depth"][fg].max() > 7.7     # both planes bite
    # rows near the bottom see the floor nearer than `near`: clipped even though the floor
    # continues; the box's front is clipped, its inside back faces are seen through the cut
    assert bg[-1].all()
    compare(a, b, "near/far")


@pytest.mark.parametrize("layout", LAYOUTS)
def test_empty_region_and_empty_scene(device, layout):
    """A camera looking away from everything, and a scene with no objects at all: every
    pixel background, exactly as docs/conventions.md says."""
    away = scene_from_dict({
        "camera": {"position": [0, 1, 0], "look_at": [0, 5, 1], "fov_y": 60},
        "objects": [{"primitive": "plane", "size": [10, 10]},
                    {"primitive": "sphere", "radius": 1, "transform": {"translate": [0, 1, -5]}}]})
    empty = scene_from_dict({"camera": {"position": [0, 1, 3]}, "objects": []})
    for scene in (away, empty):
        a, b = gbuffers(scene, device, (32, 24), layout)
        for out in (a, b):
            assert np.all(assert_background(out))


def test_crease_normals_are_checked_against_the_scene():
    """`normals_explained` accepts either face's normal on a crease and rejects a normal
    that no triangle through the hit point has (so the crease allowance hides no bug)."""
    scene = scene_from_dict({"camera": {"position": [2, 2, 3], "look_at": [0, 0, 0]},
                             "objects": [{"primitive": "box", "extents": [1, 1, 1]}]})
    view = scene.camera.view_matrix
    edge = np.array([0.5, 0.5, 0.1])                    # on the edge of faces +x and +y
    p = view[:3, :3] @ edge + view[:3, 3]
    out = {"position": p[None, None].astype(np.float32)}
    for world_n, expect in (([1, 0, 0], True), ([0, 1, 0], True), ([0, 0, 1], False),
                            ([0.7071, 0.7071, 0], False)):
        out["normal"] = (view[:3, :3] @ np.array(world_n, float))[None, None]
        assert normals_explained(scene, out, [(0, 0)])[0] == expect, world_n
