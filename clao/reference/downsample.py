"""Numpy reference of `kernels/downsample.cl` (`gbuffer.downsample`): the G-buffer at
half resolution, every channel taken from one depth-picked pixel of each 2x2 (auto: the
top-left on one smooth surface, checkerboard nearest/farthest across an edge; checkerboard;
nearest; farthest); see the kernel's header. The smoothness test is float32 arithmetic, as
the kernel's (a tap exactly at the tolerance may be decided either way). Exact: it only copies
(motion is halved, exactly in binary floating point)."""
from __future__ import annotations

import numpy as np

PICKS = {"auto": 3, "checkerboard": 0, "nearest": 1, "farthest": 2}


def half_size(width: int, height: int) -> tuple[int, int]:
    """(W', H') = (ceil(W/2), ceil(H/2))."""
    return (int(width) + 1) // 2, (int(height) + 1) // 2


SMOOTH_COS = 0.9       # SMOOTH_COS in downsample.cl: auto's normal test


def pick_indices(depth: np.ndarray, pick: str = "auto", edge_tolerance: float = 0.02,
                 positions=None, normals=None) -> np.ndarray:
    """(H', W') flat indices into the full image of the pixel each half pixel copies
    (`auto` needs the positions and normals for its smoothness test)."""
    d = np.asarray(depth, np.float64)
    h, w = d.shape
    hw, hh = half_size(w, h)
    fg = (d < np.inf) & (d > 0)
    ii, jj = np.meshgrid(np.arange(hh), np.arange(hw), indexing="ij")
    mode = PICKS[pick]
    if mode == 3 and (positions is None or normals is None):
        raise ValueError("pick 'auto' needs the positions and normals")
    nearest = {0: ((ii + jj) & 1) == 0, 1: np.ones_like(ii, bool),
               2: np.zeros_like(ii, bool), 3: ((ii + jj) & 1) == 0}[mode]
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
    if mode == 3 and positions is not None:   # one smooth surface: tap (0, 0)
        p = np.asarray(positions, np.float32).reshape(-1, 3)
        n = np.asarray(normals, np.float32).reshape(-1, 3)
        k0 = (2 * ii) * w + 2 * jj
        p0, n0, d0 = p[k0], n[k0], d.ravel()[k0].astype(np.float32)
        smooth = fg.ravel()[k0].copy()
        for t in range(1, 4):
            ti, tj = 2 * ii + (t >> 1), 2 * jj + (t & 1)
            inside = (ti < h) & (tj < w)
            k = np.where(inside, ti * w + tj, 0)
            off = ((p[k] - p0) * n0).sum(-1)
            with np.errstate(invalid="ignore"):
                ok = fg.ravel()[k] & ((n[k] * n0).sum(-1) >= SMOOTH_COS) & \
                    (np.abs(off) <= np.float32(edge_tolerance) * d0)
            smooth &= ~inside | ok
        out = np.where(smooth, k0, out)
    return out


def downsample_reference(gbuffer: dict, pick: str = "auto",
                         edge_tolerance: float = 0.02) -> dict:
    """The half-resolution G-buffer of {position, normal, depth, mask[, albedo, motion]}."""
    idx = pick_indices(gbuffer["depth"], pick, edge_tolerance, gbuffer["position"],
                       gbuffer["normal"])
    out = {}
    for name, a in gbuffer.items():
        if a is None:
            continue
        a = np.asarray(a)
        flat = a.reshape(-1, *a.shape[2:])
        v = flat[idx]
        out[name] = v * 0.5 if name == "motion" else v
    return out
