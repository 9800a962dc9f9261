"""Error of a technique's AO against a reference, over the mask pixels.

All metrics take AO in [0, 1] (`data_range=1`). MAE, RMSE and bias are means over the
mask pixels; PSNR is scikit-image's over the same pixels; SSIM is the mean of
scikit-image's `full=True` SSIM map over the mask pixels, computed on the whole image (so
windows at a silhouette see the background, which both images hold at AO 1), with a
window that fits images smaller than the default 7x7. bias = mean(technique − reference):
positive means the technique is too bright (under-occludes).

PSNR of identical images is infinite; `as_json` stores it as null with a note.

FLIP is NVIDIA's reference implementation (`flip-evaluator`, LDR, its default 67 pixels per
degree): the error map of the whole image, averaged over the mask pixels. AO is a grey
image shown as is (the PNG's linear grey, read by a display as sRGB); shaded colour is
linear RGB, clamped to [0, 1].

`METRIC_TABLE` is the one list of error measures a sweep, a report or a tune can rank by:
its row column, whether higher is better, and the label plots and tables name it by.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

# the table lives apart (standard library only, for the command line); re-exported here
from .metric_table import DEFAULT_METRIC, METRIC_TABLE, Metric, get_metric  # noqa: F401


def check_metric(name: str, option: str = "--metric") -> str:
    """`name` as a ranking metric of `METRIC_TABLE` (lower case), or a UserError naming the
    choices."""
    return get_metric(name, option).name


def rank_key(name: str, value: float) -> float:
    """A sort key that puts the best value of metric `name` first (ascending) and NaN last."""
    v = float(value) if value is not None else math.nan
    if math.isnan(v):
        return math.inf
    return METRIC_TABLE[name].oriented(v)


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


def flip_map(technique: np.ndarray, reference: np.ndarray, linear: bool = False) -> np.ndarray:
    """FLIP's per-pixel error (H x W, in [0, 1]) of an LDR image against its reference, at
    FLIP's default 67 pixels per degree. Grey (H x W) images are replicated to RGB.
    `linear`: the values are linear RGB (shaded colour), else display values (AO as its PNG
    shows it)."""
    import flip_evaluator

    def rgb(img):
        a = np.clip(np.nan_to_num(np.asarray(img, np.float32), nan=0.0), 0.0, 1.0)
        return np.ascontiguousarray(np.repeat(a[..., None], 3, -1) if a.ndim == 2 else a)

    t, r = rgb(technique), rgb(reference)
    if t.shape != r.shape:
        raise ValueError(f"technique {t.shape} and reference {r.shape} must be the same size")
    emap, _, _ = flip_evaluator.evaluate(r, t, "LDR", inputsRGB=not linear, applyMagma=False,
                                         computeMeanError=False)
    return np.asarray(emap, np.float32).reshape(r.shape[:2])


def masked_flip(technique, reference, mask=None, linear: bool = False) -> tuple[float, np.ndarray]:
    """(mean FLIP over the mask pixels, the whole image's FLIP map): FLIP sees the whole
    image, as a viewer does, so a silhouette's neighbourhood counts; the mean is over the
    pixels that hold geometry."""
    emap = flip_map(technique, reference, linear=linear)
    m = _mask(mask, emap.shape)
    return (float(emap[m].mean()) if m.any() else float("nan")), emap


def compare(technique: np.ndarray, reference: np.ndarray, mask=None,
            with_flip: bool = False) -> dict:
    """{"mae", "rmse", "psnr", "ssim", "bias", "pixels"} of `technique` against `reference`
    over `mask` (> 0.5 counts; None: every pixel), and "flip" with `with_flip` (it costs
    about a second at 640x360 on a CPU). Images are H x W."""
    t = np.asarray(technique, np.float64)
    r = np.asarray(reference, np.float64)
    if t.shape != r.shape or t.ndim != 2:
        raise ValueError(f"technique {t.shape} and reference {r.shape} must be equal H x W")
    m = _mask(mask, r.shape)
    diff = (t - r)[m]
    n = int(m.sum())
    if n == 0:
        nan = float("nan")
        out = {"mae": nan, "rmse": nan, "psnr": nan, "ssim": nan, "bias": nan, "pixels": 0}
        return {**out, "flip": nan} if with_flip else out
    out = {"mae": float(np.abs(diff).mean()),
           "rmse": float(np.sqrt(np.mean(diff * diff))),
           "psnr": psnr(t, r, m),
           "ssim": masked_ssim(t, r, m),
           "bias": float(diff.mean()),
           "pixels": n}
    if with_flip:
        out["flip"] = masked_flip(t, r, m)[0]
    return out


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
