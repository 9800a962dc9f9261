"""Error of a technique's AO against a reference, over the mask pixels.

All metrics take AO in [0, 1] (`data_range=1`). MAE, RMSE and bias are means over the
mask pixels; PSNR is scikit-image's over the same pixels; SSIM is the mean of
scikit-image's `full=True` SSIM map over the mask pixels, computed on the whole image (so
windows at a silhouette see the background, which both images hold at AO 1), with a
window that fits images smaller than the default 7x7. bias = mean(technique − reference):
positive means the technique is too bright (under-occludes).

PSNR of identical images is infinite; `as_json` stores it as null with a note.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from ..errors import UserError

METRICS = ("mae", "rmse", "psnr", "ssim", "bias")
PSNR_IDENTICAL_NOTE = "identical to the reference over the mask: PSNR is infinite (null)"

# The measures a `--metric` may rank by, and which way is better; a new one is one row.
# bias is signed (0 is best either side), so it ranks nothing.
HIGHER_IS_BETTER = {"mae": False, "rmse": False, "psnr": True, "ssim": True}


def check_metric(name: str, option: str = "--metric") -> str:
    """`name` as a ranking metric (lower case), or a UserError naming the choices."""
    key = str(name).strip().lower()
    if key not in HIGHER_IS_BETTER:
        choices = ", ".join(HIGHER_IS_BETTER)
        raise UserError(f"{option} {name!r} is not a metric clao ranks by",
                        fix=f"use one of {choices}")
    return key


def rank_key(name: str, value: float) -> float:
    """A sort key that puts the best value of metric `name` first (ascending) and NaN last."""
    v = float(value) if value is not None else math.nan
    if math.isnan(v):
        return math.inf
    return -v if HIGHER_IS_BETTER[name] else v


def is_better(name: str, a: float, b: float) -> bool:
    """True when `a` is strictly better than `b` under metric `name`."""
    return rank_key(name, a) < rank_key(name, b)


def _mask(mask: np.ndarray | None, shape) -> np.ndarray:
    if mask is None:
        return np.ones(shape, bool)
    m = np.asarray(mask) > 0.5
    if m.shape != tuple(shape):
        raise ValueError(f"mask is {m.shape}, images are {tuple(shape)}")
    return m


def ssim_window(shape) -> int:
    """The largest odd SSIM window up to 7 that fits the image (1 for 1-2 pixel sides)."""
    side = min(int(shape[0]), int(shape[1]))
    win = min(7, side if side % 2 else side - 1)
    return max(win, 1)


def masked_ssim(technique: np.ndarray, reference: np.ndarray, mask=None) -> float:
    """Mean of scikit-image's SSIM map (`full=True`, `data_range=1`) over mask pixels."""
    from skimage.metrics import structural_similarity

    t = np.asarray(technique, np.float64)
    r = np.asarray(reference, np.float64)
    m = _mask(mask, r.shape)
    if not m.any():
        return float("nan")
    win = ssim_window(r.shape)
    # a 1-pixel window has no sample variance; use the population one there
    _, smap = structural_similarity(r, t, data_range=1.0, full=True, win_size=win,
                                    use_sample_covariance=win > 1)
    return float(smap[m].mean())


def psnr(technique: np.ndarray, reference: np.ndarray, mask=None) -> float:
    """scikit-image's PSNR (`data_range=1`) over the mask pixels; inf when identical."""
    from skimage.metrics import peak_signal_noise_ratio

    m = _mask(mask, np.shape(reference))
    r = np.asarray(reference, np.float64)[m]
    t = np.asarray(technique, np.float64)[m]
    if not len(r):
        return float("nan")
    with warnings.catch_warnings(), np.errstate(divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(peak_signal_noise_ratio(r, t, data_range=1.0))


def compare(technique: np.ndarray, reference: np.ndarray, mask=None) -> dict:
    """{"mae", "rmse", "psnr", "ssim", "bias", "pixels"} of `technique` against `reference`
    over `mask` (> 0.5 counts; None: every pixel). Images are H x W."""
    t = np.asarray(technique, np.float64)
    r = np.asarray(reference, np.float64)
    if t.shape != r.shape or t.ndim != 2:
        raise ValueError(f"technique {t.shape} and reference {r.shape} must be equal H x W")
    m = _mask(mask, r.shape)
    diff = (t - r)[m]
    n = int(m.sum())
    if n == 0:
        nan = float("nan")
        return {"mae": nan, "rmse": nan, "psnr": nan, "ssim": nan, "bias": nan, "pixels": 0}
    return {"mae": float(np.abs(diff).mean()),
            "rmse": float(np.sqrt(np.mean(diff * diff))),
            "psnr": psnr(t, r, m),
            "ssim": masked_ssim(t, r, m),
            "bias": float(diff.mean()),
            "pixels": n}


def noise_floor(stderr: np.ndarray, mask=None) -> float:
    """The reference's own noise: RMS of its per-pixel standard error over the mask."""
    e = np.asarray(stderr, np.float64)
    m = _mask(mask, e.shape)
    return float(np.sqrt(np.mean(e[m] ** 2))) if m.any() else float("nan")


def corrected_rmse(rmse: float, floor: float) -> float:
    """√(RMSE² − floor²): the RMSE against the noise-free AO, the reference's noise taken
    out (0 when the RMSE is within the floor)."""
    if not (math.isfinite(rmse) and math.isfinite(floor)):
        return rmse
    return math.sqrt(max(rmse * rmse - floor * floor, 0.0))


def floor_too_high(rmse: float, floor: float) -> bool:
    """True when the reference noise exceeds half the row's RMSE: the row's error is then
    dominated by the reference; raise --reference-samples."""
    return bool(math.isfinite(rmse) and math.isfinite(floor) and floor > 0.5 * rmse)


def as_json(value: float):
    """A metric for JSON: finite floats as they are, inf and NaN as None."""
    return float(value) if value is not None and math.isfinite(value) else None
