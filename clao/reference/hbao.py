"""Numpy float64 reference of `kernels/hbao.cl` (HBAO, Bavoil and Sainz 2008)."""
from __future__ import annotations

import numpy as np

from .horizon import horizon_tap, slice_normal, slice_pixel_setup, tap_offset_px
from .projection import slice_screen_direction

HBAO_MIN_PX = 1.0      # hbao.cl


def hbao_reference(position, normal, depth, view, dirs, jitter, radius, *, steps,
                   angle_bias=0.0, falloff=True):
    """Accessibility (H, W) float64 as `hbao.cl` computes it.

    dirs: (64, 64, N_d, 2) direction tables (full circle); jitter: (64, 64).
    """
    (p, nraw, d, n, va, v, e1, e2, bg, extent, x0, y0, dirs_px, jit,
     nv) = slice_pixel_setup(position, normal, depth, view, dirs, jitter, radius)
    cb0, sb0 = np.cos(angle_bias), np.sin(angle_bias)
    occ = np.zeros(d.shape)
    ndir = dirs_px.shape[2]
    for k in range(ndir):
        o = dirs_px[..., k, 0:1] * e1 + dirs_px[..., k, 1:2] * e2
        u = slice_screen_direction(o, v)
        _, cosg, sing = slice_normal(nv, (n * o).sum(-1))
        sb = sb0 * cosg - cb0 * sing
        cb = cb0 * cosg + sb0 * sing
        prev = np.where(cb < 0, 1.0, sb)
        for s in range(steps):
            off = tap_offset_px(s, steps, jit, extent, 1, HBAO_MIN_PX)
            dd, d2, ok = horizon_tap(p, nraw, d, va, x0, y0, u[..., 0], u[..., 1], off, p)
            sh = (dd * v).sum(-1) / np.sqrt(np.where(ok, d2, 1.0))
            rises = ok & (d2 <= radius * radius) & (sh > prev)
            w = 1.0 - d2 / (radius * radius) if falloff else 1.0
            occ = occ + np.where(rises, w * (sh - prev), 0.0)
            prev = np.where(rises, sh, prev)
    return np.where(bg, 1.0, np.clip(1.0 - occ / ndir, 0.0, 1.0))
