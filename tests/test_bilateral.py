"""`filter.bilateral`: smoke, numpy reference (1e-5 absolute), invariants and hard cases."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_gbuffer
from seeds import get_seed, seed_note
from pydantic import ValidationError

from clao.reference.bilateral import bilateral_reference
from clao.stages import get_stage
from clao.stages.bilateral import (
    BilateralParams,
    bilateral,
    bilateral_2d,
    gaussian_weights,
)


def random_depth(width=37, height=23, seed=0, background=0.1):
    """Piecewise-smooth depths in [1, 3] (3-pixel blocks, small ramps) with background."""
    rng = np.random.default_rng(seed)
    blocks = rng.uniform(1.0, 3.0, (height // 3 + 1, width // 3 + 1))
    depth = np.kron(blocks, np.ones((3, 3)))[:height, :width]
    depth = depth * (1.0 + rng.uniform(-0.04, 0.04, depth.shape))
    depth[rng.random(depth.shape) < background] = np.inf
    return depth.astype(np.float32)


def run(device, src, depth, **params):
    return bilateral(src, depth, device=device, **params)


def reference(src, depth, axis="x", radius=4, sigma=2.0, depth_threshold=0.05):
    return bilateral_reference(src, depth, axis, gaussian_weights(radius, sigma),
                               depth_threshold)


class TestBilateralSmoke:
    def test_registered(self):
        cls = get_stage("filter.bilateral")
        assert set(cls.inputs) == {"src", "depth"} and set(cls.outputs) == {"out"}

    def test_shape_and_finite(self, device):
        gb, _ = synthetic_gbuffer()
        src = np.random.default_rng(0).random(gb["depth"].shape).astype(np.float32)
        out = run(device, src, gb["depth"], axis="x", radius=4, sigma=2.0)
        assert out.shape == src.shape and out.dtype == np.float32
        assert np.isfinite(out).all()

    @pytest.mark.parametrize("bad", [{"axis": "z"}, {"radius": -1}, {"sigma": 0.0},
                                     {"depth_threshold": -0.1}, {"strength": 1}])
    def test_params_rejected(self, bad):
        with pytest.raises(ValidationError):
            BilateralParams(**bad)

    def test_gaussian_weights(self):
        w = gaussian_weights(3, 1.5)
        assert w.dtype == np.float32 and w.shape == (4,) and w[0] == 1.0
        np.testing.assert_allclose(w, np.exp(-np.arange(4) ** 2 / (2 * 1.5 ** 2)), rtol=1e-6)


class TestBilateralReference:
    @pytest.mark.parametrize("axis", ["x", "y"])
    @pytest.mark.parametrize("radius,sigma", [(1, 0.7), (4, 2.0), (9, 3.0)])
    def test_synthetic(self, device, axis, radius, sigma):
        gb, _ = synthetic_gbuffer()
        src = np.random.default_rng(radius).random(gb["depth"].shape).astype(np.float32)
        out = run(device, src, gb["depth"], axis=axis, radius=radius, sigma=sigma)
        np.testing.assert_allclose(out, reference(src, gb["depth"], axis, radius, sigma),
                                   rtol=0, atol=1e-5)

    @pytest.mark.parametrize("axis", ["x", "y"])
    def test_random(self, device, axis):
        seed = get_seed()
        rng = np.random.default_rng(seed)
        depth = random_depth(seed=seed)
        src = rng.random(depth.shape).astype(np.float32)
        thr = float(rng.uniform(0.0, 0.2))
        out = run(device, src, depth, axis=axis, radius=5, sigma=2.5, depth_threshold=thr)
        np.testing.assert_allclose(out, reference(src, depth, axis, 5, 2.5, thr), rtol=0,
                                   atol=1e-5, err_msg=seed_note(seed))

    def test_radius_larger_than_image(self, device):
        depth = random_depth(seed=1, background=0.0)
        src = np.random.default_rng(1).random(depth.shape).astype(np.float32)
        for axis in "xy":
            out = run(device, src, depth, axis=axis, radius=60, sigma=20.0,
                      depth_threshold=1.0)
            np.testing.assert_allclose(out, reference(src, depth, axis, 60, 20.0, 1.0),
                                       rtol=0, atol=1e-5)


class TestBilateralInvariants:
    @pytest.mark.parametrize("axis", ["x", "y"])
    def test_uniform_stays_uniform(self, device, axis):
        """Including the borders, where taps are dropped and weights renormalised."""
        depth = random_depth(seed=2, background=0.0)
        for value in (1.0, 0.37):
            src = np.full(depth.shape, value, np.float32)
            out = run(device, src, depth, axis=axis, radius=6, sigma=3.0,
                      depth_threshold=np.inf)
            np.testing.assert_array_equal(out, src)

    def test_ao_one_and_background_unchanged(self, device):
        gb, _ = synthetic_gbuffer()
        rng = np.random.default_rng(3)
        src = np.where(gb["mask"] == 1, rng.random(gb["depth"].shape), 1.0).astype(np.float32)
        src[gb["mask"] == 0] = rng.random((gb["mask"] == 0).sum())    # any value passes
        for axis in "xy":
            out = run(device, src, gb["depth"], axis=axis, radius=4, sigma=2.0)
            bg = gb["mask"] == 0
            np.testing.assert_array_equal(out[bg], src[bg])
        ones = np.ones_like(src)
        np.testing.assert_array_equal(bilateral_2d(ones, gb["depth"], device=device), ones)

    @pytest.mark.parametrize("axis", ["x", "y"])
    def test_radius_zero_is_copy(self, device, axis):
        depth = random_depth(seed=4)
        src = np.random.default_rng(4).normal(size=depth.shape).astype(np.float32)
        src[0, 0] = np.nan
        out = run(device, src, depth, axis=axis, radius=0, sigma=1.0)
        np.testing.assert_array_equal(out, src)

    def test_nan_taps_skipped(self, device):
        """NaN in src is not spread: neighbours stay finite; a NaN centre is filled from
        its finite neighbours."""
        depth = random_depth(seed=5, background=0.0)
        src = np.random.default_rng(5).random(depth.shape).astype(np.float32)
        src[::4, ::5] = np.nan
        for axis in "xy":
            out = run(device, src, depth, axis=axis, radius=3, sigma=1.5,
                      depth_threshold=np.inf)
            assert np.isfinite(out).all()
            np.testing.assert_allclose(out, reference(src, depth, axis, 3, 1.5, np.inf),
                                       rtol=0, atol=1e-5)

    def test_depth_edge_preserved(self, device):
        """Two depth levels far apart: the step in src stays a sharp step."""
        depth = np.ones((23, 37), np.float32)
        depth[:, 18:] = 2.0
        src = np.where(depth > 1.5, 1.0, 0.0).astype(np.float32)
        out = run(device, src, depth, axis="x", radius=8, sigma=4.0, depth_threshold=0.05)
        np.testing.assert_array_equal(out, src)
        mixed = run(device, src, depth, axis="x", radius=8, sigma=4.0, depth_threshold=2.0)
        assert 0.0 < mixed[0, 17] < 1.0                      # no threshold: it blurs

    def test_output_within_input_range(self, device):
        depth = random_depth(seed=6)
        src = np.random.default_rng(6).random(depth.shape).astype(np.float32)
        for axis in "xy":
            out = run(device, src, depth, axis=axis, radius=5, sigma=2.0)
            assert out.min() >= src.min() - 1e-6 and out.max() <= src.max() + 1e-6

    def test_y_is_transposed_x(self, device):
        depth = random_depth(seed=7)
        src = np.random.default_rng(7).random(depth.shape).astype(np.float32)
        y = run(device, src, depth, axis="y", radius=4, sigma=2.0)
        x_t = run(device, src.T.copy(), depth.T.copy(), axis="x", radius=4, sigma=2.0)
        np.testing.assert_allclose(y, x_t.T, rtol=0, atol=1e-6)
