"""Numpy float64 twin of `kernels/depth_normals.h`: positions and face normals from depth.

Every technique given depth only reconstructs its normals this way (`depth_normal` in the
header, kernel `normals_from_depth` in `kernels/depth_normals.cl`).
"""
from __future__ import annotations

import numpy as np

from .common import is_background


def view_rays(height: int, width: int, view) -> np.ndarray:
    """Unnormalised view rays (z = -1) through the pixel centres, (H, W, 3) float64, with
    the view's principal-point shift (common.h's pixel_ray)."""
    at, t, shx, shy = view.proj_args()
    j, i = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    return np.stack([(2.0 * j / width - 1.0 + shx) * at, (1.0 - 2.0 * i / height + shy) * t,
                     -np.ones_like(j)], -1)


def positions_from_depth(depth: np.ndarray, view) -> np.ndarray:
    """View-space positions d·r, (H, W, 3) float64; 0 at background."""
    d = np.asarray(depth, np.float64)
    bg = is_background(d)
    p = view_rays(*d.shape, view) * np.where(bg, 0.0, d)[..., None]
    return np.where(bg[..., None], 0.0, p)


def _one_sided(p: np.ndarray, d: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """dP along `axis` (0 rows, 1 columns) towards the nearer-depth valid neighbour, and
    whether the pixel has any valid neighbour on that axis."""
    n = d.shape[axis]
    idx = np.arange(n)
    shape = [1, 1]
    shape[axis] = n
    idx = idx.reshape(shape)
    valid = ~is_background(d)
    prev_d = np.roll(d, 1, axis)
    next_d = np.roll(d, -1, axis)
    has_prev = (idx > 0) & np.roll(valid, 1, axis)
    has_next = (idx < n - 1) & np.roll(valid, -1, axis)
    with np.errstate(invalid="ignore"):
        use_next = has_next & (~has_prev | (np.abs(next_d - d) <= np.abs(prev_d - d)))
    fwd = np.roll(p, -1, axis) - p
    bwd = p - np.roll(p, 1, axis)
    return np.where(use_next[..., None], fwd, bwd), has_prev | has_next


def normals_from_depth(depth: np.ndarray, view) -> np.ndarray:
    """Face normals as `depth_normal` computes them, (H, W, 3) float64, 0 at background."""
    d = np.asarray(depth, np.float64)
    bg = is_background(d)
    p = positions_from_depth(d, view)
    dcol, has_x = _one_sided(p, d, 1)
    drow, has_y = _one_sided(p, d, 0)
    c = np.cross(drow, dcol)
    flip = np.where((c * p).sum(-1) > 0, -1.0, 1.0)
    l2 = (c * c).sum(-1)
    ok = has_x & has_y & (l2 > 1e-30) & np.isfinite(l2)
    n = c * (flip / np.sqrt(np.where(ok, l2, 1.0)))[..., None]
    r = view_rays(*d.shape, view)
    facing = -r / np.linalg.norm(r, axis=-1, keepdims=True)
    n = np.where(ok[..., None], n, facing)
    return np.where(bg[..., None], 0.0, n)
