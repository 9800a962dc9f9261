"""`ao.ssrt` (screen-space ray-traced AO) against its numpy float64 twin, and what it
promises: background 1, the Hi-Z march close to the texel walk, the second depth layer as
true thickness, the presets, the packaged graph.

Tolerances. Kernel and twin make the same discrete choices (which texel, hit or not) from
float32 and float64 arithmetic, so a ray whose test sits on a boundary can flip: per image,
at most 1 % of the pixels may differ at all, and the mean |difference| is at most 1e-3 (one
flipped ray of 16 on 1.6 % of the pixels). On the G-buffers here they agree exactly on both
CPU runtimes."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_gbuffer
from seeds import get_seed, seed_note

import clao
from clao.graph.spec import graph_from_text, load_graph
from clao.reference.depth_mip import depth_mip_min_reference
from clao.reference.ssrt import ray_directions, ssrt_reference
from clao.stages import ROLE_AO_RADIUS, param_roles
from clao.stages.ssrt import PRESETS, SSRTParams, ssrt

MAX_DIFFERING = 0.01
MAX_MEAN_DIFF = 1e-3

THIN_SCENE = {
    "camera": {"position": [0.0, 1.2, 2.6], "look_at": [0.0, 0.4, 0.0], "fov_y": 50},
    "image": {"width": 96, "height": 64},
    "objects": [{"primitive": "plane", "size": [8, 8]},
                {"primitive": "plane", "size": [6, 3],
                 "transform": {"rotate": [90, 0, 0], "translate": [0, 1.5, -1.0]}},
                {"primitive": "box", "extents": [0.8, 0.8, 0.02],
                 "transform": {"rotate": [0, 20, 0], "translate": [-0.4, 0.4, -0.2]}},
                {"primitive": "box", "extents": [0.04, 1.0, 0.04],
                 "transform": {"translate": [0.5, 0.5, 0.1]}}]}

LAYERED = """
nodes:
  gbuffer: {stage: gbuffer.embree, params: {layers: 2}}
  rtao: {stage: ao.rtao_embree, inputs: {position: gbuffer.position, normal: gbuffer.normal,
                                         depth: gbuffer.depth},
         params: {samples: 256, max_distance: 0.5, seed: 1}}
outputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth,
          depth2: gbuffer.depth2, mask: gbuffer.mask, rtao: rtao.ao}
"""


def layered_gbuffer(scene=THIN_SCENE):
    res = clao.render(clao.scene.scene_from_dict(scene), graph_from_text(LAYERED, "l.yaml"),
                      device="cpu", outputs=["position", "normal", "depth", "depth2", "mask",
                                             "rtao"])
    return res.outputs, res.view


def assert_twin(got, want, note=""):
    diff = np.abs(got.astype(np.float64) - want)
    differing = float(np.mean(diff > 1e-6))
    assert differing <= MAX_DIFFERING, f"{differing:.2%} of pixels differ {note}"
    assert float(diff.mean()) <= MAX_MEAN_DIFF, f"mean |diff| {diff.mean():.3g} {note}"


class TestAgainstTwin:
    @pytest.mark.parametrize("march", ["linear", "hiz"])
    def test_synthetic(self, device, march):
        seed = get_seed()
        gb, view = synthetic_gbuffer(64, 48, seed=seed % 1000)
        args = (gb["position"], gb["normal"], gb["depth"], view)
        got = ssrt(*args, radius=1.0, rays=16, seed=seed, march=march, device=device)
        chain = depth_mip_min_reference(gb["depth"], 6)
        want = ssrt_reference(*args, radius=1.0, rays=16, seed=seed, mip=chain,
                              max_level=5 if march == "hiz" else 0)
        assert_twin(got, want, seed_note(seed))
        assert got.min() < 0.9          # the sphere's contact with the floor occludes

    @pytest.mark.parametrize("layers", [1, 2])
    def test_real_gbuffer(self, device, layers):
        seed = get_seed()
        gb, view = layered_gbuffer()
        args = (gb["position"], gb["normal"], gb["depth"], view)
        d2 = gb["depth2"] if layers == 2 else None
        got = ssrt(*args, radius=0.5, rays=8, seed=seed, depth2=d2, device=device)
        want = ssrt_reference(*args, radius=0.5, rays=8, seed=seed, depth2=d2, max_level=5,
                              mip=depth_mip_min_reference(gb["depth"], 6))
        assert_twin(got, want, seed_note(seed))

    def test_thickness_and_steps(self, device):
        seed = get_seed()
        gb, view = synthetic_gbuffer(48, 32)
        args = (gb["position"], gb["normal"], gb["depth"], view)
        for kw in ({"thickness": 0.05}, {"max_steps": 3}, {"max_level": 2}):
            got = ssrt(*args, radius=1.5, rays=8, seed=seed, device=device, **kw)
            chain = depth_mip_min_reference(gb["depth"], 6)
            want = ssrt_reference(*args, radius=1.5, rays=8, seed=seed, mip=chain,
                                  max_level=kw.get("max_level", 5),
                                  thickness=kw.get("thickness"),
                                  max_steps=kw.get("max_steps"))
            assert_twin(got, want, f"{kw} {seed_note(seed)}")


class TestProperties:
    def test_background_is_one_and_range(self, device):
        gb, view = synthetic_gbuffer(48, 32)
        ao = ssrt(gb["position"], gb["normal"], gb["depth"], view, radius=1.0, device=device)
        bg = ~np.isfinite(gb["depth"])
        assert bg.any() and np.all(ao[bg] == 1.0)
        assert ao.min() >= 0.0 and ao.max() <= 1.0

    def test_directions_are_cosine_distributed(self):
        """The twin's rays: unit, above the normal, mean cos = 2/3 (cosine weighting)."""
        n = np.zeros((8, 8, 3))
        n[..., 2] = 1.0
        w = ray_directions(n, 256, 5)
        assert np.allclose(np.linalg.norm(w, axis=-1), 1.0)
        assert (w[..., 2] > 0).all()
        assert abs(w[..., 2].mean() - 2.0 / 3.0) < 0.01

    def test_hiz_close_to_texel_walk(self, device):
        """The hierarchical march skips only cells the ray passes in front of: its AO is
        the texel walk's but for rays near a cell's bound (tangent planes within a texel)."""
        gb, view = layered_gbuffer()
        args = (gb["position"], gb["normal"], gb["depth"], view)
        a = ssrt(*args, radius=0.5, rays=32, seed=2, march="linear", device=device)
        b = ssrt(*args, radius=0.5, rays=32, seed=2, march="hiz", device=device)
        m = gb["mask"] > 0.5
        assert np.abs(a - b)[m].mean() < 0.01

    def test_second_layer_removes_false_thickness(self, device):
        """Thin sheets and poles: one layer takes each texel `radius` deep, so rays behind
        them count as blocked; the second layer bounds that by the back faces, and the AO
        moves towards the ray-traced reference."""
        gb, view = layered_gbuffer()
        args = (gb["position"], gb["normal"], gb["depth"], view)
        m = gb["mask"] > 0.5
        one = ssrt(*args, radius=0.5, rays=64, seed=3, device=device)
        two = ssrt(*args, radius=0.5, rays=64, seed=3, depth2=gb["depth2"], device=device)
        err1 = np.abs(one - gb["rtao"])[m].mean()
        err2 = np.abs(two - gb["rtao"])[m].mean()
        assert two[m].mean() > one[m].mean()
        assert err2 < 0.8 * err1, (err1, err2)
        assert err2 < 0.05

    def test_converges_towards_rtao(self, device):
        """Many rays on one layer: within the depth buffer's own error of the reference."""
        gb, view = layered_gbuffer()
        ao = ssrt(gb["position"], gb["normal"], gb["depth"], view, radius=0.5, rays=128,
                  seed=4, depth2=gb["depth2"], device=device)
        m = gb["mask"] > 0.5
        assert abs(float((ao - gb["rtao"])[m].mean())) < 0.03


class TestParamsAndGraph:
    def test_presets(self):
        assert PRESETS == {"low": 8, "medium": 16, "high": 32, "ultra": 64}
        assert SSRTParams().ray_count() == 16
        assert SSRTParams(quality="ultra").ray_count() == 64
        assert SSRTParams(quality="low", rays=3).ray_count() == 3
        assert param_roles(SSRTParams)["radius"] == ROLE_AO_RADIUS
        with pytest.raises(ValueError):
            SSRTParams(radius=0)

    def test_packaged_graph(self, device):
        g = load_graph("ssrt")
        assert {"ao", "image"} <= set(g.outputs)
        assert g.nodes["ssrt"].stage == "ao.ssrt"
        assert g.nodes["hiz"].params["reduce"] == "min"
        res = clao.render("demo", "ssrt", device=device, size=(64, 36), outputs=["ao", "image"])
        assert res.outputs["ao"].shape == (36, 64)
        # one layer: the second layer's optional output is not made, and ssrt runs without it
        one = clao.render("demo", "ssrt", device=device, size=(64, 36), outputs=["ao"],
                          overrides={"gbuffer.layers": 1})
        assert not np.array_equal(one.outputs["ao"], res.outputs["ao"])
        params = {s["node"]: s["params"] for s in one.report["stages"]}
        assert params["gbuffer"]["layers"] == 1
        from clao.errors import GraphError
        with pytest.raises(GraphError, match="did not produce its optional output 'depth2'"):
            clao.render("demo", "ssrt", device=device, size=(64, 36),
                        outputs=["gbuffer.depth2"], overrides={"gbuffer.layers": 1})


def test_unproduced_output_into_required_input_is_an_error(device):
    from clao.errors import GraphError
    text = """
nodes:
  gbuffer: {stage: gbuffer.embree}
  hiz: {stage: filter.depth_mip, inputs: {depth: gbuffer.depth2}, params: {reduce: min}}
outputs: {mip: hiz.mip}
"""
    with pytest.raises(GraphError, match="optional output its parameters left off"):
        clao.render("demo", graph_from_text(text, "g.yaml"), device=device, size=(32, 18))
