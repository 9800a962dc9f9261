"""Numpy float64 reference of `kernels/temporal.cl` (`filter.temporal`): reprojection of
the previous frame's AO by motion vectors, per-tap disocclusion tests on depth and normal,
neighbourhood clamp, and the blend out = h + (src − h) / n with n = min(n_hist + 1,
max_frames). See the kernel's header for the steps; the names here follow it."""
from __future__ import annotations

import numpy as np

MIN_WEIGHT = 1e-3      # MIN_WEIGHT in temporal.cl: kept bilinear weight below this = no history


def _fg(d):
    d = np.asarray(d, np.float64)
    return (d < np.inf) & (d > 0)


def neighbourhood_range(src: np.ndarray, depth: np.ndarray, radius: int):
    """(lo, hi): min and max of `src` over each pixel's (2r+1)^2 foreground neighbours,
    the pixel itself included."""
    a = np.asarray(src, np.float64)
    fg = _fg(depth)
    h, w = a.shape
    lo, hi = a.copy(), a.copy()
    for di in range(-radius, radius + 1):
        for dj in range(-radius, radius + 1):
            sh = np.full((h, w), np.nan)
            ok = np.zeros((h, w), bool)
            rs, re = max(di, 0), h + min(di, 0)
            cs, ce = max(dj, 0), w + min(dj, 0)
            sh[max(-di, 0):h + min(-di, 0), max(-dj, 0):w + min(-dj, 0)] = a[rs:re, cs:ce]
            ok[max(-di, 0):h + min(-di, 0), max(-dj, 0):w + min(-dj, 0)] = fg[rs:re, cs:ce]
            lo = np.where(ok, np.minimum(lo, sh), lo)
            hi = np.where(ok, np.maximum(hi, sh), hi)
    return lo, hi


def temporal_reference(src, position, normal, depth, motion, history, matrix, *,
                       max_frames: float = 32, depth_tolerance: float = 0.02,
                       normal_threshold: float = 0.9, clamp_radius: int = 1):
    """One frame of accumulation, float64. `history` is None (no history) or a dict with
    `ao`, `length`, `depth` (H, W) and `normal` (H, W, 3) of the previous frame; `matrix`
    M = V_prev · V_cur⁻¹ (4x4; None: the identity). Returns (blend, length), each (H, W):
    the unclamped blend the state keeps (`temporal_output` gives the stage's `out`)."""
    a = np.asarray(src, np.float64)
    d = np.asarray(depth, np.float64)
    n = np.asarray(normal, np.float64)
    h, w = a.shape
    fg = _fg(d)
    out, length = a.copy(), np.where(fg, 1.0, 0.0)
    if history is None:
        return out, length
    m = np.eye(4) if matrix is None else np.asarray(matrix, np.float64)
    p = np.asarray(position, np.float64)
    expected = -(p @ m[2, :3] + m[2, 3])
    rn = n @ m[:3, :3].T
    mv = np.asarray(motion, np.float64)
    ii, jj = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    x = jj + mv[..., 0]
    y = ii + mv[..., 1]
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    hd_all = np.asarray(history["depth"], np.float64)
    hn_all = np.asarray(history["normal"], np.float64)
    ha_all = np.asarray(history["ao"], np.float64)
    hl_all = np.asarray(history["length"], np.float64)
    wsum = np.zeros((h, w))
    hsum = np.zeros((h, w))
    lsum = np.zeros((h, w))
    for t in range(4):
        tx, ty = x0 + (t & 1), y0 + (t >> 1)
        wt = (fx if t & 1 else 1 - fx) * (fy if t >> 1 else 1 - fy)
        inside = (wt > 0) & (tx >= 0) & (ty >= 0) & (tx < w) & (ty < h)
        cx, cy = np.clip(tx, 0, w - 1), np.clip(ty, 0, h - 1)
        hd = hd_all[cy, cx]
        with np.errstate(invalid="ignore"):
            ok = inside & _fg(hd) & (expected > 0) & \
                (np.abs(hd - expected) <= depth_tolerance * expected)
        ok &= (hn_all[cy, cx] * rn).sum(-1) >= normal_threshold
        wt = np.where(ok, wt, 0.0)
        wsum += wt
        hsum += wt * np.where(ok, ha_all[cy, cx], 0.0)
        lsum += wt * np.where(ok, hl_all[cy, cx], 0.0)
    keep = fg & (wsum >= MIN_WEIGHT)
    safe = np.where(keep, wsum, 1.0)
    hist = hsum / safe
    nh = lsum / safe
    if clamp_radius > 0:
        lo, hi = neighbourhood_range(a, d, clamp_radius)
        hist = np.clip(hist, lo, hi)
    nn = np.minimum(nh + 1.0, float(max_frames))
    out = np.where(keep, hist + (a - hist) / nn, out)
    length = np.where(keep, nn, length)
    return out, length


def temporal_output(blend: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """The stage's `out` from `temporal_reference`'s blend (what the state keeps): clamped
    to [0, 1] at foreground pixels, background unchanged."""
    return np.where(_fg(depth), np.clip(blend, 0.0, 1.0), blend)
