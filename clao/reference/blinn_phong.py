"""Numpy float64 reference of `kernels/blinn_phong.cl`."""
from __future__ import annotations

import numpy as np

from .common import clamp01, safe_normalize


def _dot(a, b):
    return (a * b).sum(-1, keepdims=True)


def blinn_phong_reference(position, normal, albedo, mask, ao, lights, *, ambient=0.3,
                          shininess=16.0, ao_power=2.0, ao_ambient_only=False,
                          background=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Linear RGB (H, W, 3) float64, as `blinn_phong.cl` computes it.

    Args:
        position, normal, albedo: (H, W, 3) view space / linear RGB.
        mask: (H, W); ao: (H, W) or None (AO = 1).
        lights: the packed view-space table (n, 8) of `clao.stages.blinn_phong.pack_lights`.
    """
    p = np.asarray(position, np.float64)
    c = np.asarray(albedo, np.float64)
    v = safe_normalize(-p, [0.0, 0.0, 1.0])
    n = safe_normalize(np.asarray(normal, np.float64), v)
    direct = np.zeros_like(p)
    for row in np.asarray(lights, np.float64).reshape(-1, 8):
        lv = row[1:4]
        att = 1.0
        if row[0] > 0.5:
            dv = lv - p
            d2 = _dot(dv, dv)
            l = safe_normalize(dv, n)
            if row[7] > 0.5:
                att = 1.0 / np.maximum(d2, 1e-12)
        else:
            l = np.broadcast_to(lv, p.shape)
        ndl = _dot(n, l)
        h = safe_normalize(l + v, n)
        spec = clamp01(_dot(n, h)) ** shininess
        direct += np.where(ndl > 0, row[4:7] * att * (ndl * c + spec), 0.0)
    if ao is None:
        occ = np.ones(p.shape[:2] + (1,))
    else:
        a = np.asarray(ao, np.float64)[..., None]
        occ = clamp01(a) ** ao_power
    amb = ambient * c
    out = amb * occ + direct if ao_ambient_only else (amb + direct) * occ
    fg = np.asarray(mask)[..., None] > 0.5
    return np.where(fg, out, np.asarray(background, np.float64))
