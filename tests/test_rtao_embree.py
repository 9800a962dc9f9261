"""`ao.rtao_embree`'s compiled ray generation against the float64 twins, and the
reflection of directions below the geometric plane (docs/conventions.md).

* The compiled pass (numba) gives the twin's rays bit for bit: `reference.sampling` points,
  mappings and `reflect_below_geometric` (shared with `ao.rtao`'s tests),
  `reference.common.onb_frisvad`, float32, the t > 0 step. The points are the twin's own
  integer functions, compiled; their shortcut (Sobol dimension 1 by a subset-parity
  transform, reversals that cancel left out) is checked against the twin's literal
  composition exactly, and the pass's polynomial sin/cos to 2 ulp of float64 (which leaves
  the float32 directions equal).
* A smooth-shaded subdivision-1 icosphere alone in space: AO exactly 1 on every pixel (the
  shading normals there deviate from the facets by up to ~19°, so without the reflection
  several % of the rays would enter the sphere), from several views and at several scales.
* The G-buffer's `primitive` port in place of the camera-ray pre-pass: the same origins,
  normals, steps and frames wherever the pre-pass's ray finds the G-buffer's triangle, and
  values that are not triangle indices refused.
"""
from __future__ import annotations

import numpy as np
import pytest

import clao
from clao.graph.spec import graph_from_text
from clao.reference import sampling as ref
from clao.jit import rtao_embree as passes
from clao.scene import scene_from_dict
from clao.stages import rtao_embree as rte


def twin_rays(origin, n, ng, tmin, pixel, seed, samples, cosine, far):
    """The float64 twin of `clao.jit.rtao_embree.ao_rays`, pixel-major (ray k: pixel
    k // samples): origins, directions, ranges, and the sampled directions before the
    reflection."""
    t, b = ref.onb_frisvad(n)
    ps = ref.pixel_seeds(int(pixel.max()) + 1, seed)[pixel]
    u = ref.sobol_owen_2d(np.arange(samples, dtype=np.uint32)[None, :], ps[:, None])
    loc = (ref.hemisphere_cosine if cosine else ref.hemisphere_uniform)(u)     # (P, S, 3)
    w = loc[..., 0:1] * t[:, None] + loc[..., 1:2] * b[:, None] + loc[..., 2:3] * n[:, None]
    sampled = w
    w = ref.reflect_below_geometric(w, np.broadcast_to(ng[:, None], w.shape))
    d = w.astype(np.float32).reshape(-1, 3)
    step = np.repeat(tmin, samples)
    o = np.repeat(origin, samples, 0) + d * step[:, None]
    return o, d, (np.float32(far) - step).astype(np.float32), sampled


def random_pixels(rng, count, with_ng):
    n = rng.normal(size=(count, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[:4] = [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, -1, 0]]         # frame edge cases
    if with_ng:     # geometric normals up to ~40° off the shading normal, some exactly it
        ng = n + rng.normal(scale=0.4, size=n.shape)
        ng /= np.linalg.norm(ng, axis=1, keepdims=True)
        ng[::7] = n[::7]
    else:
        ng = np.zeros_like(n)
    origin = rng.normal(scale=10.0, size=(count, 3)).astype(np.float32)
    tmin = (np.abs(origin).max(1) * 2.0 ** -22).astype(np.float32)
    pixel = np.sort(rng.choice(100000, count, replace=False)).astype(np.int64)
    return origin, n, ng, tmin, pixel


@pytest.mark.parametrize("samples", [5, 37])
@pytest.mark.parametrize("cosine", [True, False])
@pytest.mark.parametrize("with_ng", [False, True])
def test_ao_rays_match_twin(cosine, with_ng, samples):
    rng = np.random.default_rng(11 + cosine + 2 * with_ng + samples)
    count, seed, far = 600, 1234567, 2.5
    origin, n, ng, tmin, pixel = random_pixels(rng, count, with_ng)
    o_ref, d_ref, dist_ref, w = twin_rays(origin, n, ng, tmin, pixel, seed, samples, cosine,
                                          far)
    if with_ng:     # the reflection is exercised: some directions start below the plane
        below = (ng[:, None] * w).sum(-1) < -1e-9
        assert below.mean() > 0.01
    t, b = ref.onb_frisvad(n)
    frame = np.ascontiguousarray(np.concatenate([t, b, n], 1))
    with np.errstate(over="ignore"):
        seed_hash = np.uint64(ref.hash_u32(np.uint32(seed)))
    seeds = np.empty((3, count), np.uint64)
    passes.pixel_scramble_seeds(pixel, seed_hash, seeds)
    rays = rte.AORays(pixel, np.ascontiguousarray(origin.T), np.ascontiguousarray(frame.T),
                      np.ascontiguousarray(ng.T), seeds, tmin, samples, np.float32(far), cosine)
    want = [a.reshape(count, samples, -1) for a in (o_ref, d_ref, dist_ref)]
    # blocks of a few pixels x all samples, of one pixel x part of its samples (the
    # sample-inner loop), and a thread's sub-range of pixels
    for start, stop, size in ((0, count, 1000), (0, count, 20), (100, 130, 8192)):
        seen = np.zeros((count, samples), bool)
        for p0, p1, s0, s1 in rays.blocks(start, stop, size):
            m = (p1 - p0) * (s1 - s0)
            assert m <= size
            got = (np.full((m, 3), np.nan, np.float32), np.full((m, 3), np.nan, np.float32),
                   np.full(m, np.nan, np.float32))
            rays.generate(p0, p1, s0, s1, *got)
            for g, w in zip(got, want):
                block = w[p0:p1, s0:s1]
                if passes._sample_major.py_func(p1 - p0, s1 - s0):
                    block = block.transpose(1, 0, 2)
                np.testing.assert_array_equal(g, block.reshape(g.shape))
            seen[p0:p1, s0:s1] = True
        assert seen[start:stop].all() and not seen[:start].any() and not seen[stop:].any()


def _points():
    rng = np.random.default_rng(3)
    return np.concatenate([np.arange(4096), rng.integers(0, 2 ** 32, 100000),
                           [2 ** 32 - 1, 2 ** 31]]).astype(np.uint64)


def test_superset_parity_is_reversed_sobol_dim1():
    """The twin's shortcut, as numpy runs it and as numba compiles it for the passes."""
    import numba

    @numba.njit
    def parity(x):
        out = np.empty_like(x)
        for i in range(x.size):
            out[i] = ref.superset_parity_64(x[i])
        return out

    x = _points()
    want = ref.reverse_bits32(ref.sobol_dim1(x.astype(np.uint32))).astype(np.uint64)
    np.testing.assert_array_equal(ref.superset_parity_64(x), want)
    np.testing.assert_array_equal(parity(x), want)


def test_the_compiled_points_are_the_twins_sobol_owen_2d():
    """`sobol_owen_point_64` (the shortened composition the passes run) equals the twin's
    `sobol_owen_2d`, sampling.h's own steps, bit for bit: in numpy, and compiled by numba
    from the same function (with its seeds from `scramble_seeds_64`)."""
    import numba

    @numba.njit
    def points(index, pixel_seed):
        u = np.empty((index.size, 2))
        for k in range(index.size):
            si, sx, sy = ref.scramble_seeds_64(pixel_seed[k])
            u[k, 0], u[k, 1] = ref.sobol_owen_point_64(index[k], si, sx, sy)
        return u

    index = _points()
    pixel_seed = np.random.default_rng(4).integers(0, 2 ** 32, index.size).astype(np.uint64)
    want = ref.sobol_owen_2d(index.astype(np.uint32), pixel_seed.astype(np.uint32))
    np.testing.assert_array_equal(points(index, pixel_seed), want)
    u0, u1 = ref.sobol_owen_point_64(index, *ref.scramble_seeds_64(pixel_seed))
    np.testing.assert_array_equal(np.stack([u0, u1], -1), want)


def test_cos_sin_within_2_ulp():
    import numba

    @numba.njit
    def cos_sin(phi):
        c = np.empty_like(phi)
        s = np.empty_like(phi)
        for i in range(phi.size):
            c[i], s[i] = passes._cos_sin(phi[i])
        return c, s

    u = np.concatenate([np.arange(1 << 16) / 65536.0,
                        np.random.default_rng(5).integers(0, 1 << 24, 200000) / 16777216.0])
    phi = 2.0 * np.pi * u
    c, s = cos_sin(phi)
    for got, want in ((c, np.cos(phi)), (s, np.sin(phi))):
        ulp = np.spacing(np.maximum(np.abs(want), 2.0 ** -30))
        assert np.all(np.abs(got - want) <= 2 * ulp)
        np.testing.assert_array_equal(got.astype(np.float32)[np.abs(want) > 1e-6],
                                      want.astype(np.float32)[np.abs(want) > 1e-6])


# --------------------------------------------------------------------------------------
# docs/conventions.md: directions below the geometric plane are reflected into it
def lone_sphere(cam, scale):
    return scene_from_dict({
        "camera": {"position": [c * scale for c in cam], "look_at": [0, 0, 0], "fov_y": 40,
                   "near": 0.01 * scale, "far": 100 * scale},
        "objects": [{"primitive": "sphere", "radius": scale, "subdivisions": 1}]})


GRAPH = """
name: lone_sphere
nodes:
  gbuffer: {stage: gbuffer.embree}
  rtao:
    stage: ao.rtao_embree
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
    params: {samples: 256}
outputs: {ao: rtao.ao, mask: gbuffer.mask, normal: gbuffer.normal, position: gbuffer.position}
"""


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
@pytest.mark.parametrize("cam", [(0.0, 0.0, 3.5), (2.1, 1.7, 1.9), (0.3, 4.0, 0.2)])
def test_lone_icosphere_unoccluded(device, cam, scale):
    scene = lone_sphere(cam, scale)
    out = clao.render(scene, graph_from_text(GRAPH, "<test>"), device=device, size=(48, 40),
                      outputs=["ao", "mask", "normal"]).outputs
    fg = out["mask"] > 0
    assert fg.sum() > 300
    bad = out["ao"][fg] != 1.0
    assert not bad.any(), (f"{bad.sum()} of {fg.sum()} pixels below 1; min AO "
                           f"{out['ao'][fg].min()}")


def test_lone_icosphere_needs_the_reflection(device):
    """The test above can fail: on the same G-buffer, many shading-normal directions of the
    twin lie below the hit facet, and tracing them unreflected does occlude."""
    scene = lone_sphere((2.1, 1.7, 1.9), 1.0)
    out = clao.render(scene, graph_from_text(GRAPH, "<test>"), device=device, size=(48, 40),
                      outputs=["ao", "mask", "normal", "position"]).outputs
    fg = (out["mask"] > 0).reshape(-1)
    rays = rte.ao_ray_setup(scene, out["position"], out["normal"],
                            np.where(out["mask"] > 0, 1.0, np.inf).astype(np.float32),
                            samples=64)
    assert len(rays.flat) == fg.sum()
    unreflected = rte.AORays(rays.flat, rays.origin, rays.frame,
                             np.zeros_like(rays.geo_normal), rays.seeds, rays.tmin,
                             rays.samples, rays.far, rays.cosine)
    o = np.empty((rays.count, 3), np.float32)
    d = np.empty((rays.count, 3), np.float32)
    dist = np.empty(rays.count, np.float32)
    unreflected.generate(0, len(rays.flat), 0, rays.samples, o, d, dist)     # pixel-major
    assert not passes._sample_major.py_func(len(rays.flat), rays.samples)
    below = (d.reshape(-1, rays.samples, 3) * rays.geo_normal.T[:, None]).sum(-1) < 0
    assert below.mean() > 0.005
    from clao.embree import embree_scene
    hit = embree_scene(scene).run(o, d, query="OCCLUDED", dists=dist) >= 0
    assert hit.mean() > 0.005


def test_ray_origins_match_numpy():
    """The compiled pre-pass against the same steps in numpy (float64 where the pass is
    float64): world points and normals, the camera ray's triangle, the scale-aware offset,
    the frame, and the geometric normal (face normal turned to the camera; the shading
    normal where the camera ray finds nothing)."""
    from clao.embree import embree_scene
    from clao.stages import gbuffer_embree
    from clao.core.view import View
    from clao.stages.rtao import ORIGIN_OFFSET

    scene = lone_sphere((2.1, 1.7, 1.9), 1.0)
    view = View(40, 30, 40.0, 0.01, 100.0)
    gb = gbuffer_embree.embree_gbuffer(scene, view)
    pos, nrm = gb["position"].reshape(-1, 3), gb["normal"].reshape(-1, 3)
    pixels = np.flatnonzero(gb["mask"].reshape(-1) > 0)
    org, ng, tmin, frame = rte.ray_origins(gb["position"], gb["normal"], pixels, scene)

    inv = np.linalg.inv(scene.camera.view_matrix)
    rot = inv[:3, :3].astype(np.float32).astype(np.float64)
    cam = inv[:3, 3].astype(np.float32)
    pv = pos[pixels].astype(np.float64)
    p = pv @ rot.T + cam
    n = nrm[pixels].astype(np.float64) @ rot.T
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    np.testing.assert_allclose(frame[6:9].T, n, rtol=0, atol=1e-15)
    t, b = ref.onb_frisvad(frame[6:9].T)
    np.testing.assert_allclose(frame[0:3].T, t, rtol=0, atol=1e-15)
    np.testing.assert_allclose(frame[3:6].T, b, rtol=0, atol=1e-15)
    d = (p - cam).astype(np.float32)
    prim = embree_scene(scene).run(np.repeat(cam[None], len(d), 0), d, query="INTERSECT",
                                   dists=np.float32(2.0))
    assert (prim >= 0).mean() > 0.99
    tris = scene.triangles()
    scale = np.maximum(np.abs(p).max(1), np.abs(pv).max(1) + np.abs(cam).max())
    scale = np.where(prim >= 0, np.maximum(scale, np.abs(tris[prim]).reshape(-1, 9).max(1)),
                     scale)
    want = p + n * (scale * ORIGIN_OFFSET)[:, None]
    np.testing.assert_allclose(org.T, want, rtol=0, atol=4 * np.spacing(np.float32(
        np.abs(want).max())))
    np.testing.assert_array_equal(tmin, (np.abs(org).max(0) * 2.0 ** -22).astype(np.float32))
    v = np.concatenate([o.vertices[o.faces] for o in scene.objects]).astype(np.float64)
    g = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    g = g[np.maximum(prim, 0)]
    g = np.where(((cam - org.T.astype(np.float64)) * g).sum(1, keepdims=True) < 0, -g, g)
    g = np.where(prim[:, None] >= 0, g, n)
    np.testing.assert_allclose(ng.T, g, rtol=0, atol=1e-15)
    # they face the camera, and smooth shading tilts the shading normals off them
    assert np.all(((cam - org.T) * ng.T).sum(1) > 0)
    assert np.degrees(np.arccos(np.clip((ng * frame[6:9]).sum(0), -1, 1))).max() > 5


# --------------------------------------------------------------------------------------
# the G-buffer's `primitive` port in place of the camera-ray pre-pass
def origins_both_ways(scene, view):
    """ray_origins' outputs with and without gbuffer.embree's `primitive`, the pre-pass's
    camera-ray triangles and the G-buffer's, at the foreground pixels."""
    from clao.embree import embree_scene
    from clao.jit.rtao_embree import to_world
    from clao.stages import gbuffer_embree

    gb = gbuffer_embree.embree_gbuffer(scene, view)
    pixels = np.flatnonzero(gb["mask"].reshape(-1) > 0)
    old = rte.ray_origins(gb["position"], gb["normal"], pixels, scene)
    new = rte.ray_origins(gb["position"], gb["normal"], pixels, scene, gb["primitive"])
    # the pre-pass's own query, to tell which pixels its ray gave another triangle
    inv = np.linalg.inv(scene.camera.view_matrix)
    rot = np.ascontiguousarray(inv[:3, :3], np.float32)
    cam = np.ascontiguousarray(inv[:3, 3], np.float32)
    m = len(pixels)
    p, n, d = np.empty((m, 3), np.float32), np.empty((m, 3)), np.empty((m, 3), np.float32)
    to_world(gb["position"].reshape(-1, 3), gb["normal"].reshape(-1, 3), pixels, rot, cam,
             rot.astype(np.float64), p, n, d)
    camera_ray = embree_scene(scene).run(np.repeat(cam[None], m, 0), d, query="INTERSECT",
                                         dists=np.float32(2.0))
    return gb, pixels, old, new, camera_ray, gb["primitive"].reshape(-1)[pixels]


@pytest.mark.parametrize("cam", [(0.0, 0.0, 3.5), (2.1, 1.7, 1.9)])
def test_primitive_port_gives_the_pre_pass_origins(cam):
    """With the G-buffer's triangles the origins, geometric normals, steps and frames are
    the pre-pass's bit for bit, wherever its camera ray finds the G-buffer's triangle
    (every pixel here: the icosphere's facets meet at angles no rounding straddles)."""
    scene = lone_sphere(cam, 1.0)
    from clao.core.view import View
    _, pixels, old, new, camera_ray, prim = origins_both_ways(scene, View(64, 48, 40.0, 0.01,
                                                                          100.0))
    assert len(pixels) > 500
    np.testing.assert_array_equal(camera_ray, prim)
    for a, b, what in zip(old, new, ("origin", "geometric normal", "step", "frame")):
        np.testing.assert_array_equal(a, b, err_msg=what)


def test_primitive_port_on_sponza(shared_scenes):
    """On a real mesh the pre-pass's ray toward the float32 world point can land on the
    neighbour of the G-buffer's triangle at an edge: the outputs are identical at every
    other pixel, and those pixels are few (measured: 6 of 0.9 M at 1280x720)."""
    from clao.core.view import View
    scene = scene_from_dict({
        "camera": {"position": [-11.0, 2.2, -0.4], "look_at": [6.0, 4.0, 0.6], "fov_y": 65},
        "objects": [{"mesh": str(shared_scenes / "sponza_dabrovic.obj")}]})
    _, pixels, old, new, camera_ray, prim = origins_both_ways(scene, View(320, 180, 65.0, 0.05,
                                                                          1000.0))
    same = camera_ray == prim
    print(f"pixels whose camera ray finds another triangle: {(~same).sum()} of {len(same)}")
    assert (~same).mean() < 1e-3
    for a, b, what in zip(old, new, ("origin", "geometric normal", "step", "frame")):
        np.testing.assert_array_equal(a[..., same], b[..., same], err_msg=what)


PRIMITIVE_GRAPH = GRAPH.replace("depth: gbuffer.depth}",
                                "depth: gbuffer.depth, primitive: gbuffer.primitive}")


def test_stage_with_primitive_port_same_ao(device):
    """Through a graph: the stage with `primitive` connected gives the AO of the stage
    without it, pixel for pixel."""
    got = [clao.render("demo", graph_from_text(g, "<test>"), device=device, size=(64, 36),
                       outputs=["ao", "mask"]).outputs for g in (GRAPH, PRIMITIVE_GRAPH)]
    fg = got[0]["mask"] > 0
    assert fg.mean() > 0.3 and (got[0]["ao"][fg] < 0.9).mean() > 0.05   # occlusion to see
    np.testing.assert_array_equal(got[0]["ao"], got[1]["ao"])


@pytest.mark.parametrize("bad", ["depth", "fraction", "too large"])
def test_primitive_that_is_not_triangle_indices_is_a_user_error(bad):
    """The compiled pass indexes the triangle tables with the port's values unchecked, so
    anything but triangle indices of this scene is refused, with the fix."""
    from clao.errors import UserError
    from clao.stages import gbuffer_embree
    from clao.core.view import View
    scene = lone_sphere((2.1, 1.7, 1.9), 1.0)
    gb = gbuffer_embree.embree_gbuffer(scene, View(24, 16, 40.0, 0.01, 100.0))
    prim = {"depth": gb["depth"], "fraction": gb["primitive"] + 0.5,
            "too large": gb["primitive"] + scene.triangle_count}[bad]
    with pytest.raises(UserError, match="primitive.*fix: connect primitive"):
        rte.rtao_embree(scene, gb["position"], gb["normal"], gb["depth"], samples=4,
                        primitive=prim)
