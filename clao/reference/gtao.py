"""Numpy float64 reference of `kernels/gtao.cl` (GTAO, Jimenez et al. 2016).

Vectorised over pixels, loops over slices and steps exactly as the kernel; feed it the
kernel's own noise tables (`clao.reference.noise.slice_directions`, `step_jitter`).
"""
from __future__ import annotations

import numpy as np

from ..constants import GTAO_MIN_PX

from .horizon import (back_cos, falloff_d2, slice_arc, slice_bent, slice_frames,
                      slice_open_arc, slice_pixel_setup, slice_tap, tap_offset_px)



def falloff_coefficients(radius: float, falloff: bool, falloff_range: float = 0.615):
    """(mul, add) of XeGTAO's distance weight clamp01(|D| mul + add); (0, 1) = hard cut."""
    if not falloff:
        return 0.0, 1.0
    rng = falloff_range * radius
    start = radius - rng
    return -1.0 / rng, start / rng + 1.0


def multibounce(ao: np.ndarray, albedo: np.ndarray) -> np.ndarray:
    """Jimenez's cubic fit of multiple bounces from the albedo's luminance."""
    lum = albedo @ np.array([0.2126, 0.7152, 0.0722])
    a = 2.0404 * lum - 0.3324
    b = -4.7951 * lum + 0.6417
    c = 2.7552 * lum + 0.6903
    return np.clip(np.maximum(ao, ((ao * a + b) * ao + c) * ao), 0.0, 1.0)


def gtao_horizon_cos(sp, fr, side, steps, power, min_px, radius, falloff_mul, falloff_add):
    """GTAO's largest horizon cosine along one side of a slice (gtao_estimator.h)."""
    lo = -side * fr.sing
    best = lo.copy()
    for k in range(steps):
        off = tap_offset_px(k, steps, sp.jit, sp.extent, power, min_px)
        ux, uy = side * fr.u[..., 0], side * fr.u[..., 1]
        d, d2, ok = slice_tap(sp, ux, uy, off)
        inv = 1.0 / np.sqrt(np.where(ok, d2, 1.0))
        hc = (d * sp.v).sum(-1) * inv
        fd2 = falloff_d2(sp, d, d2)
        w0 = np.sqrt(fd2) * falloff_mul + falloff_add
        w = np.where(ok & (fd2 <= radius * radius), np.clip(w0, 0.0, 1.0), 0.0)
        shc = lo + (hc - lo) * w
        if sp.depth2 is None:
            best = np.maximum(best, shc)
        else:       # the horizon meets the tap's slab [Q, B] (gtao_estimator.h)
            best = np.where((shc > best) & (back_cos(sp, d, ux, uy, off) <= best), shc, best)
    return best


def gtao_reference(position, normal, depth, view, dirs, jitter, radius, *, steps,
                   falloff=True, falloff_range=0.615, albedo=None, power=2,
                   min_px=GTAO_MIN_PX, return_slices=False, return_bent_normal=False,
                   clamp_above=True, normalize=True, **options):
    """Accessibility (H, W) float64 as `gtao.cl` computes it.

    Args:
        position, normal: (H, W, 3) view space; depth (H, W), +inf at background.
        view: the camera (`width`, `height`, `fov_y`).
        dirs: (64, 64, S, 2) slice directions; jitter: (64, 64) tap offsets.
        radius: world units; steps: taps per side per slice.
        falloff: XeGTAO's distance falloff, else a hard cut at `radius`.
        albedo: (H, W, 3) to apply the multi-bounce fit; None for none.
        return_slices: also return the per-slice |n_p| a_hat, (S, H, W).
        normalize: divide by the same slices' unoccluded measure sum |n_p| A (gtao.cl's
            NORMALIZE) rather than by their count; exactly 1 where nothing occludes.
        return_bent_normal: also return the bent normal (H, W, 3): the sum over slices of
            |n_p| int_{h1}^{h2} (cos t V + sin t o) cos(t - g)|sin t| dt, normalised; n where
            the sum is ~0, 0 at background. Returned after ao (and before the slices).
        **options: slice_pixel_setup's mip, mip_offset, mip_levels, depth2, thin_occluder.
    """
    sp = slice_pixel_setup(position, normal, depth, view, dirs, jitter, radius, **options)
    mul, add = falloff_coefficients(radius, falloff, falloff_range)
    slices = []
    vis_open = np.zeros(sp.d.shape)
    bent = np.zeros_like(sp.p)
    for fr in slice_frames(sp):
        npl, cosg, sing, v, o = fr.npl, fr.cosg, fr.sing, sp.v, fr.o
        args = (steps, power, min_px, radius, mul, add)
        c2 = gtao_horizon_cos(sp, fr, 1.0, *args)
        c1 = gtao_horizon_cos(sp, fr, -1.0, *args)
        h2, h1 = np.arccos(np.clip(c2, -1, 1)), -np.arccos(np.clip(c1, -1, 1))
        s2, s1 = np.sqrt(np.maximum(1 - c2 * c2, 0)), -np.sqrt(np.maximum(1 - c1 * c1, 0))
        slices.append(npl * (slice_arc(h1, c1, s1, cosg, sing)
                             + slice_arc(h2, c2, s2, cosg, sing)))
        vis_open += npl * slice_open_arc(cosg, sing)
        bv1, bo1 = slice_bent(c1, s1, cosg, sing)
        bv2, bo2 = slice_bent(c2, s2, cosg, sing)
        bent += npl[..., None] * ((bv1 + bv2)[..., None] * v + (bo1 + bo2)[..., None] * o)
    slices = np.array(slices)
    if normalize:                                                        # NORMALIZE
        ok = vis_open > 1e-20
        ao = np.where(ok, slices.sum(0) / np.where(ok, vis_open, 1.0), 1.0)
    else:
        ao = slices.mean(0)
    ao = np.clip(ao, 0.0, 1.0 if clamp_above else np.inf)                # CLAMP_ABOVE
    if albedo is not None:
        ao = multibounce(ao, np.asarray(albedo, np.float64))
    ao = np.where(sp.bg, 1.0, ao)
    result = (ao,)
    if return_bent_normal:
        length2 = (bent * bent).sum(-1, keepdims=True)
        ok = length2 > 1e-20
        bent = np.where(ok, bent / np.sqrt(np.where(ok, length2, 1.0)), sp.n)
        result += (np.where(sp.bg[..., None], 0.0, bent),)
    if return_slices:
        result += (slices,)
    return result if len(result) > 1 else ao
