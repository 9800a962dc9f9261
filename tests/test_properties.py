"""Property tests (hypothesis; CI uses the fixed "ci" profile of conftest.py): on random
G-buffers and random scenes every AO stage's output is finite, in [0, 1], and exactly 1 at
background; the blur never makes a NaN from finite input; SSAO is invariant to scaling the
scene with its length parameters."""
from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

import clao
from clao.graph.spec import graph_from_text
from clao.scene import scene_from_dict
from clao.stages import View, run_stage
from hardcases import AO_GRAPH, AO_OUTPUTS

GRAPH = graph_from_text(AO_GRAPH, "hard_cases.yaml")
sizes = st.tuples(st.integers(1, 29), st.integers(1, 23))


def random_gbuffer(rng, w, h, fov, background_fraction, depth_scale):
    view = View(w, h, fov)
    t = np.tan(np.radians(fov) / 2)
    j, i = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    ray = np.stack([(2 * j / w - 1) * (w / h) * t, (1 - 2 * i / h) * t, -np.ones_like(j)], -1)
    depth = depth_scale * np.exp(rng.uniform(-2, 3, (h, w)))     # jumps over ~e^5
    bg = rng.uniform(size=(h, w)) < background_fraction
    depth = np.where(bg, np.inf, depth)
    pos = np.where(bg[..., None], 0.0, ray * np.where(bg, 0, depth)[..., None])
    n = rng.normal(size=(h, w, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where((n * ray).sum(-1, keepdims=True) > 0, -n, n)      # facing the camera
    n = np.where(bg[..., None], 0.0, n)
    return view, pos.astype(np.float32), n.astype(np.float32), depth.astype(np.float32), bg


@given(size=sizes, seed=st.integers(0, 2**31 - 1), fov=st.floats(5, 150),
       bgf=st.floats(0, 1), scale=st.sampled_from([1e-4, 1.0, 1e4]),
       samples=st.sampled_from([1, 8]))
def test_ssao_and_blur_on_random_gbuffers(size, seed, fov, bgf, scale, samples):
    w, h = size
    rng = np.random.default_rng(seed)
    view, pos, n, depth, bg = random_gbuffer(rng, w, h, fov, bgf, scale)
    inputs = {"position": pos, "normal": n, "depth": depth}
    ao = run_stage("ao.ssao", inputs, view, "cpu", samples=samples, radius=0.5 * scale,
                   bias=0.025 * scale, seed=seed % 1000)["ao"]
    assert np.isfinite(ao).all() and ao.min() >= 0 and ao.max() <= 1
    assert (ao[bg] == 1).all()
    plane = run_stage("ao.ssao", inputs, view, "cpu", samples=samples, radius=0.5 * scale,
                      bias=0.025 * scale, seed=seed % 1000, depth_test="plane")["ao"]
    assert np.isfinite(plane).all() and (plane[bg] == 1).all()
    # scale invariance: the same G-buffer and parameters in other units
    k = 1000.0
    scaled = run_stage("ao.ssao", {"position": pos * k, "normal": n, "depth": depth * k}, view,
                       "cpu", samples=samples, radius=0.5 * scale * k, bias=0.025 * scale * k,
                       seed=seed % 1000)["ao"]
    assert np.mean(np.abs(scaled - ao) > 1e-6) < 0.05
    for axis in ("x", "y"):
        out = run_stage("filter.bilateral", {"src": ao, "depth": depth}, view, "cpu",
                        axis=axis, radius=3, sigma=1.5)["out"]
        assert np.isfinite(out).all() and out.min() >= 0 and out.max() <= 1
        assert (out[bg] == ao[bg]).all()


def _random_scene(data, w, h):
    objects = [{"primitive": "plane", "size": [20, 20]}]
    for _ in range(data.draw(st.integers(0, 4))):
        kind = data.draw(st.sampled_from(["box", "sphere", "cylinder"]))
        pos = [data.draw(st.floats(-2, 2)), data.draw(st.floats(-0.5, 2)),
               data.draw(st.floats(-2, 2))]
        obj = {"primitive": kind, "transform": {
            "translate": pos, "rotate": [data.draw(st.floats(-180, 180)) for _ in range(3)],
            "scale": data.draw(st.floats(0.05, 2))}}
        if kind == "box":
            obj["extents"] = [data.draw(st.floats(0.01, 2)) for _ in range(3)]
        elif kind == "sphere":
            obj["radius"] = data.draw(st.floats(0.01, 1.5))
            obj["subdivisions"] = 1
        else:
            obj["radius"] = data.draw(st.floats(0.01, 1))
            obj["height"] = data.draw(st.floats(0.01, 3))
            obj["sections"] = 8
        objects.append(obj)
    cam = [data.draw(st.floats(-6, 6)), data.draw(st.floats(0.1, 6)), data.draw(st.floats(3, 8))]
    return scene_from_dict({"camera": {"position": cam, "look_at": [0, 0.3, 0],
                                       "fov_y": data.draw(st.floats(20, 120))},
                            "image": {"width": w, "height": h}, "objects": objects})


@given(data=st.data(), size=sizes)
def test_every_ao_stage_on_random_scenes(data, size):
    scene = _random_scene(data, *size)
    out = clao.render(scene, GRAPH, device="cpu", overrides={
        "rtao.samples": 8, "rtao_embree.samples": 8, "ssao.samples": 8}).outputs
    bg = out["mask"] == 0
    for name in AO_OUTPUTS:
        ao = out[name]
        assert np.isfinite(ao).all() and ao.min() >= 0 and ao.max() <= 1, name
        assert (ao[bg] == 1).all(), name
