"""clao.evidence.metrics against values worked out by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from clao.evidence.metrics import (as_json, compare, corrected_rmse, floor_too_high,
                                   masked_ssim, noise_floor, psnr, ssim_window)

T = np.array([[0.5, 1.0], [0.2, 0.0]])
R = np.array([[0.25, 1.0], [0.4, 0.9]])
M = np.array([[1, 1], [1, 0]], np.float32)     # the last pixel is background


def test_mae_rmse_bias_over_mask_only():
    m = compare(T, R, M)
    # differences over the mask: +0.25, 0, -0.2 (the unmasked -0.9 must not count)
    assert m["pixels"] == 3
    assert m["mae"] == pytest.approx(0.45 / 3)
    assert m["rmse"] == pytest.approx(math.sqrt((0.0625 + 0.04) / 3))
    assert m["bias"] == pytest.approx(0.05 / 3)     # positive: too bright on average
    assert m["psnr"] == pytest.approx(10 * math.log10(1 / ((0.0625 + 0.04) / 3)))


def test_bias_sign_means_too_bright():
    r = np.full((8, 8), 0.5)
    assert compare(r + 0.1, r)["bias"] == pytest.approx(0.1)
    assert compare(r - 0.1, r)["bias"] == pytest.approx(-0.1)


def test_ssim_of_constant_images_by_hand():
    # constant images: variances and covariance 0, so SSIM = (2ab + C1) / (a² + b² + C1)
    # with C1 = (0.01 · data_range)², data_range = 1
    a, b = 0.5, 0.25
    c1 = 1e-4
    expect = (2 * a * b + c1) / (a * a + b * b + c1)
    assert masked_ssim(np.full((9, 9), a), np.full((9, 9), b)) == pytest.approx(expect)


def test_identical_images():
    r = np.random.default_rng(1).uniform(size=(12, 10))
    m = compare(r, r)
    assert m["mae"] == 0 and m["rmse"] == 0 and m["bias"] == 0
    assert m["ssim"] == pytest.approx(1.0)
    assert m["psnr"] == math.inf
    assert as_json(m["psnr"]) is None          # stored as null in JSON


def test_masked_ssim_ignores_differences_far_outside_the_mask():
    rng = np.random.default_rng(2)
    r = rng.uniform(size=(20, 30))
    t = r.copy()
    t[:, 20:] = rng.uniform(size=(20, 10))     # differs only in the right third
    mask = np.zeros_like(r)
    mask[:, :10] = 1                           # 10 columns from the change: beyond a window
    assert masked_ssim(t, r, mask) == pytest.approx(1.0)
    assert masked_ssim(t, r) < 0.9


@pytest.mark.parametrize("shape,win", [((1, 1), 1), ((2, 5), 1), ((3, 9), 3), ((6, 6), 5),
                                       ((7, 40), 7), ((100, 100), 7)])
def test_ssim_window_fits_tiny_images(shape, win):
    assert ssim_window(shape) == win
    r = np.random.default_rng(3).uniform(size=shape)
    assert math.isfinite(masked_ssim(r * 0.9, r))
    assert masked_ssim(r, r) == pytest.approx(1.0)


def test_psnr_by_hand():
    r = np.zeros((4, 4))
    t = np.full((4, 4), 0.1)                   # MSE 0.01 → 20 dB at data_range 1
    assert psnr(t, r) == pytest.approx(20.0)


def test_noise_floor_and_correction():
    stderr = np.array([[0.1, 0.2], [0.2, 5.0]])
    mask = np.array([[1, 1], [0, 0]])
    assert noise_floor(stderr, mask) == pytest.approx(math.sqrt((0.01 + 0.04) / 2))
    assert corrected_rmse(0.5, 0.3) == pytest.approx(0.4)
    assert corrected_rmse(0.1, 0.2) == 0.0
    assert floor_too_high(0.1, 0.06) and not floor_too_high(0.1, 0.04)


def test_empty_mask_and_shape_errors():
    m = compare(T, R, np.zeros((2, 2)))
    assert m["pixels"] == 0 and math.isnan(m["rmse"])
    with pytest.raises(ValueError):
        compare(T, np.zeros((3, 2)))


# ---- FLIP (NVIDIA's flip-evaluator) ------------------------------------------------------
def test_flip_of_identical_images_is_zero_and_grows_with_the_difference():
    from clao.evidence.metrics import flip_map, masked_flip
    rng = np.random.default_rng(5)
    r = rng.uniform(0.2, 0.9, size=(18, 32))
    assert masked_flip(r, r)[0] == 0.0
    small = masked_flip(np.clip(r + 0.05, 0, 1), r)[0]
    large = masked_flip(np.clip(r + 0.3, 0, 1), r)[0]
    assert 0 < small < large <= 1
    assert flip_map(r, r).shape == r.shape
    # a grey image is FLIP's LDR RGB image with three equal channels
    rgb = np.repeat(r[..., None], 3, -1)
    t = np.clip(r * 0.8, 0, 1)
    assert np.allclose(flip_map(t, r), flip_map(np.repeat(t[..., None], 3, -1), rgb))


def test_flip_is_computed_whole_and_averaged_over_the_mask():
    from clao.evidence.metrics import masked_flip
    r = np.full((20, 40), 0.7)
    t = r.copy()
    t[:, 30:] = 0.1                           # differs only in the right quarter
    mask = np.zeros_like(r)
    mask[:, :10] = 1                          # far from the change
    value, emap = masked_flip(t, r, mask)
    assert value == pytest.approx(emap[:, :10].mean()) and value < 0.05
    assert masked_flip(t, r)[0] > 0.1
    assert compare(t, r, mask, with_flip=True)["flip"] == pytest.approx(value)
    assert "flip" not in compare(t, r, mask)


def test_flip_of_linear_colour_differs_from_display_values():
    from clao.evidence.metrics import masked_flip
    r = np.full((16, 16, 3), 0.2)
    t = np.full((16, 16, 3), 0.25)
    # linear 0.2 → 0.25 is a smaller step on screen than display 0.2 → 0.25
    assert masked_flip(t, r, linear=True)[0] < masked_flip(t, r)[0]
