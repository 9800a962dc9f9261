"""`gbuffer.embree`'s compiled passes against their plain versions: the primary rays
against `view_directions` (float64), the shading pass against `shade_hits` (numpy, the
same float32 operations, bit for bit) on the same Embree hits, on primitives (smooth and
flat triangles, misses, the near and far planes) and, where present, Sponza."""
from __future__ import annotations

import numpy as np
import pytest

from clao.embree import embree_scene
from clao.scene import load_scene, scene_from_dict
from clao.core.view import View
from clao.jit.gbuffer_embree import primary_rays, shade
from clao.core.view import view_directions
from clao.stages.gbuffer_embree import embree_gbuffer, scene_geometry, shade_hits


def rays_and_hits(scene, view):
    W, H = view.width, view.height
    t = view.tan_half
    xs = ((2.0 * (np.arange(W) + 0.5) / W - 1.0) * view.aspect * t).astype(np.float32)
    ys = ((1.0 - 2.0 * (np.arange(H) + 0.5) / H) * t).astype(np.float32)
    n = W * H
    d_view, org, d_world = (np.empty((n, 3), np.float32) for _ in range(3))
    t0 = np.empty(n, np.float32)
    rot = np.ascontiguousarray(scene.camera.view_matrix[:3, :3], np.float32)
    primary_rays(0, H, xs, ys, rot, scene.camera.position.astype(np.float32),
                 np.float32(view.near), d_view, org, d_world, t0)
    hits = embree_scene(scene).run(org, d_world, query="INTERSECT", output=1)
    return d_view, org, d_world, t0, hits


def scenes():
    """Smooth sphere, flat box, a plane that ends (background), also clipped by near/far."""
    scene = scene_from_dict({
        "camera": {"position": [2.5, 2.0, 4.0], "look_at": [0, 0.5, 0], "fov_y": 55},
        "objects": [{"primitive": "plane", "size": [4, 4]},
                    {"primitive": "sphere", "radius": 0.7, "subdivisions": 2,
                     "transform": {"translate": [-0.5, 0.7, 0]}},
                    {"primitive": "box", "extents": [0.8, 1.2, 0.6],
                     "transform": {"rotate": [0, 30, 0], "translate": [0.9, 0.6, -0.4]}}]})
    return [("primitives", scene, View(96, 54, 55.0, 0.05, 100.0)),
            ("primitives clipped", scene, View(64, 36, 55.0, 4.0, 5.4))]


def test_primary_rays_match_view_directions():
    scene = load_scene("demo")
    view = View(80, 45, 50.0, 0.3, 100.0)
    d_view, org, d_world, t0, _ = rays_and_hits(scene, view)
    rows, cols = np.divmod(np.arange(80 * 45), 80)
    want = view_directions(view, rows, cols)
    np.testing.assert_allclose(d_view, want, rtol=0, atol=3e-7)
    rot = scene.camera.view_matrix[:3, :3]
    np.testing.assert_allclose(d_world, want @ rot, rtol=0, atol=1e-6)
    np.testing.assert_allclose(t0, 0.3 / -want[:, 2], rtol=1e-6)
    np.testing.assert_allclose(org, scene.camera.position + (want @ rot) * t0[:, None],
                               rtol=0, atol=1e-5)


@pytest.mark.parametrize("which", [0, 1])
def test_shade_matches_shade_hits(which):
    name, scene, view = scenes()[which]
    d_view, _, _, t0, hits = rays_and_hits(scene, view)
    geo = scene_geometry(scene)
    n = len(d_view)
    prim = hits["primID"]
    t_hit = np.where(prim >= 0, hits["tfar"] + t0, np.inf).astype(np.float32)

    def background():
        return {"position": np.zeros((n, 3), np.float32), "normal": np.zeros((n, 3), np.float32),
                "albedo": np.zeros((n, 3), np.float32), "depth": np.full(n, np.inf, np.float32),
                "mask": np.zeros(n, np.float32)}
    want, got = background(), background()
    shade_hits(d_view, t_hit, prim, hits["u"], hits["v"], geo, view.near, view.far, want,
               slice(0, n))
    shade(d_view, t0, hits["tfar"], prim, hits["u"], hits["v"], geo.normal0, geo.normal_du,
          geo.normal_dv, geo.face_normals_view, geo.triangle_albedo, np.float32(view.near),
          np.float32(view.far), got["position"], got["normal"], got["albedo"], got["depth"],
          got["mask"])
    assert 0.05 < want["mask"].mean() < 0.95, name        # hits and background both
    for k in ("mask", "albedo", "depth", "position", "normal"):
        np.testing.assert_array_equal(got[k], want[k], err_msg=f"{name} {k}")


def test_empty_scene_is_background():
    scene = scene_from_dict({"camera": {"position": [0, 0, 5], "look_at": [0, 0, 0]},
                             "objects": []})
    gb = embree_gbuffer(scene, View(16, 8, 60.0, 0.1, 100.0))
    assert np.all(gb["depth"] == np.inf) and np.all(gb["mask"] == 0)
    assert not gb["normal"].any() and not gb["position"].any()


def test_sponza_matches_numpy_shading(shared_scenes):
    scene = scene_from_dict({
        "camera": {"position": [-11.0, 2.2, -0.4], "look_at": [6.0, 4.0, 0.6], "fov_y": 65},
        "objects": [{"mesh": str(shared_scenes / "sponza_dabrovic.obj")}]})
    view = View(160, 90, 65.0, 0.05, 1000.0)
    d_view, _, _, t0, hits = rays_and_hits(scene, view)
    geo = scene_geometry(scene)
    n = len(d_view)
    prim = hits["primID"]
    t_hit = np.where(prim >= 0, hits["tfar"] + t0, np.inf).astype(np.float32)
    want = {"position": np.zeros((n, 3), np.float32), "normal": np.zeros((n, 3), np.float32),
            "albedo": np.zeros((n, 3), np.float32), "depth": np.full(n, np.inf, np.float32),
            "mask": np.zeros(n, np.float32)}
    shade_hits(d_view, t_hit, prim, hits["u"], hits["v"], geo, view.near, view.far, want,
               slice(0, n))
    got = embree_gbuffer(scene, view)
    for k in ("mask", "depth", "position", "normal", "albedo"):
        np.testing.assert_array_equal(got[k].reshape(want[k].shape), want[k], err_msg=k)


@pytest.mark.parametrize("which", [0, 1])
def test_primitive_is_the_hit_triangle(which):
    """`primitive`: the primary ray's triangle where the G-buffer has a hit (inside near..
    far), -1 elsewhere (misses and hits clipped by the near or far plane alike)."""
    name, scene, view = scenes()[which]
    _, _, _, _, hits = rays_and_hits(scene, view)
    got = embree_gbuffer(scene, view)
    mask = got["mask"].reshape(-1) > 0
    prim = got["primitive"].reshape(-1)
    assert 0.05 < mask.mean() < 0.95, name
    np.testing.assert_array_equal(prim[mask], hits["primID"][mask].astype(np.float32))
    assert np.all(prim[~mask] == -1.0)
    if which == 1:                      # hits past the far plane are -1 too
        assert ((hits["primID"] >= 0) & ~mask).any()
