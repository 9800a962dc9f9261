"""Numpy float64 reference of `kernels/xegtao_denoise.cl` (XeGTAO's 3x3 edge-aware pass)."""
from __future__ import annotations

import numpy as np


def _shift(a: np.ndarray, di: int, dj: int, fill) -> np.ndarray:
    """b[i, j] = a[i + di, j + dj], `fill` outside."""
    h, w = a.shape
    out = np.full_like(a, fill)
    src = a[max(di, 0):h + min(di, 0), max(dj, 0):w + min(dj, 0)]
    out[max(-di, 0):h + min(-di, 0), max(-dj, 0):w + min(-dj, 0)] = src
    return out


def xegtao_edges(depth: np.ndarray) -> np.ndarray:
    """(H, W, 4) edges L, R, T, B in [0, 1] (XeGTAO_CalculateEdges; 0 towards background or
    outside the image)."""
    z = np.where((depth < np.inf) & (depth > 0), np.asarray(depth, np.float64), np.inf)
    okc = z < np.inf
    nb = [_shift(z, 0, -1, np.inf), _shift(z, 0, 1, np.inf), _shift(z, -1, 0, np.inf),
          _shift(z, 1, 0, np.inf)]
    ok = [okc & (n < np.inf) for n in nb]
    with np.errstate(invalid="ignore"):
        e = [np.where(k, n - z, 0.0) for n, k in zip(nb, ok)]
    slr = np.where(ok[0] & ok[1], (e[1] - e[0]) * 0.5, 0.0)
    stb = np.where(ok[2] & ok[3], (e[3] - e[2]) * 0.5, 0.0)
    adj = [e[0] + slr, e[1] - slr, e[2] + stb, e[3] - stb]
    inv = np.where(okc, 1.0 / np.where(okc, z * 0.011, 1.0), 0.0)
    out = [np.where(k, np.clip(1.25 - np.minimum(np.abs(a), np.abs(b)) * inv, 0, 1), 0.0)
           for a, b, k in zip(e, adj, ok)]
    return np.stack(out, -1)


def xegtao_denoise_reference(src: np.ndarray, depth: np.ndarray, beta: float) -> np.ndarray:
    """One pass, float64 (H, W); background passes through."""
    a = np.asarray(src, np.float64)
    d = np.asarray(depth, np.float64)
    fg = (d < np.inf) & (d > 0)
    E = xegtao_edges(d)
    EL, ER, ET, EB = (np.stack([_shift(E[..., k], di, dj, 0.0) for k in range(4)], -1)
                      for di, dj in ((0, -1), (0, 1), (-1, 0), (1, 0)))
    cl, cr, ct, cb = E[..., 0] * EL[..., 1], E[..., 1] * ER[..., 0], E[..., 2] * ET[..., 3], \
        E[..., 3] * EB[..., 2]
    edginess = np.clip(4 - 2.5 - (cl + cr + ct + cb), 0, 1) / 1.5 * 0.5
    cl, cr, ct, cb = (np.clip(x + edginess, 0, 1) for x in (cl, cr, ct, cb))
    dw = 0.85 * 0.5
    wtl = dw * (cl * EL[..., 2] + ct * ET[..., 0])
    wtr = dw * (ct * ET[..., 1] + cr * ER[..., 2])
    wbl = dw * (cb * EB[..., 0] + cl * EL[..., 3])
    wbr = dw * (cr * ER[..., 3] + cb * EB[..., 1])
    sum_, wsum = beta * a, np.full_like(a, beta)
    for w, (di, dj) in ((cl, (0, -1)), (cr, (0, 1)), (ct, (-1, 0)), (cb, (1, 0)),
                        (wtl, (-1, -1)), (wtr, (-1, 1)), (wbl, (1, -1)), (wbr, (1, 1))):
        valid = _shift(fg, di, dj, False)
        w = np.where(valid, w, 0.0)
        sum_ = sum_ + w * np.where(valid, _shift(a, di, dj, 0.0), 0.0)
        wsum = wsum + w
    # the kernel clamps its rounded result into [0, 1]; exact arithmetic never leaves it
    return np.where(fg, np.clip(sum_ / wsum, 0.0, 1.0), a)
