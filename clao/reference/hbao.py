"""Numpy float64 reference of `kernels/hbao.cl` (HBAO, Bavoil and Sainz 2008)."""
from __future__ import annotations

import numpy as np

from ..constants import HBAO_MIN_PX

from .horizon import falloff_d2, slice_frames, slice_pixel_setup, slice_tap, tap_offset_px



def hbao_reference(position, normal, depth, view, dirs, jitter, radius, *, steps,
                   angle_bias=0.0, falloff=True, **options):
    """Accessibility (H, W) float64 as `hbao.cl` computes it.

    dirs: (64, 64, N_d, 2) direction tables (full circle); jitter: (64, 64); options:
    slice_pixel_setup's mip, mip_offset, mip_levels, thin_occluder.
    """
    sp = slice_pixel_setup(position, normal, depth, view, dirs, jitter, radius, **options)
    occ = np.zeros(sp.d.shape)
    for fr in slice_frames(sp):
        occ = occ + hbao_direction_occlusion(sp, fr, steps, angle_bias, falloff, radius)
    return np.where(sp.bg, 1.0, np.clip(1.0 - occ / sp.dirs_px.shape[2], 0.0, 1.0))


def hbao_direction_occlusion(sp, fr, steps, angle_bias, falloff, radius):
    """One direction's sum_j W(r_j) (sin h_j - sin h_{j-1}) over its rising taps, from the
    biased tangent elevation (hbao_estimator.h; Bavoil and Sainz 2008)."""
    cb0, sb0 = np.cos(angle_bias), np.sin(angle_bias)
    sb = sb0 * fr.cosg - cb0 * fr.sing
    cb = cb0 * fr.cosg + sb0 * fr.sing
    prev = np.where(cb < 0, 1.0, sb)
    occ = np.zeros(sp.d.shape)
    for s in range(steps):
        off = tap_offset_px(s, steps, sp.jit, sp.extent, 1, HBAO_MIN_PX)
        dd, d2, ok = slice_tap(sp, fr.u[..., 0], fr.u[..., 1], off)
        sh = (dd * sp.v).sum(-1) / np.sqrt(np.where(ok, d2, 1.0))
        fd2 = falloff_d2(sp, dd, d2)
        rises = ok & (fd2 <= radius * radius) & (sh > prev)
        w = 1.0 - fd2 / (radius * radius) if falloff else 1.0
        occ = occ + np.where(rises, w * (sh - prev), 0.0)
        prev = np.where(rises, sh, prev)
    return occ
