"""`ao.ssao`: smoke, numpy reference, invariants and hard cases, on every OpenCL device.

Reference tolerance: the float32 kernel and the float64 reference can disagree about a
sample that lands within rounding of a pixel edge or of the bias threshold; each such flip
moves AO by at most 1/N. So at most 1% of pixels may differ by more than 1e-4, and none by
more than 2/N.
"""
from __future__ import annotations

import zlib

import numpy as np
import pytest
from conftest import synthetic_gbuffer
from pydantic import ValidationError

from clao.reference.ssao import ssao_reference
from clao.stages import View, get_stage
from clao.stages.ssao import SSAOParams, make_kernel, make_noise, sample_arrays, ssao


def random_gbuffer(width=37, height=23, seed=0, fov_y=60.0, background=0.1):
    """Blocky random depths (3x3-pixel blocks in [1, 4]), random camera-facing normals,
    `background` fraction of background pixels. Positions lie on their pixels' rays."""
    rng = np.random.default_rng(seed)
    view = View(width, height, fov_y, 0.05, 1000.0)
    t = np.tan(np.radians(fov_y) / 2)
    j, i = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    ray = np.stack([(2 * j / width - 1) * width / height * t, (1 - 2 * i / height) * t,
                    -np.ones_like(j)], -1)
    blocks = rng.uniform(1.0, 4.0, (height // 3 + 1, width // 3 + 1))
    depth = np.kron(blocks, np.ones((3, 3)))[:height, :width]
    depth = depth + rng.uniform(0, 0.05, depth.shape)
    mask = rng.random((height, width)) >= background
    n = rng.normal(size=(height, width, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where((n * ray).sum(-1, keepdims=True) > 0, -n, n)     # face the camera
    pos = ray * depth[..., None]
    gb = {"position": np.where(mask[..., None], pos, 0.0),
              "normal": np.where(mask[..., None], n, 0.0),
              "depth": np.where(mask, depth, np.inf), "mask": mask.astype(float)}
    return {k: v.astype(np.float32) for k, v in gb.items()}, view


def run_ssao(device, gb, view, **params):
    return ssao(gb["position"], gb["normal"], gb["depth"], view, device=device, **params)


def reference(gb, view, samples=32, noise_size=4, seed=0, radius=0.5, bias=0.025):
    kernel, noise = sample_arrays(samples, noise_size, seed)
    return ssao_reference(gb["position"], gb["normal"], gb["depth"], view, kernel, noise,
                          radius, bias)


def assert_close_to_reference(ao, ref, samples, note=""):
    diff = np.abs(ao.astype(np.float64) - ref)
    assert (diff > 1e-4).mean() < 0.01, f"{(diff > 1e-4).sum()} pixels differ > 1e-4 {note}"
    assert diff.max() <= 2.0 / samples + 1e-6, f"max diff {diff.max()} {note}"


class TestSSAOSmoke:
    def test_registered(self):
        cls = get_stage("ao.ssao")
        assert set(cls.inputs) == {"position", "normal", "depth"}
        assert set(cls.outputs) == {"ao"}
        assert cls.outputs["ao"].kind == "scalar"

    def test_shape_range_background(self, device):
        gb, view = synthetic_gbuffer()
        ao = run_ssao(device, gb, view, seed=1)
        assert ao.shape == (32, 48) and ao.dtype == np.float32
        assert np.isfinite(ao).all()
        assert ao.min() >= 0.0 and ao.max() <= 1.0
        assert (ao[gb["mask"] == 0] == 1.0).all()
        assert ao[gb["mask"] == 1].min() < 0.95          # the sphere's contact crease

    def test_one_sample(self, device):
        gb, view = synthetic_gbuffer()
        ao = run_ssao(device, gb, view, samples=1, seed=2)
        assert np.isfinite(ao).all() and ao.min() >= 0.0 and ao.max() <= 1.0
        assert_close_to_reference(ao, reference(gb, view, samples=1, seed=2), 1)

    @pytest.mark.parametrize("bad", [{"radius": 0.0}, {"radius": -1.0}, {"samples": 0},
                                     {"bias": -0.1}, {"noise_size": 0}, {"colour": 1},
                                     {"radius": float("inf")}])
    def test_params_rejected(self, bad):
        with pytest.raises(ValidationError):
            SSAOParams(**bad)

    def test_defaults(self):
        p = SSAOParams()
        assert (p.samples, p.radius, p.bias, p.noise_size, p.seed) == (32, 0.5, 0.025, 4, None)


class TestSSAOReference:
    def test_synthetic(self, device):
        gb, view = synthetic_gbuffer()
        ao = run_ssao(device, gb, view, seed=7)
        assert_close_to_reference(ao, reference(gb, view, seed=7), 32)

    def test_random_gbuffer(self, device):
        seed = int(np.random.SeedSequence().entropy % 2**31)     # fresh G-buffer each run
        gb, view = random_gbuffer(seed=seed)
        ao = run_ssao(device, gb, view, seed=11, radius=1.0, bias=0.01, samples=8,
                      noise_size=3)
        ref = reference(gb, view, samples=8, noise_size=3, seed=11, radius=1.0, bias=0.01)
        assert_close_to_reference(ao, ref, 8, note=f"(random_gbuffer seed={seed})")
        assert (ao[gb["mask"] == 0] == 1.0).all()

    def test_derived_seed(self, device):
        """Without its own seed a node uses crc32("base:node") (RunContext.seed_for)."""
        gb, view = synthetic_gbuffer()
        ao = run_ssao(device, gb, view)
        seed = zlib.crc32(b"0:ssao") & 0x7FFFFFFF
        assert_close_to_reference(ao, reference(gb, view, seed=seed), 32)


class TestSSAOInvariants:
    def test_deterministic_and_seeded(self, device):
        gb, view = random_gbuffer(seed=3)
        a = run_ssao(device, gb, view, seed=5)
        b = run_ssao(device, gb, view, seed=5)
        c = run_ssao(device, gb, view, seed=6)
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)

    def test_fronto_parallel_plane_is_unoccluded(self, device):
        """Samples of a plane facing the camera all lie in front of it: AO exactly 1."""
        gb, view = random_gbuffer(seed=4, background=0.0)
        h, w = gb["depth"].shape
        t = view.tan_half
        j, i = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        ray = np.stack([(2 * j / w - 1) * view.aspect * t, (1 - 2 * i / h) * t,
                        -np.ones_like(j)], -1)
        gb["depth"] = np.full((h, w), 2.0, np.float32)
        gb["position"] = (ray * 2.0).astype(np.float32)
        gb["normal"] = np.broadcast_to(np.float32([0, 0, 1]), (h, w, 3)).copy()
        ao = run_ssao(device, gb, view, seed=1)
        assert (ao == 1.0).all()

    def test_all_background(self, device):
        view = View(37, 23, 60.0)
        gb = {"position": np.zeros((23, 37, 3), np.float32),
                  "normal": np.zeros((23, 37, 3), np.float32),
                  "depth": np.full((23, 37), np.inf, np.float32)}
        assert (run_ssao(device, gb, view, seed=1) == 1.0).all()

    def test_normals_parallel_to_noise(self, device):
        """Gram-Schmidt degenerates where the normal is parallel to the pixel's noise
        vector; the Frisvad fallback keeps the result finite and as in the reference."""
        gb, view = random_gbuffer(seed=5, background=0.0)
        h, w = gb["depth"].shape
        _, noise = sample_arrays(32, 4, 9)
        r = noise[np.arange(h)[:, None] % 4, np.arange(w)[None, :] % 4].astype(np.float64)
        n = r / np.linalg.norm(r, axis=-1, keepdims=True)
        n[::2] *= -1                                     # both signs of the parallel case
        gb["normal"] = n.astype(np.float32)
        ao = run_ssao(device, gb, view, seed=9)
        assert np.isfinite(ao).all() and ao.min() >= 0.0 and ao.max() <= 1.0
        assert_close_to_reference(ao, reference(gb, view, seed=9), 32)

    def test_degenerate_normals_finite(self, device):
        """Zero and non-finite normals at geometry pixels (bad input) stay finite."""
        gb, view = synthetic_gbuffer()
        fg = np.argwhere(gb["mask"] == 1)
        gb["normal"][tuple(fg[::3].T)] = 0.0
        gb["normal"][tuple(fg[1::7].T)] = np.nan
        ao = run_ssao(device, gb, view, seed=1)
        assert np.isfinite(ao).all() and ao.min() >= 0.0 and ao.max() <= 1.0

    def test_sample_arrays(self):
        k = make_kernel(64, np.random.default_rng(0))
        assert k.shape == (64, 3) and k.dtype == np.float32
        assert (k[:, 2] >= 0).all()
        lengths = np.linalg.norm(k, axis=1)
        assert (lengths <= 1.0 + 1e-6).all() and lengths[0] <= 0.1 + 1e-6
        noise = make_noise(5, np.random.default_rng(0))
        assert noise.shape == (5, 5, 3) and (noise[..., 2] == 0).all()
        assert np.abs(noise).max() <= 1.0
        a, b = sample_arrays(16, 4, 3), sample_arrays(16, 4, 3)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
