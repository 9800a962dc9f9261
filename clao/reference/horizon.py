"""Numpy float64 twins of `kernels/horizon.h` (the normal in a slice, taps along a slice, the
cosine-weighted slice integral) and of the skeleton `kernels/slice_kernel.h` (the pixel's
set-up, the slice frames). The techniques' estimators are in their own twins (gtao.py,
hbao.py, vbao.py), as in the kernels. Vectorised over pixels."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .common import is_background, safe_normalize
from .noise import per_pixel
from .projection import focal_px, search_extent_px, view_basis, view_vector


def slice_normal(nv: np.ndarray, no: np.ndarray):
    """(|n_p|, cos g, sin g) from n.V and n.o; cos g clamped to [0, 1]."""
    l2 = nv * nv + no * no
    ok = l2 > 1e-30
    length = np.sqrt(np.where(ok, l2, 0.0))
    c = np.clip(np.where(ok, nv / np.where(ok, length, 1.0), 1.0), 0.0, 1.0)
    s = np.sqrt(1.0 - c * c)
    return length, c, np.where(no < 0, -s, s)


def horizon_tap(normal, depth, view_args, x0, y0, ux, uy, off, p):
    """(D = Q - P (..., 3), |D|^2, valid) for the tap `off` pixels along (ux, uy); Q on the
    tap's own view ray and the nearest pixel's tangent plane, that pixel's point rebuilt
    from its depth on its centre's ray (horizon.h: a tap reads only depth and normal)."""
    height, width = depth.shape
    at, t, shx, shy = view_args
    x = x0 + ux * off
    y = y0 + uy * off
    on = (x >= 0) & (x < width) & (y >= 0) & (y < height)
    tj = np.minimum(np.floor(np.where(on, x, 0.0)), width - 1).astype(np.int64)
    ti = np.minimum(np.floor(np.where(on, y, 0.0)), height - 1).astype(np.int64)
    dq = depth[ti, tj]
    ok0 = (dq < np.inf) & (dq > 0)
    d0 = np.where(ok0, dq, 1.0)
    m = normal[ti, tj]
    rc = np.stack([(2 * (tj + 0.5) / width - 1 + shx) * at,
                   (1 - 2 * (ti + 0.5) / height + shy) * t, -np.ones_like(x)], -1)
    r = np.stack([(2 * x / width - 1 + shx) * at, (1 - 2 * y / height + shy) * t,
                  -np.ones_like(x)], -1)
    mr = (m * r).sum(-1)
    with np.errstate(invalid="ignore", over="ignore"):
        lam = d0 * (m * rc).sum(-1) / np.where(mr < -1e-6, mr, -1.0)
        plane = (mr < -1e-6) & (lam >= 0.5 * d0) & (lam <= 2.0 * d0)
    q = np.where(plane[..., None], lam[..., None] * r, d0[..., None] * rc)
    d = q - p
    d2 = (d * d).sum(-1)
    ok = on & ok0 & (d2 > 1e-30) & (d2 < np.inf)
    return np.where(ok[..., None], d, 0.0), np.where(ok, d2, 0.0), ok


def tap_offset_px(k: int, steps: int, jitter, extent, power: int, min_px: float):
    s = (k + jitter) / steps
    return (s * s if power == 2 else s) * extent + min_px


def slice_arc(h, c, s, cosg, sing):
    """F(h) = int_0^h cos(t - g)|sin t| dt (positive for h < 0 too), from c = cos h, s = sin h."""
    return 0.5 * (cosg * (1.0 - c * c) - s * c * sing + h * sing)


def slice_arc_angle(h, g):
    """The same F(h) from the angles: 1/4 [-cos(2h - g) + cos g + 2 h sin g]."""
    return 0.25 * (-np.cos(2 * h - g) + np.cos(g) + 2 * h * np.sin(g))


def slice_open_arc(cosg, sing):
    """A = F(g - pi/2) + F(g + pi/2) = cos g + g sin g: a slice's unoccluded measure
    (horizon.h's slice_open_arc)."""
    return cosg + np.arccos(np.clip(cosg, -1.0, 1.0)) * np.abs(sing)


def slice_bent(c, s, cosg, sing):
    """(V, o) components of int_0^h (cos t, sin t) cos(t - g) |sin t| dt, c = cos h, s = sin h
    (horizon.h's SLICE_BENT_V / SLICE_BENT_O)."""
    return ((cosg * (1.0 - c ** 3) + sing * s ** 3) / 3.0,
            (cosg * s ** 3 + sing * (2.0 - 3.0 * c + c ** 3)) / 3.0)


def slice_integral(h1, h2, g):
    """GTAO's a-hat: int_{h1}^{h2} cos(t - g) |sin t| dt for h1 <= 0 <= h2."""
    return slice_arc_angle(h1, g) + slice_arc_angle(h2, g)


class SlicePixels(NamedTuple):
    """What every slice method sets up per pixel before its slices (slice_kernel.h's
    SlicePixel)."""
    p: np.ndarray            # (H, W, 3) view-space position
    nraw: np.ndarray         # (H, W, 3) the normals as given (the taps read these)
    d: np.ndarray            # (H, W) depth
    n: np.ndarray            # (H, W, 3) unit normal, +z where degenerate
    va: tuple                # (aspect * tan, tan, shx, shy): the projection's arguments
    v: np.ndarray            # (H, W, 3) unit view vector
    e1: np.ndarray           # (H, W, 3) a basis perpendicular to v
    e2: np.ndarray
    bg: np.ndarray           # (H, W) background
    extent: np.ndarray       # (H, W) the R f / (z - R) search extent, pixels
    x0: np.ndarray           # (H, W) pixel centres
    y0: np.ndarray
    dirs_px: np.ndarray      # (H, W, S, 2) the pixel's slice directions
    jit: np.ndarray          # (H, W) its tap jitter
    nv: np.ndarray           # (H, W) n . v
    mip: list | None = None  # the depth MIP levels far taps read (DEPTH_MIP), or None
    mip_offset: float = 0.0  # XeGTAO's DepthMIPSamplingOffset
    depth2: np.ndarray | None = None   # (H, W) the second depth layer (LAYERS 2), or None
    thin_z: float = 1.0      # 1 + thin-occluder compensation


def slice_pixel_setup(position, normal, depth, view, dirs, jitter, radius, *, mip=None,
                      mip_offset=None, mip_levels=5, depth2=None,
                      thin_occluder=0.0) -> SlicePixels:
    """The float64 twin of slice_kernel.h's slice_pixel_setup, over the whole image; with
    `mip_offset` far taps read `mip` (a list of levels, at most `mip_levels` of them),
    `depth2` the second layer (GTAO), `thin_occluder` XeGTAO's compensation."""
    p = np.asarray(position, np.float64)
    d = np.asarray(depth, np.float64)
    height, width = d.shape
    nraw = np.asarray(normal, np.float64)
    n = safe_normalize(nraw, [0.0, 0.0, 1.0])
    v = view_vector(p)
    e1, e2 = view_basis(v)
    bg = is_background(d)
    extent = search_extent_px(radius, np.where(bg, 1.0, d), focal_px(view), width + height)
    x0 = np.arange(width)[None, :] + 0.5 + np.zeros((height, 1))
    y0 = np.arange(height)[:, None] + 0.5 + np.zeros((1, width))
    return SlicePixels(p, nraw, d, n, view.proj_args(), v, e1, e2, bg, extent, x0, y0,
                       per_pixel(np.asarray(dirs, np.float64), height, width),
                       per_pixel(np.asarray(jitter, np.float64), height, width),
                       (n * v).sum(-1),
                       None if mip_offset is None else
                       [np.asarray(m, np.float64) for m in mip[:mip_levels]],
                       0.0 if mip_offset is None else float(mip_offset),
                       None if depth2 is None else np.asarray(depth2, np.float64),
                       1.0 + float(thin_occluder))


class SliceFrame(NamedTuple):
    """One slice of every pixel (slice_kernel.h's SliceFrame)."""
    o: np.ndarray            # (H, W, 3) the slice's direction, perpendicular to v
    u: np.ndarray            # (H, W, 2) its screen direction (pixels, y down)
    npl: np.ndarray          # (H, W) |n_p|
    cosg: np.ndarray
    sing: np.ndarray


def slice_frames(sp: SlicePixels):
    """Each slice's frame in turn (slice_kernel.h's slice_frame; the twin reads every
    slice's direction from the table, the kernel rotates slice 0's)."""
    from .projection import slice_screen_direction
    for s in range(sp.dirs_px.shape[2]):
        o = sp.dirs_px[..., s, 0:1] * sp.e1 + sp.dirs_px[..., s, 1:2] * sp.e2
        npl, cosg, sing = slice_normal(sp.nv, (sp.n * o).sum(-1))
        yield SliceFrame(o, slice_screen_direction(o, sp.v), npl, cosg, sing)


def tap_texel(sp: SlicePixels, ux, uy, off):
    """(ti, tj, on): the texel a tap reads (slice_kernel.h's slice_tap_texel)."""
    height, width = sp.d.shape
    x = sp.x0 + ux * off
    y = sp.y0 + uy * off
    on = (x >= 0) & (x < width) & (y >= 0) & (y < height)
    tj = np.minimum(np.floor(np.where(on, x, 0.0)), width - 1).astype(np.int64)
    ti = np.minimum(np.floor(np.where(on, y, 0.0)), height - 1).astype(np.int64)
    return ti, tj, on


def mip_level(off, mip_offset: float, levels: int):
    """The MIP level of a tap `off` pixels out: clamp(floor(log2(off 2^(1/2 - offset))), 0,
    levels - 1), XeGTAO's round(log2(off) - DepthMIPSamplingOffset) (slice_kernel.h)."""
    with np.errstate(divide="ignore"):
        e = np.floor(np.log2(np.maximum(off * 2.0 ** (0.5 - mip_offset), 1e-30)))
    return np.clip(e, 0, levels - 1).astype(np.int64)


def slice_tap(sp: SlicePixels, ux, uy, off):
    """(D, |D|^2, valid) of the tap `off` pixels from each pixel along (ux, uy)
    (slice_kernel.h's slice_tap): horizon_tap's, or with a MIP the far taps' Q = z r from
    the depth of their level's texel on their own view ray."""
    d, d2, ok = horizon_tap(sp.nraw, sp.d, sp.va, sp.x0, sp.y0, ux, uy, off, sp.p)
    if sp.mip is None:
        return d, d2, ok
    height, width = sp.d.shape
    at, t, shx, shy = sp.va
    ti, tj, on = tap_texel(sp, ux, uy, off)
    lvl = mip_level(off, sp.mip_offset, len(sp.mip))
    zm = np.full(sp.d.shape, np.inf)
    for k, m in enumerate(sp.mip):
        sel = lvl == k
        mi = np.minimum(ti >> k, m.shape[0] - 1)
        mj = np.minimum(tj >> k, m.shape[1] - 1)
        zm = np.where(sel, m[mi, mj], zm)
    okm = (zm < np.inf) & (zm > 0)
    z = np.where(okm, zm, 1.0)
    x = sp.x0 + ux * off
    y = sp.y0 + uy * off
    r = np.stack([(2 * x / width - 1 + shx) * at, (1 - 2 * y / height + shy) * t,
                  -np.ones_like(x)], -1)
    e = z[..., None] * r - sp.p
    e2 = (e * e).sum(-1)
    okf = on & okm & (e2 > 1e-30) & (e2 < np.inf)
    far = lvl > 0
    d = np.where(far[..., None], np.where(okf[..., None], e, 0.0), d)
    d2 = np.where(far, np.where(okf, e2, 0.0), d2)
    return d, d2, np.where(far, okf, ok)


def falloff_d2(sp: SlicePixels, d, d2):
    """The squared distance of a tap's weight and radius cut: |D|^2, or with a thin-occluder
    compensation |(Dx, Dy, (1 + c) Dz)|^2 (XeGTAO's falloffBase; slice_kernel.h)."""
    if sp.thin_z == 1.0:
        return d2
    return d[..., 0] ** 2 + d[..., 1] ** 2 + (sp.thin_z * d[..., 2]) ** 2


def back_cos(sp: SlicePixels, d, ux, uy, off):
    """The horizon cosine of a tap's back point B on the second layer (slice_kernel.h's
    slice_back_cos): the direction D zq/(z2 - zq) + Q, Q = P + D, zq = -Q.z."""
    ti, tj, _ = tap_texel(sp, ux, uy, off)
    z2 = sp.depth2[ti, tj]
    q = sp.p + d
    zq = -q[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        gap = z2 - zq
        s = np.where(gap > 1e-6 * zq, zq / np.where(gap > 1e-6 * zq, gap, 1.0), 1e6)
    b = d * s[..., None] + q
    b2 = (b * b).sum(-1)
    return (b * sp.v).sum(-1) / np.sqrt(np.where(b2 > 1e-30, b2, 1.0))
