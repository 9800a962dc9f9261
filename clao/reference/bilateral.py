"""Numpy float64 reference of `kernels/bilateral.cl` (one depth-aware Gaussian pass)."""
from __future__ import annotations

import numpy as np

from .common import is_background as _background


def bilateral_reference(src: np.ndarray, depth: np.ndarray, axis: str, weights: np.ndarray,
                        depth_threshold: float) -> np.ndarray:
    """One pass along `axis` ("x": rows, "y": columns), float64 (H, W).

    Args:
        src, depth: (H, W); depth +inf at background.
        weights: (radius+1,) Gaussian taps w_0..w_radius
            (`clao.stages.bilateral.gaussian_weights`).
        depth_threshold: relative depth tolerance.
    """
    v = np.asarray(src, np.float64)
    d = np.asarray(depth, np.float64)
    w = np.asarray(weights, np.float64)
    if axis == "y":
        return bilateral_reference(v.T, d.T, "x", w, depth_threshold).T
    width = v.shape[1]
    radius = len(w) - 1
    bg = _background(d)
    base = np.where(np.isfinite(v), v, 0.0)
    tol = depth_threshold * d
    pad = ((0, 0), (radius, radius))
    vp = np.pad(v, pad, constant_values=np.nan)          # outside: skipped like NaN
    dp = np.pad(d, pad, constant_values=np.inf)
    total = np.zeros_like(v)
    wsum = np.zeros_like(v)
    with np.errstate(invalid="ignore"):
        for k in range(-radius, radius + 1):
            vt = vp[:, radius + k: radius + k + width]
            dt = dp[:, radius + k: radius + k + width]
            keep = np.isfinite(vt) & ~_background(dt) & (np.abs(dt - d) <= tol)
            total += np.where(keep, w[abs(k)] * (np.where(keep, vt, 0.0) - base), 0.0)
            wsum += np.where(keep, w[abs(k)], 0.0)
        out = np.where(wsum > 0, base + total / np.where(wsum > 0, wsum, 1.0), v)
    return np.where(bg, v, out)
