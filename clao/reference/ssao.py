"""Numpy float64 reference of `kernels/ssao.cl` (Crytek/Chapman hemisphere SSAO).

Vectorised over pixels, one loop over samples; every branch of the kernel (background,
Gram-Schmidt guard, off-screen and background samples, bias, range check) is mirrored.
Feed it the kernel's own arrays: `clao.stages.ssao.sample_arrays(samples, noise_size, seed)`.
"""
from __future__ import annotations

import numpy as np

from ..constants import SSAO_GS_EPS as GS_EPS  # ssao.cl gets it as -DSSAO_GS_EPS
from .common import (CLAO_EPS, is_background, onb_frisvad, project_to_pixel,  # noqa: F401
                     safe_normalize, smoothstep01)


def tangent_frames(normal: np.ndarray, noise: np.ndarray):
    """Per-pixel (n, T, B) exactly as the kernel builds them (H, W, 3 each)."""
    h, w = normal.shape[:2]
    ns = noise.shape[0]
    n = safe_normalize(normal, [0.0, 0.0, 1.0])
    ii, jj = np.meshgrid(np.arange(h) % ns, np.arange(w) % ns, indexing="ij")
    r = noise[ii, jj]
    g = r - n * (r * n).sum(-1, keepdims=True)
    g2 = (g * g).sum(-1, keepdims=True)
    use_gs = (g2 > GS_EPS * (r * r).sum(-1, keepdims=True)) & (g2 > CLAO_EPS)
    tg_gs = g / np.sqrt(np.where(use_gs, g2, 1.0))
    tf, bf = onb_frisvad(n)
    tg = np.where(use_gs, tg_gs, tf)
    bt = np.where(use_gs, np.cross(n, tg_gs), bf)
    return n, tg, bt


def inverse_depth_gradient(p, n, width, height, at, t):
    """(d(1/depth)/dx, d(1/depth)/dy) per pixel of P's tangent plane n.X = n.P, pixels:
    on it 1/depth = (n . r(x, y)) / (n . P), r = ((2x/W - 1) at, (1 - 2y/H) t, -1), affine
    in (x, y). 0 where the plane (nearly) contains the camera (ssao.cl's
    DEPTH_TEST_GRADIENT)."""
    c = (n * p).sum(-1)
    ok = (c < 0) & (c * c > 1e-12 * (p * p).sum(-1))
    ic = np.where(ok, 1.0 / np.where(ok, c, -1.0), 0.0)
    return n[..., 0] * (2.0 * at / width) * ic, -n[..., 1] * (2.0 * t / height) * ic


def ssao_reference(position: np.ndarray, normal: np.ndarray, depth: np.ndarray, view,
                   kernel: np.ndarray, noise: np.ndarray, radius: float,
                   bias: float, depth_test: str = "gradient") -> np.ndarray:
    """Accessibility (H, W) float64, as `ssao.cl` computes it.

    Args:
        position, normal: (H, W, 3) view space; depth: (H, W), +inf at background.
        view: the camera (a `clao.core.view.View`).
        kernel: (N, 3) tangent-space samples; noise: (S, S, 3) rotation vectors.
        radius, bias: world units.
        depth_test: "nearest" (the seed), "plane" (the tap's tangent-plane depth along
            the sample's view ray, as ssao.cl with DEPTH_TEST_PLANE) or "gradient" (the tap's
            depth moved to the sample's sub-pixel position along P's tangent plane, as
            ssao.cl with DEPTH_TEST_GRADIENT).
    """
    p = np.asarray(position, np.float64)
    d = np.asarray(depth, np.float64)
    kernel = np.asarray(kernel, np.float64)
    noise = np.asarray(noise, np.float64)
    width, height = int(view.width), int(view.height)
    bg = is_background(d)
    n, tg, bt = tangent_frames(np.asarray(normal, np.float64), noise)
    if depth_test == "gradient":
        _, _, at, t, _, _ = view.kernel_args()      # the gradient does not see the shift
        gx, gy = inverse_depth_gradient(p, n, width, height, at, t)
    occlusion = np.zeros(d.shape)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for k in kernel:
            sp = p + radius * (tg * k[0] + bt * k[1] + n * k[2])
            x, y = project_to_pixel(sp, width, height, *view.proj_args())
            on = (x >= 0) & (x < width) & (y >= 0) & (y < height)
            sj = np.where(on, np.minimum(np.floor(np.where(on, x, 0)), width - 1), 0).astype(int)
            si = np.where(on, np.minimum(np.floor(np.where(on, y, 0)), height - 1), 0).astype(int)
            ds = d[si, sj]
            if depth_test == "plane":
                q = p[si, sj]
                m = np.asarray(normal, np.float64)[si, sj]
                r = sp / -sp[..., 2:3]
                mr = (m * r).sum(-1)
                lam = (m * q).sum(-1) / mr
                plane = (mr < -1e-6) & (lam > 0) & np.isfinite(lam)
                ds = np.where(~is_background(ds) & plane, lam, ds)
            lim = -sp[..., 2] - bias
            if depth_test == "gradient":
                # the occlusion test's tap depth moved to S's sub-pixel position along P's
                # tangent plane (1/depth is affine in the pixel coordinates there):
                # ds / den <= lim, as ds <= den lim; the range weight keeps ds
                den = 1.0 + ds * (gx * (x - sj - 0.5) + gy * (y - si - 0.5))
                lim = np.where((den >= 0.5) & (den <= 2.0), den, 1.0) * lim
            occ = on & ~is_background(ds) & (ds <= lim)
            dd = np.abs(d - ds)
            weight = np.where(dd > 0, smoothstep01(radius / np.where(dd > 0, dd, 1.0)), 1.0)
            occlusion += np.where(occ, weight, 0.0)
    ao = np.clip(1.0 - occlusion / len(kernel), 0.0, 1.0)
    return np.where(bg, 1.0, ao)
