"""`shade.blinn_phong`: smoke, numpy reference (1e-5 relative), light packing, invariants.

Lights are `types.SimpleNamespace` objects with the Scene's attribute names (type,
position / direction in world space, color, intensity, falloff).

Every kernel test runs for both strategies, 1 and 8 pixels per work-item (fixture `ppi`).
"""
from __future__ import annotations

from types import SimpleNamespace as NS

import numpy as np
import pytest
from conftest import synthetic_gbuffer
from seeds import get_seed, seed_note
from pydantic import ValidationError

from clao.core.schedule import PIXELS_PER_ITEM_CHOICES
from clao.reference.blinn_phong import blinn_phong_reference
from clao.stages import Image, RunContext, get_stage
from clao.stages.blinn_phong import (
    DEFAULT_LIGHT,
    BlinnPhong,
    BlinnPhongParams,
    blinn_phong,
    pack_lights,
    scene_lights,
)

LIGHTS = [
    NS(type="point", position=[1.0, 2.0, -1.0], color=[1.0, 0.5, 0.2], intensity=3.0,
       falloff="inverse_square"),
    NS(type="directional", direction=[0.2, -1.0, -0.3], color=[0.3, 0.3, 1.0], intensity=1.0,
       falloff="none"),
    NS(type="point", position=[-2.0, 0.5, 1.0], color=[0.2, 1.0, 0.2], intensity=0.7,
       falloff="none"),
]


def rotation_view_matrix(seed=0):
    """A rigid world -> view matrix (random rotation and translation)."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    m = np.eye(4)
    m[:3, :3] = q
    m[:3, 3] = rng.normal(size=3)
    return m


def gbuffer_with_ao(width=48, height=32, seed=0):
    gb, _ = synthetic_gbuffer(width, height)
    gb["ao"] = np.random.default_rng(seed).random((height, width)).astype(np.float32)
    return gb


@pytest.fixture(params=PIXELS_PER_ITEM_CHOICES, ids=lambda n: f"ppi{n}")
def ppi(request):
    """Pixels per work-item, forced through the stage's `pixels_per_item` parameter."""
    return request.param


def shade(device, ppi, gb, ao="ao", **kw):
    return blinn_phong(gb["position"], gb["normal"], gb["albedo"], gb["mask"],
                       gb.get(ao) if ao else None, device=device, pixels_per_item=ppi, **kw)


def reference(gb, table, ao="ao", **params):
    return blinn_phong_reference(gb["position"], gb["normal"], gb["albedo"], gb["mask"],
                                 gb.get(ao) if ao else None, table, **params)


def assert_rel(out, ref):
    np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-6)


class TestBlinnPhongSmoke:
    def test_registered(self):
        cls = get_stage("shade.blinn_phong")
        assert set(cls.inputs) == {"position", "normal", "albedo", "mask", "ao"}
        assert cls.inputs["ao"].optional and cls.outputs["color"].kind == "vec3"

    def test_shape_finite_background(self, device, ppi):
        gb = gbuffer_with_ao()
        out = shade(device, ppi, gb, background=[0.1, 0.2, 0.3])
        assert out.shape == (32, 48, 3) and out.dtype == np.float32
        assert np.isfinite(out).all()
        bg = gb["mask"] == 0
        np.testing.assert_array_equal(out[bg], np.broadcast_to(np.float32([0.1, 0.2, 0.3]),
                                                               out[bg].shape))
        assert (out[~bg] > 0).all()

    def test_missing_ao_is_one(self, device, ppi):
        gb = gbuffer_with_ao()
        gb["ones"] = np.ones_like(gb["ao"])
        np.testing.assert_array_equal(shade(device, ppi, gb, ao=None), shade(device, ppi, gb, ao="ones"))

    @pytest.mark.parametrize("bad", [{"ambient": -0.1}, {"shininess": -1.0},
                                     {"ao_power": -1.0}, {"background": [0, 0]},
                                     {"background": [0, 0, float("nan")]}, {"gloss": 2}])
    def test_params_rejected(self, bad):
        with pytest.raises(ValidationError):
            BlinnPhongParams(**bad)


class TestBlinnPhongReference:
    @pytest.mark.parametrize("ao_ambient_only", [False, True])
    def test_default_light(self, device, ppi, ao_ambient_only):
        gb = gbuffer_with_ao()
        out = shade(device, ppi, gb, ao_ambient_only=ao_ambient_only)
        assert_rel(out, reference(gb, pack_lights([DEFAULT_LIGHT]),
                                  ao_ambient_only=ao_ambient_only))

    @pytest.mark.parametrize("ao_ambient_only", [False, True])
    def test_scene_lights(self, device, ppi, ao_ambient_only):
        gb = gbuffer_with_ao(37, 23, seed=1)
        vm = rotation_view_matrix(1)
        kw = {"ambient": 0.2, "shininess": 40.0, "ao_power": 1.5,
              "ao_ambient_only": ao_ambient_only,
              "background": [0.5, 0.5, 0.5]}
        out = shade(device, ppi, gb, lights=LIGHTS, view_matrix=vm, **kw)
        assert_rel(out, reference(gb, pack_lights(LIGHTS, vm), **kw))

    def test_random_normals(self, device, ppi):
        seed = get_seed()
        rng = np.random.default_rng(seed)
        gb = gbuffer_with_ao(37, 23, seed=seed)
        n = rng.normal(size=gb["normal"].shape)
        gb["normal"] = (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)
        shininess = float(rng.uniform(1.0, 64.0))
        out = shade(device, ppi, gb, lights=LIGHTS, shininess=shininess)
        np.testing.assert_allclose(out, reference(gb, pack_lights(LIGHTS), shininess=shininess),
                                   rtol=1e-5, atol=1e-6, err_msg=seed_note(seed))

    def test_scene_through_context(self, device, ppi):
        """The stage reads ctx.scene.lights and ctx.scene.camera.view_matrix."""
        gb = gbuffer_with_ao()
        vm = rotation_view_matrix(2)
        scene = NS(lights=LIGHTS, camera=NS(view_matrix=vm))
        ctx = RunContext(device=device, scene=scene, node="shade")
        imgs = {k: Image.from_host(gb[k]) for k in ("position", "normal", "albedo", "mask",
                                                    "ao")}
        out = BlinnPhong().run(ctx, imgs, BlinnPhongParams().with_schedule(
            {"pixels_per_item": ppi}))["color"]
        out = out.host_array(ctx)
        assert_rel(out, reference(gb, pack_lights(LIGHTS, vm)))


class TestLightPacking:
    def test_world_to_view(self):
        vm = rotation_view_matrix(3)
        table = pack_lights(LIGHTS, vm)
        assert table.shape == (3, 8) and table.dtype == np.float32
        np.testing.assert_allclose(table[0, 1:4], (vm @ [1.0, 2.0, -1.0, 1.0])[:3], rtol=1e-6)
        d = vm[:3, :3] @ [0.2, -1.0, -0.3]
        np.testing.assert_allclose(table[1, 1:4], -d / np.linalg.norm(d), rtol=1e-6)
        np.testing.assert_allclose(table[0, 4:7], [3.0, 1.5, 0.6], rtol=1e-6)
        assert list(table[:, 0]) == [1, 0, 1] and list(table[:, 7]) == [1, 0, 0]

    def test_default_and_empty(self):
        table = scene_lights(None)
        np.testing.assert_allclose(table[0, :4], [0, -1 / 3**0.5, 1 / 3**0.5, 1 / 3**0.5],
                                   rtol=1e-6)
        assert scene_lights(NS(lights=[], camera=NS(view_matrix=np.eye(4)))).shape == (0, 8)

    def test_bad_lights(self):
        assert pack_lights([NS(type="directional", direction=[0, 0, 0], color=[1, 1, 1],
                               intensity=1.0, falloff="none")]).shape == (0, 8)
        with pytest.raises(ValueError):
            pack_lights([NS(type="spot", position=[0, 0, 0])])


class TestBlinnPhongInvariants:
    def test_no_lights_is_ambient(self, device, ppi):
        gb = gbuffer_with_ao()
        out = shade(device, ppi, gb, lights=[], ambient=0.4, ao_power=2.0)
        fg = gb["mask"] == 1
        expect = 0.4 * gb["albedo"].astype(np.float64) * (gb["ao"][..., None] ** 2.0)
        assert_rel(out[fg], expect[fg])

    def test_ao_power_zero_ignores_ao(self, device, ppi):
        gb = gbuffer_with_ao()
        gb["zeros"] = np.zeros_like(gb["ao"])
        np.testing.assert_array_equal(shade(device, ppi, gb, ao="zeros", ao_power=0.0),
                                      shade(device, ppi, gb, ao=None, ao_power=0.0))

    def test_full_occlusion(self, device, ppi):
        gb = gbuffer_with_ao()
        gb["zeros"] = np.zeros_like(gb["ao"])
        fg = gb["mask"] == 1
        dark = shade(device, ppi, gb, ao="zeros")
        assert (dark[fg] == 0).all()
        direct_only = shade(device, ppi, gb, ao="zeros", ao_ambient_only=True)
        no_ambient = shade(device, ppi, gb, ao=None, ambient=0.0)
        np.testing.assert_allclose(direct_only, no_ambient, rtol=1e-6, atol=1e-7)

    def test_light_behind_surface(self, device, ppi):
        """A light below the floor (and behind the sphere) adds nothing."""
        gb = gbuffer_with_ao()
        below = [NS(type="directional", direction=[0.0, 1.0, 0.0], color=[1, 1, 1],
                    intensity=5.0, falloff="none")]
        lit = shade(device, ppi, gb, lights=below)
        amb = shade(device, ppi, gb, lights=[])
        floor = (gb["mask"] == 1) & (np.abs(gb["normal"][..., 1] - 1.0) < 1e-6)
        np.testing.assert_array_equal(lit[floor], amb[floor])

    def test_point_light_at_surface_finite(self, device, ppi):
        gb = gbuffer_with_ao()
        fg = np.argwhere(gb["mask"] == 1)[0]
        p = gb["position"][tuple(fg)].astype(np.float64)
        light = [NS(type="point", position=list(p), color=[1, 1, 1], intensity=1.0,
                    falloff="inverse_square")]
        out = shade(device, ppi, gb, lights=light)
        assert np.isfinite(out).all()

    def test_degenerate_normals_finite(self, device, ppi):
        gb = gbuffer_with_ao()
        gb["normal"][::3] = 0.0
        gb["position"][1::5, ::4] = 0.0
        out = shade(device, ppi, gb, lights=LIGHTS)
        assert np.isfinite(out).all()
        assert_rel(out, reference(gb, pack_lights(LIGHTS)))
