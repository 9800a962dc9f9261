"""The float64 numpy twin of `crease.cl` (same window, weights, range test and epsilon)."""
from __future__ import annotations

import numpy as np


def crease_reference(depth: np.ndarray, weights: np.ndarray, radius: float, strength: float,
                     rel_eps: float) -> np.ndarray:
    """AO (H x W, float64) from depth (H x W; +inf at background) and the (2K+1)² weights."""
    d = np.asarray(depth, np.float64)
    h, w = d.shape
    k = (weights.shape[0] - 1) // 2
    background = ~(d < np.inf) | ~(d > 0)
    padded = np.full((h + 2 * k, w + 2 * k), np.inf)
    padded[k:k + h, k:k + w] = np.where(background, np.inf, d)
    wsum = np.zeros((h, w))
    dsum = np.zeros((h, w))
    with np.errstate(invalid="ignore"):
        for dy in range(-k, k + 1):
            for dx in range(-k, k + 1):
                da = padded[k + dy:k + dy + h, k + dx:k + dx + w] - d
                db = padded[k - dy:k - dy + h, k - dx:k - dx + w] - d
                # a pair counts only if both sides are on p's surface (off-image: +inf)
                keep = (da * da <= radius * radius) & (db * db <= radius * radius)
                wt = np.where(keep, float(weights[dy + k, dx + k]), 0.0)
                wsum += wt
                dsum += np.where(keep, wt * da, 0.0)
        delta = dsum / np.where(wsum > 0, wsum, 1.0)
        crease = np.maximum(-delta - rel_eps * d, 0.0)
        ao = np.clip(1.0 - strength * crease / radius, 0.0, 1.0)
    return np.where(background, 1.0, ao)
