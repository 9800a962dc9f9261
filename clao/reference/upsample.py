"""Numpy float64 reference of `kernels/upsample.cl` (`filter.upsample`): joint bilateral
upsampling of a low-resolution scalar guided by full-resolution depth and normals; see the
kernel's header for the weights and the fall-back."""
from __future__ import annotations

import numpy as np

MIN_WEIGHT = 1e-4      # MIN_WEIGHT in upsample.cl


def upsample_reference(src, depth_low, normal_low, depth, normal, *,
                       depth_sigma: float = 0.05, normal_power: int = 8) -> np.ndarray:
    a = np.asarray(src, np.float64)
    dl_all = np.asarray(depth_low, np.float64)
    nl_all = np.asarray(normal_low, np.float64)
    d = np.asarray(depth, np.float64)
    n = np.asarray(normal, np.float64)
    h, w = d.shape
    lh, lw = a.shape
    fg = (d < np.inf) & (d > 0)
    ii, jj = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    x = (jj + 0.5) * (lw / w) - 0.5
    y = (ii + 0.5) * (lh / h) - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    wsum = np.zeros((h, w))
    vsum = np.zeros((h, w))
    best = np.full((h, w), np.inf)
    fallback = np.ones((h, w))
    lo, hi = np.full((h, w), np.inf), np.full((h, w), -np.inf)
    dsafe = np.where(fg, d, 1.0)
    for t in range(4):
        tx, ty = x0 + (t & 1), y0 + (t >> 1)
        inside = (tx >= 0) & (ty >= 0) & (tx < lw) & (ty < lh)
        cx, cy = np.clip(tx, 0, lw - 1), np.clip(ty, 0, lh - 1)
        dl = dl_all[cy, cx]
        ok = inside & (dl < np.inf) & (dl > 0) & fg
        with np.errstate(invalid="ignore"):
            dd = np.where(ok, np.abs(dl - dsafe), np.inf)
        closer = ok & (dd < best)
        best = np.where(closer, dd, best)
        fallback = np.where(closer, a[cy, cx], fallback)
        wb = (fx if t & 1 else 1 - fx) * (fy if t >> 1 else 1 - fy)
        r = np.where(ok, dd, 0.0) / (depth_sigma * dsafe)
        wd = 1.0 / (1.0 + r * r)
        cosn = np.maximum((nl_all[cy, cx] * n).sum(-1), 0.0)
        wt = np.where(ok, wb * wd * cosn ** int(normal_power), 0.0)
        wsum += wt
        vsum += wt * np.where(ok, a[cy, cx], 0.0)
        lo = np.where(wt > 0, np.minimum(lo, a[cy, cx]), lo)
        hi = np.where(wt > 0, np.maximum(hi, a[cy, cx]), hi)
    with np.errstate(invalid="ignore"):
        mean = np.clip(vsum / np.where(wsum > 0, wsum, 1.0), lo, hi)
    out = np.where(wsum >= MIN_WEIGHT, mean, fallback)
    return np.where(fg, out, 1.0)
