"""Numpy float64 twins of `kernels/sao.cl` (ao.sao) and `kernels/sao_blur.cl` (filter.sao_blur).

Vectorised over pixels, one loop over taps; every branch of the kernel (background, off-image
and background taps, MIP level choice, falloff, bias, contrast) is mirrored. Feed it the
kernel's own tables: `clao.stages.sao.sao_tables(params)`, `spin_indices`, `sao_constants`.
"""
from __future__ import annotations

import numpy as np

from .common import is_background, safe_normalize
from .depth_mip import depth_mip_reference, pick_source
from .depth_normals import normals_from_depth, view_rays


def sao_reference(depth: np.ndarray, view, taps: np.ndarray, spins: np.ndarray,
                  spin_index: np.ndarray, *, radius: float, disk_scale: float,
                  ao_scale: float, bias: float, epsilon: float, normal=None, mip=None,
                  levels: int = 6, log_max_offset: int = 3, falloff: str = "cut",
                  contrast: int = 1) -> np.ndarray:
    """Accessibility (H, W) float64, as `sao.cl` computes it.

    Args:
        depth: (H, W), +inf at background. view: a `clao.core.view.View`.
        taps: (N, 3) (cos, alpha, sin); spins: (2, S) (cos row, sin row); spin_index:
            (H, W) ints.
        radius: world units; disk_scale: R_px = disk_scale / d; ao_scale: 2 sigma / N;
            bias: beta per unit depth; epsilon: world units^2 (the kernel's scalars).
        normal: (H, W, 3) or None (reconstructed from depth, depth_normals.h's way).
        mip: the depth MIP chain (list, level 0 first) or None (built as depth_mip.cl).
        levels: MIP levels read (max_mip_level + 1, at most the chain's).
        log_max_offset, falloff ("cut" | "smooth"), contrast: as the kernel's defines.
    """
    d0 = np.asarray(depth, np.float64)
    h, w = d0.shape
    bg = is_background(d0)
    d = np.where(bg, 1.0, d0)
    chain = [np.asarray(m, np.float64) for m in (mip if mip is not None
                                                  else depth_mip_reference(d0, levels))]
    levels = min(int(levels), len(chain))
    rays = view_rays(h, w, view)
    c = rays * d[..., None]
    if normal is None:
        n = normals_from_depth(np.where(bg, np.inf, d0), view)
    else:
        n = safe_normalize(np.asarray(normal, np.float64), [0.0, 0.0, 1.0])
    sc = np.asarray(spins, np.float64)[0, spin_index]
    ss = np.asarray(spins, np.float64)[1, spin_index]
    disk = np.minimum(disk_scale / d, 1e6)
    r2 = radius * radius
    ii, jj = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    at, t, shx, shy = view.proj_args()
    total = np.zeros((h, w))
    for c0, alpha, s0 in np.asarray(taps, np.float64):
        ssr = alpha * disk
        ox = ssr * (c0 * sc - s0 * ss)
        oy = ssr * (s0 * sc + c0 * ss)
        tj0 = jj + np.trunc(ox).astype(np.int64)
        ti0 = ii + np.trunc(oy).astype(np.int64)
        on = (tj0 >= 0) & (tj0 < w) & (ti0 >= 0) & (ti0 < h)
        tj, ti = np.where(on, tj0, 0), np.where(on, ti0, 0)
        lvl = np.zeros((h, w), np.int64)
        for m in range(1, levels):
            lvl += ssr >= 2.0 ** (m + log_max_offset)
        z0 = np.empty((h, w))
        si, sj = ti.copy(), tj.copy()
        for m in range(levels):
            sel = lvl == m
            lh, lw = chain[m].shape
            mi, mj = np.minimum(ti[sel] >> m, lh - 1), np.minimum(tj[sel] >> m, lw - 1)
            z0[sel] = chain[m][mi, mj]
            si[sel], sj[sel] = pick_source(mi, mj, m, h, w)
        valid = on & ~is_background(z0)
        z = np.where(valid, z0, d)
        # Q at the pixel whose depth the texel holds (sao.cl: not the tap pixel's centre)
        q = np.stack([(2.0 * (sj + 0.5) / w - 1.0 + shx) * at * z,
                      (1.0 - 2.0 * (si + 0.5) / h + shy) * t * z, -z], -1)
        v = q - c
        vv = (v * v).sum(-1)
        vn = np.maximum((v * n).sum(-1) - bias * d, 0.0)
        if falloff == "smooth":
            weight = np.maximum(1.0 - vv / r2, 0.0) ** 3
        else:
            weight = (vv < r2).astype(np.float64)
        total += np.where(valid, weight * vn / (vv + epsilon), 0.0)
    a = np.clip(1.0 - ao_scale * total, 0.0, 1.0) ** int(contrast)
    return np.where(bg, 1.0, a)


def sao_blur_reference(src: np.ndarray, depth: np.ndarray, axis: str, weights: np.ndarray,
                       scale: int, depth_tolerance: float, offset: float) -> np.ndarray:
    """One pass of SAO's blur along `axis` ("x": rows, "y": columns), float64 (H, W).

    weights: g_0..g_R (`clao.stages.sao.blur_weights`); taps every `scale` pixels."""
    v = np.asarray(src, np.float64)
    d = np.asarray(depth, np.float64)
    g = np.asarray(weights, np.float64)
    if axis == "y":
        return sao_blur_reference(v.T, d.T, "x", g, scale, depth_tolerance, offset).T
    h, w = v.shape
    radius = len(g) - 1
    fg = ~is_background(d) & np.isfinite(v)
    pad = radius * scale
    vp = np.pad(v, ((0, 0), (pad, pad)), constant_values=np.nan)
    dp = np.pad(d, ((0, 0), (pad, pad)), constant_values=np.inf)
    total = np.zeros_like(v)
    wsum = np.full_like(v, g[0])
    with np.errstate(invalid="ignore"):
        for k in range(-radius, radius + 1):
            if k == 0:
                continue
            vt = vp[:, pad + k * scale: pad + k * scale + w]
            dt = dp[:, pad + k * scale: pad + k * scale + w]
            r0 = 1.0 - np.abs(dt - d) / depth_tolerance
            keep = np.isfinite(vt) & ~is_background(dt) & (r0 > 0)
            wk = np.where(keep, (offset + g[abs(k)]) * np.where(keep, r0, 0.0), 0.0)
            total += wk * np.where(keep, vt - v, 0.0)
            wsum += wk
        out = v + total / wsum
    return np.where(fg, out, v)
