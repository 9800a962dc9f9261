"""Numpy float64 reference of `kernels/hbao_blur.cl` (HBAO+'s cross-bilateral blur pass)."""
from __future__ import annotations

import numpy as np


def spatial_weights(radius: int) -> np.ndarray:
    """exp2(-k^2 / (2 sigma^2)), sigma = (radius + 1)/2, k = 0..radius (GFSDK_SSAO)."""
    sigma = (int(radius) + 1) * 0.5
    k = np.arange(int(radius) + 1, dtype=np.float64)
    return np.exp2(-k * k / (2.0 * sigma * sigma))


def hbao_blur_reference(src, depth, axis: str, radius: int, sharpness: float) -> np.ndarray:
    """One pass along `axis` ("x": rows, "y": columns), float64 (H, W)."""
    a = np.asarray(src, np.float64)
    d = np.asarray(depth, np.float64)
    if axis == "y":
        return hbao_blur_reference(a.T, d.T, "x", radius, sharpness).T
    h, w = a.shape
    fg = (d < np.inf) & (d > 0)
    scale = np.where(fg, sharpness / np.where(fg, d, 1.0), 0.0)
    sw = spatial_weights(radius)
    sum_ = np.zeros_like(a)
    wsum = np.zeros_like(a)
    cols = np.arange(w)
    for k in range(-radius, radius + 1):
        q = cols + k
        inside = (q >= 0) & (q < w)
        qc = np.where(inside, q, cols)
        z = d[:, qc]
        ok = inside[None, :] & (z < np.inf) & (z > 0)
        with np.errstate(invalid="ignore"):
            dz = np.where(ok, z - d, 0.0) * scale
        wt = sw[abs(k)] * np.exp2(-np.minimum(dz * dz, 60.0))
        sum_ += np.where(ok, wt * a[:, qc], 0.0)
        wsum += np.where(ok, wt, 0.0)
    # the kernel clamps its rounded result into [0, 1]; exact arithmetic never leaves it
    return np.where(fg, np.clip(sum_ / np.where(fg, wsum, 1.0), 0.0, 1.0), a)
