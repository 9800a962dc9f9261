"""Numpy reference of `kernels/downsample.cl` (`gbuffer.downsample`): the G-buffer at
half resolution, every channel taken from one depth-picked pixel of each 2x2 (checkerboard
nearest/farthest, nearest, or farthest); see the kernel's header. Exact: it only copies
(motion is halved, exactly in binary floating point)."""
from __future__ import annotations

import numpy as np

PICKS = {"checkerboard": 0, "nearest": 1, "farthest": 2}


def half_size(width: int, height: int) -> tuple[int, int]:
    """(W', H') = (ceil(W/2), ceil(H/2))."""
    return (int(width) + 1) // 2, (int(height) + 1) // 2


def pick_indices(depth: np.ndarray, pick: str = "checkerboard") -> np.ndarray:
    """(H', W') flat indices into the full image of the pixel each half pixel copies."""
    d = np.asarray(depth, np.float64)
    h, w = d.shape
    hw, hh = half_size(w, h)
    fg = (d < np.inf) & (d > 0)
    ii, jj = np.meshgrid(np.arange(hh), np.arange(hw), indexing="ij")
    nearest = {0: ((ii + jj) & 1) == 0, 1: np.ones_like(ii, bool),
               2: np.zeros_like(ii, bool)}[PICKS[pick]]
    best = np.zeros((hh, hw))
    found = np.zeros((hh, hw), bool)
    out = (2 * ii) * w + 2 * jj
    for t in range(4):
        ti, tj = 2 * ii + (t >> 1), 2 * jj + (t & 1)
        inside = (ti < h) & (tj < w)
        k = np.where(inside, ti * w + tj, 0)
        dk = d.ravel()[k]
        ok = inside & fg.ravel()[k]
        better = ok & (~found | np.where(nearest, dk < best, dk > best))
        best = np.where(better, dk, best)
        out = np.where(better, k, out)
        found |= ok
    return out


def downsample_reference(gbuffer: dict, pick: str = "checkerboard") -> dict:
    """The half-resolution G-buffer of {position, normal, depth, mask[, albedo, motion]}."""
    idx = pick_indices(gbuffer["depth"], pick)
    out = {}
    for name, a in gbuffer.items():
        if a is None:
            continue
        a = np.asarray(a)
        flat = a.reshape(-1, *a.shape[2:])
        v = flat[idx]
        out[name] = v * 0.5 if name == "motion" else v
    return out
