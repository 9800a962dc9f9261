"""`gbuffer.embree`'s compiled per-ray passes (numba): primary rays through pixel centres,
and the G-buffer values of their hits (`shade_hits` in `clao.stages.gbuffer_embree` is the
numpy version, kept as their oracle).

In a module of their own so that importing the stage (to list or validate it) does not
import numba; `embree_gbuffer` imports this where it runs.
"""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(nogil=True, cache=True)
def primary_rays(r0, r1, xs, ys, rot, origin, near, d_view, org, d_world, t0):
    """Rays through the pixel centres of image rows r0..r1 (W = len(xs)), float32 as
    `view_directions`: the unit view-space direction, its world-space turn (view → world is
    rot's transpose), the start on the near plane (t0 = near / -d.z) and the origin there."""
    width = xs.shape[0]
    for row in range(r1 - r0):
        y = ys[r0 + row]
        for col in range(width):
            i = row * width + col
            x = xs[col]
            inv_len = np.float32(1.0) / np.sqrt(x * x + y * y + np.float32(1.0))
            dx, dy, dz = x * inv_len, y * inv_len, -inv_len
            d_view[i, 0], d_view[i, 1], d_view[i, 2] = dx, dy, dz
            t = near * (np.float32(1.0) / inv_len)
            t0[i] = t
            for a in range(3):
                # d · rot[:, a] as fused multiply-adds, each rounded once to float32 (a
                # float32 product is exact in float64): as the float32 matmul it replaces
                w = np.float32(np.float64(dx) * rot[0, a])
                w = np.float32(np.float64(dy) * rot[1, a] + w)
                w = np.float32(np.float64(dz) * rot[2, a] + w)
                d_world[i, a] = w
                org[i, a] = origin[a] + w * t


@numba.njit(nogil=True, cache=True)
def shade(d_view, t0, tfar, prim, hit_u, hit_v, normal0, normal_du, normal_dv, face_normal,
          albedo, near, far, position_out, normal_out, albedo_out, depth_out, mask_out):
    """The G-buffer values of one chunk of primary rays, in the order of `shade_hits`:
    where a ray hit within [near, far] (depth = t · −d.z), the interpolated shading normal
    n0 + u·(n1 − n0) + v·(n2 − n0), kept where it faces the camera and else the (camera
    facing) face normal, normalised; position d·t, the triangle's albedo, depth, mask 1.
    The outputs hold the background values already; misses leave them."""
    for i in range(prim.shape[0]):
        p = prim[i]
        if p < 0:
            continue
        t = tfar[i] + t0[i]
        dx, dy, dz = d_view[i, 0], d_view[i, 1], d_view[i, 2]
        depth = t * -dz
        if not (np.isfinite(t) and depth >= near and depth <= far):
            continue
        u, v = hit_u[i], hit_v[i]
        sx = normal0[p, 0] + normal_du[p, 0] * u + normal_dv[p, 0] * v
        sy = normal0[p, 1] + normal_du[p, 1] * u + normal_dv[p, 1] * v
        sz = normal0[p, 2] + normal_du[p, 2] * u + normal_dv[p, 2] * v
        s_dot = sx * dx + sy * dy + sz * dz
        s_len = np.sqrt(sx * sx + sy * sy + sz * sz)
        if not (s_len > np.float32(1e-12) and s_dot < 0):
            gx, gy, gz = face_normal[p, 0], face_normal[p, 1], face_normal[p, 2]
            g_len = np.sqrt(gx * gx + gy * gy + gz * gz)
            if g_len > 0:
                sx, sy, sz = gx / g_len, gy / g_len, gz / g_len
            else:
                sx, sy, sz = -dx, -dy, -dz
            s_len = np.float32(1.0)
        normal_out[i, 0], normal_out[i, 1], normal_out[i, 2] = sx / s_len, sy / s_len, sz / s_len
        position_out[i, 0], position_out[i, 1], position_out[i, 2] = dx * t, dy * t, dz * t
        albedo_out[i, 0] = albedo[p, 0]
        albedo_out[i, 1] = albedo[p, 1]
        albedo_out[i, 2] = albedo[p, 2]
        depth_out[i] = depth
        mask_out[i] = 1.0
