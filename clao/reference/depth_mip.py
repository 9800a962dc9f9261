"""Numpy twins of `kernels/depth_mip.cl`: SAO's rotated-grid depth MIP chain (exact: it picks)
the min (hierarchical-Z) chain (exact: a minimum of floats) and XeGTAO's weighted-mean
chain."""
from __future__ import annotations

import numpy as np

from ..core.ports import mip_shapes


def depth_mip_reference(depth: np.ndarray, levels: int) -> list[np.ndarray]:
    """Levels 0..levels-1 (fewer if 1 x 1 comes first), level 0 = `depth`, float64.

    level_{k+1}[i, j] = level_k[min(2i + (j & 1), H_k - 1), min(2j + (i & 1), W_k - 1)].
    """
    def pick(prev, h, w):
        i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        return prev[np.minimum(2 * i + (j & 1), prev.shape[0] - 1),
                    np.minimum(2 * j + (i & 1), prev.shape[1] - 1)]
    return _chain(depth, levels, pick)


def _chain(depth: np.ndarray, levels: int, halve) -> list[np.ndarray]:
    """[depth, halve(depth), ...] as float64: `halve(prev, h, w)` makes the next level, of
    mip_shapes' h x w, from the one before."""
    d = np.asarray(depth, np.float64)
    chain = [d]
    for h, w in mip_shapes(d.shape[0], d.shape[1], levels)[1:]:
        chain.append(halve(chain[-1], h, w))
    return chain


def pick_offsets(levels: int) -> tuple[list[int], list[int]]:
    """(A_m, B_m) for m = 0..levels-1: level m's texel (i, j) of the rotated-grid chain is
    level 0's pixel (i 2^m + (j & 1) A_m + (i & 1) B_m, j 2^m + (i & 1) A_m + (j & 1) B_m)
    (unrolling level_{k+1}[i, j] = level_k[2i + (j & 1), 2j + (i & 1)]: the picked pixel's
    parities alternate, A_m = 2^(m-1) + 2^(m-3) + ..., B_m = A_(m-1)); exact wherever no
    level's clamp to its last row or column acts, i.e. except on 1-texel levels."""
    a, b = [0], [0]
    for m in range(1, int(levels)):
        b.append(a[-1])
        a.append(2 * a[-1] + (m & 1))
    return a, b


def pick_source(i, j, m: int, height: int, width: int):
    """Level 0's (row, column) that the rotated-grid chain's level-m texel (i, j) holds,
    clamped to the image (sao.cl's Q)."""
    a, b = pick_offsets(m + 1)
    ri = (np.asarray(i) << m) + (np.asarray(j) & 1) * a[m] + (np.asarray(i) & 1) * b[m]
    rj = (np.asarray(j) << m) + (np.asarray(i) & 1) * a[m] + (np.asarray(j) & 1) * b[m]
    return np.minimum(ri, height - 1), np.minimum(rj, width - 1)


def depth_mip_min_reference(depth: np.ndarray, levels: int) -> list[np.ndarray]:
    """The min chain of `depth_mip_min_level`, float64: level_{k+1}[i, j] is the minimum of
    level_k over rows 2i..2i+1 and columns 2j..2j+1, the last row (column) of a level also
    taking the odd row (column) the halving drops; clamped to the level."""
    return _chain(depth, levels, lambda prev, h, w: _min_halve(_min_halve(prev, h), w, axis=1))


def _min_halve(a: np.ndarray, n: int, axis: int = 0) -> np.ndarray:
    """Minimum over index pairs 2k, 2k+1 along `axis` into `n` entries, the last one also
    taking what lies beyond (the odd leftover), indices clamped to the array."""
    a = np.moveaxis(a, axis, 0)
    size = a.shape[0]
    out = np.empty((n,) + a.shape[1:])
    for k in range(n):       # n <= half the size: a short loop over whole rows / columns
        lo = min(2 * k, size - 1)
        hi = size - 1 if k == n - 1 else 2 * k + 1
        out[k] = a[lo:hi + 1].min(axis=0)
    return np.moveaxis(out, 0, axis)


def depth_mip_xegtao_reference(depth: np.ndarray, levels: int, radius: float = 0.5,
                               falloff_range: float = 0.615) -> list[np.ndarray]:
    """The chain of `depth_mip_xegtao_level`, float64 (XeGTAO_DepthMIPFilter): each texel
    the mean of the 2 x 2 block above it (indices clamped to the level) weighted by
    clamp01((m - d) mul + add), m the block's farthest finite depth; background left out,
    +inf where the block has no geometry."""
    r = 0.75 * radius
    rng = falloff_range * r
    mul, add = -1.0 / rng, r * (1.0 - falloff_range) / rng + 1.0
    def weighted_mean(prev, h, w):
        i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        hh, ww = prev.shape
        block = np.stack([prev[np.minimum(2 * i + a, hh - 1), np.minimum(2 * j + b, ww - 1)]
                          for a in (0, 1) for b in (0, 1)])
        fin = (block < np.inf) & (block > 0)
        m = np.where(fin, block, -np.inf).max(0)
        with np.errstate(invalid="ignore"):
            wgt = np.where(fin, np.clip((m - block) * mul + add, 0.0, 1.0), 0.0)
            sw = wgt.sum(0)
            sd = np.where(fin, wgt * np.where(fin, block, 0.0), 0.0).sum(0)
            return np.where(sw > 0, sd / np.where(sw > 0, sw, 1.0), np.inf)
    return _chain(depth, levels, weighted_mean)
