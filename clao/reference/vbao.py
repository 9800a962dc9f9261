"""Numpy float64 reference of `kernels/vbao.cl` (visibility-bitmask AO, cosine sectors)."""
from __future__ import annotations

import numpy as np

from ..constants import VBAO_MIN_PX

from .horizon import (falloff_d2, slice_arc, slice_frames, slice_open_arc, slice_pixel_setup,
                      slice_tap, tap_offset_px)

SECTORS = 32


def sector_of(c, side, cosg, sing, f_lo, inv_a):
    """round(32 u(theta)) of the slice angle with cosine c on `side` (vbao_estimator.h)."""
    cc = np.maximum(np.minimum(c, 1.0), -side * sing)
    h = side * np.arccos(cc)
    s = side * np.sqrt(np.maximum(1.0 - cc * cc, 0.0))
    u = (f_lo + side * slice_arc(h, cc, s, cosg, sing)) * inv_a
    return np.floor(SECTORS * np.clip(u, 0.0, 1.0) + 0.5).astype(np.int64)


def sector_bits(lo, hi):
    """uint32 masks with bits lo..hi-1 set."""
    count = hi - lo
    full = np.uint64(0xFFFFFFFF)
    bits = ((np.uint64(1) << np.clip(count, 0, 32).astype(np.uint64)) - np.uint64(1)) \
        << np.clip(lo, 0, 31).astype(np.uint64)
    bits = np.where(count >= SECTORS, full, np.where(count <= 0, np.uint64(0), bits))
    return (bits & full).astype(np.uint64)


def popcount(x):
    x = np.asarray(x, np.uint64)
    return np.array([bin(int(v)).count("1") for v in x.ravel()]).reshape(x.shape)


def vbao_reference(position, normal, depth, view, dirs, jitter, radius, *, steps,
                   thickness, power=2, min_px=VBAO_MIN_PX, normalize=True, **options):
    """Accessibility (H, W) float64 as `vbao.cl` computes it (GTAO's noise tables);
    `normalize`: over the slices' unoccluded measure sum |n_p| A (NORMALIZE), else the mean
    over slices; options: slice_pixel_setup's mip, mip_offset, mip_levels, thin_occluder."""
    sp = slice_pixel_setup(position, normal, depth, view, dirs, jitter, radius, **options)
    vis = np.zeros(sp.d.shape)
    vis_open = np.zeros(sp.d.shape)
    for fr in slice_frames(sp):
        vis += vbao_slice_visibility(sp, fr, steps, thickness, radius, power, min_px)
        vis_open += fr.npl * slice_open_arc(fr.cosg, fr.sing)
    if normalize:
        ok = vis_open > 1e-20
        a = np.where(ok, vis / np.where(ok, vis_open, 1.0), 1.0)
    else:
        a = vis / sp.dirs_px.shape[2]
    return np.where(sp.bg, 1.0, np.clip(a, 0.0, 1.0))


def vbao_slice_visibility(sp, fr, steps, thickness, radius, power=2, min_px=VBAO_MIN_PX):
    """A slice's |n_p| A (1 - popcount/32) (vbao_estimator.h; Therrien et al. 2023)."""
    cosg, sing = fr.cosg, fr.sing
    g = np.where(sing < 0, -1.0, 1.0) * np.arccos(cosg)
    area = cosg + g * sing
    f_lo = slice_arc(g - np.pi / 2, sing, -cosg, cosg, sing)
    inv_a = np.where(area > 1e-12, 1.0 / np.where(area > 1e-12, area, 1.0), 0.0)
    mask = np.zeros(sp.d.shape, np.uint64)
    for side in (1.0, -1.0):
        for k in range(steps):
            off = tap_offset_px(k, steps, sp.jit, sp.extent, power, min_px)
            dd, d2, ok = slice_tap(sp, side * fr.u[..., 0], side * fr.u[..., 1], off)
            cf = (dd * sp.v).sum(-1) / np.sqrt(np.where(ok, d2, 1.0))
            q = sp.p + dd
            q2 = (q * q).sum(-1, keepdims=True)
            b = dd / thickness + q / np.sqrt(np.where(q2 > 1e-30, q2, 1.0))
            b2 = (b * b).sum(-1)
            cb = (b * sp.v).sum(-1) / np.sqrt(np.where(b2 > 1e-30, b2, 1.0))
            sf = sector_of(cf, side, cosg, sing, f_lo, inv_a)
            sb = sector_of(cb, side, cosg, sing, f_lo, inv_a)
            bits = sector_bits(np.minimum(sf, sb), np.maximum(sf, sb))
            mask |= np.where(ok & (falloff_d2(sp, dd, d2) <= radius * radius), bits,
                             np.uint64(0))
    return fr.npl * area * (1.0 - popcount(mask) / SECTORS)
