"""Numpy float64 twin of `kernels/ssrt.cl` (screen-space ray-traced AO, `ao.ssrt`).

The same directions (sampling.py's bit-exact Sobol points, the float64 hemisphere mapping),
the same tangent-plane occupancy test and the same march (a texel walk, or the hierarchical
one over a min-depth chain), vectorised over every (pixel, ray) pair: each iteration of the
kernel's loop is one masked step of all the rays still marching. Feed it the chain
`depth_mip_min_reference` builds (or the kernel's).
"""
from __future__ import annotations

import numpy as np

from .common import is_background, onb_frisvad, safe_normalize
from .depth_normals import normals_from_depth
from .sampling import hemisphere_cosine, pixel_seeds, sobol_owen_2d

NEAR_FRACTION = 0.05     # ssrt.cl SSRT_NEAR_FRACTION
PLANE_CLAMP = 2.0        # ssrt.cl SSRT_PLANE_CLAMP
STEP_PX = 0.01           # ssrt.cl SSRT_STEP_PX


HIZ_MAX_STEPS = 96          # iterations per ray of the hierarchical march


def default_max_steps(max_level: int, width: int, height: int) -> int:
    """Iterations per ray: HIZ_MAX_STEPS for the hierarchical march; for the texel walk,
    enough to cross the image (every texel a segment can cross, and its own)."""
    return HIZ_MAX_STEPS if max_level > 0 else int(width) + int(height) + 4


def ray_directions(normal: np.ndarray, rays: int, seed: int) -> np.ndarray:
    """(H, W, rays, 3) cosine-distributed view-space directions about the unit normals, as
    the kernel draws them (point r of each pixel's scrambled sequence)."""
    h, w = normal.shape[:2]
    n = safe_normalize(np.asarray(normal, np.float64), (0.0, 0.0, 1.0))
    tb, bb = onb_frisvad(n)
    ps = pixel_seeds(h * w, seed).reshape(h, w)
    u = sobol_owen_2d(np.arange(rays, dtype=np.uint32)[None, None, :], ps[..., None])
    l = hemisphere_cosine(u)
    return (l[..., 0:1] * tb[:, :, None] + l[..., 1:2] * bb[:, :, None]
            + l[..., 2:3] * n[:, :, None])


def _plane_depth(x, y, hw, hh, xs, ys, nq, nq_q, dq):
    den = nq[:, 0] * ((x - hw) / xs) + nq[:, 1] * ((hh - y) / ys) - nq[:, 2]
    ok = den < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        dp = np.clip(nq_q / np.where(ok, den, -1.0), dq / PLANE_CLAMP, dq * PLANE_CLAMP)
    return np.where(ok, dp, dq)


def ssrt_reference(position, normal, depth, view, *, radius, rays, seed, thickness=None,
                   mip=None, max_level=0, max_steps=None, depth2=None,
                   return_hits=False):
    """Accessibility (H, W) float64 as `ssrt.cl` computes it.

    Args:
        position, normal: (H, W, 3) view space; depth (H, W), +inf at background.
        view: the camera (`width`, `height`, `fov_y`).
        radius: ray length, world units; rays: rays per pixel; seed: the node's seed.
        thickness: assumed thickness behind each texel (world units); None: `radius`.
        mip: the min-depth chain (list of levels), needed when `max_level` > 0.
        max_level: highest chain level the march climbs to; 0 walks every texel.
        max_steps: iterations per ray; None: the kernel's default for the march
            (`default_max_steps`).
        depth2: (H, W) second depth layer (+inf where none), bounding each texel's
            thickness by the surface behind it.
        return_hits: also return the (H, W, rays) boolean occlusion of each ray.
    """
    pos = np.asarray(position, np.float64)
    dep = np.asarray(depth, np.float64)
    h, w = dep.shape
    thickness = radius if thickness is None else thickness
    max_steps = default_max_steps(max_level, w, h) if max_steps is None else int(max_steps)
    face = normals_from_depth(dep, view)          # the facets the depth buffer holds
    flat_pos, flat_nrm, flat_dep = pos.reshape(-1, 3), face.reshape(-1, 3), dep.reshape(-1)
    flat_d2 = None if depth2 is None else np.asarray(depth2, np.float64).reshape(-1)
    levels = [np.asarray(a, np.float64) for a in (mip or [dep])][:max_level + 1]
    if len(levels) < max_level + 1:
        raise ValueError(f"max_level {max_level} needs a chain of {max_level + 1} levels")
    level_w = np.array([a.shape[1] for a in levels])
    level_h = np.array([a.shape[0] for a in levels])
    flat_levels = [a.reshape(-1) for a in levels]

    # common.h's CLAO_PROJECTION_CONSTANTS: focal lengths and the principal point (hw, hh)
    at, t, shx, shy = view.proj_args()
    ys, xs = 0.5 * h / t, 0.5 * w / at
    hw, hh = 0.5 * w * (1.0 - shx), 0.5 * h * (1.0 + shy)
    fg = ~is_background(dep)
    pix = np.flatnonzero(fg.reshape(-1))
    dirs = ray_directions(normal, rays, seed).reshape(-1, rays, 3)[pix]      # (P, R, 3)
    P, R = len(pix), rays
    p = np.repeat(flat_pos[pix], R, axis=0)
    d = np.repeat(flat_dep[pix], R)
    wv = dirs.reshape(-1, 3)
    ng = np.repeat(flat_nrm[pix], R, axis=0)
    below = (wv * ng).sum(-1, keepdims=True)
    wv = np.where(below < 0, wv - 2.0 * below * ng, wv)      # into the facet's side
    tend = np.full(P * R, float(radius))
    toward = wv[:, 2] > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        tend = np.where(toward, np.minimum(tend, (1.0 - NEAR_FRACTION) * d
                                           / np.where(toward, wv[:, 2], 1.0)), tend)
    e = p + tend[:, None] * wv
    db = -e[:, 2]
    ax, ay = p[:, 0] / d * xs + hw, hh - p[:, 1] / d * ys
    bx, by = e[:, 0] / db * xs + hw, hh - e[:, 1] / db * ys
    dx, dy = bx - ax, by - ay
    length = np.sqrt(dx * dx + dy * dy)
    inv_a, inv_b = 1.0 / d, 1.0 / db
    s_end = np.ones(P * R)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_end = np.where(dx > 0, np.minimum(s_end, (w - ax) / dx), s_end)
        s_end = np.where(dx < 0, np.minimum(s_end, -ax / dx), s_end)
        s_end = np.where(dy > 0, np.minimum(s_end, (h - ay) / dy), s_end)
        s_end = np.where(dy < 0, np.minimum(s_end, -ay / dy), s_end)
        idx_ = np.where(dx != 0, 1.0 / np.where(dx != 0, dx, 1.0), 0.0)
        idy_ = np.where(dy != 0, 1.0 / np.where(dy != 0, dy, 1.0), 0.0)
    ds = STEP_PX / np.maximum(length, 1e-6)

    hit = np.zeros(P * R, bool)
    level = np.zeros(P * R, np.int64)
    own = np.ones(P * R, bool)
    s = np.zeros(P * R)
    active = s < s_end
    for _ in range(max_steps):
        active &= (s < s_end) & ~hit
        a_i = np.flatnonzero(active)
        if a_i.size == 0:
            break
        sa, lv = s[a_i], level[a_i]
        x, y = ax[a_i] + sa * dx[a_i], ay[a_i] + sa * dy[a_i]
        ix = np.clip(np.floor(x).astype(np.int64), 0, w - 1)
        iy = np.clip(np.floor(y).astype(np.int64), 0, h - 1)
        lw, lh = level_w[lv], level_h[lv]
        cx, cy = np.minimum(ix >> lv, lw - 1), np.minimum(iy >> lv, lh - 1)
        x0, y0 = (cx << lv).astype(float), (cy << lv).astype(float)
        x1 = np.where(cx == lw - 1, float(w), ((cx + 1) << lv).astype(float))
        y1 = np.where(cy == lh - 1, float(h), ((cy + 1) << lv).astype(float))
        ddx, ddy = dx[a_i], dy[a_i]
        sx = np.where(ddx > 0, (x1 - ax[a_i]) * idx_[a_i],
                      np.where(ddx < 0, (x0 - ax[a_i]) * idx_[a_i], np.inf))
        sy = np.where(ddy > 0, (y1 - ay[a_i]) * idy_[a_i],
                      np.where(ddy < 0, (y0 - ay[a_i]) * idy_[a_i], np.inf))
        se = np.minimum(np.minimum(sx, sy), s_end[a_i])
        nxt = se + ds[a_i]
        was_own = own[a_i]
        own[a_i] = False
        zs = 1.0 / ((1.0 - sa) * inv_a[a_i] + sa * inv_b[a_i])
        ze = 1.0 / ((1.0 - se) * inv_a[a_i] + se * inv_b[a_i])
        new_s, new_level = nxt.copy(), lv.copy()
        coarse = (lv > 0) & ~was_own
        if coarse.any():
            c = np.flatnonzero(coarse)
            cmin = _gather_levels(flat_levels, lv[c], cy[c] * lw[c] + cx[c])
            skip = np.maximum(zs[c], ze[c]) < cmin
            new_level[c] = np.where(skip, np.minimum(lv[c] + 1, max_level), lv[c] - 1)
            new_s[c] = np.where(skip, nxt[c], sa[c])
        fine = (lv == 0) & ~was_own
        if fine.any():
            f = np.flatnonzero(fine)
            q = iy[f] * w + ix[f]
            dq = flat_dep[q]
            live = ~is_background(dq)
            qp, nq = flat_pos[q], flat_nrm[q]
            nq_q = (nq * qp).sum(-1)
            xe, ye = ax[a_i][f] + se[f] * ddx[f], ay[a_i][f] + se[f] * ddy[f]
            with np.errstate(invalid="ignore"):
                a = zs[f] - _plane_depth(x[f], y[f], hw, hh, xs, ys, nq, nq_q, dq)
                b = ze[f] - _plane_depth(xe, ye, hw, hh, xs, ys, nq, nq_q, dq)
                tq = np.full(f.size, float(thickness))
                if flat_d2 is not None:
                    d2 = flat_d2[q]
                    tq = np.where(d2 < np.inf, np.minimum(tq, d2 - dq), tq)
                blocked = live & (np.maximum(a, b) > 0) & (np.minimum(a, b) < tq)
            hit[a_i[f]] = blocked
            new_level[f] = np.where((max_level > 0) & (np.maximum(zs[f], ze[f]) < dq), 1, 0)
        s[a_i] = new_s
        level[a_i] = new_level
    vis = (~hit).reshape(P, R)
    ao = np.ones(h * w)
    ao[pix] = vis.sum(1) / R
    ao = ao.reshape(h, w)
    if return_hits:
        hits = np.zeros((h * w, R), bool)
        hits[pix] = ~vis
        return ao, hits.reshape(h, w, R)
    return ao


def _gather_levels(flat_levels, lv, offset):
    out = np.empty(lv.size)
    for k in np.unique(lv):
        m = lv == k
        out[m] = flat_levels[k][offset[m]]
    return out
