"""Numpy float64 twins of `kernels/common.h`: the shared maths every reference uses.

Each function mirrors one CLAO_* macro (and the float3 wrapper of the same name) of
common.h; the constants come from `clao.constants`, as the kernels' -D defines do.
"""
from __future__ import annotations

import numpy as np

from ..constants import CLAO_EPS  # noqa: F401  (re-exported for the references)


def is_background(depth: np.ndarray) -> np.ndarray:
    """common.h `is_background`, i.e. not CLAO_FOREGROUND."""
    return ~((depth < np.inf) & (depth > 0))


def safe_normalize(v: np.ndarray, fallback) -> np.ndarray:
    """common.h CLAO_SAFE_NORMALIZE3 / `safe_normalize` over (..., 3) arrays."""
    len2 = (v * v).sum(-1, keepdims=True)
    ok = (len2 > CLAO_EPS) & (len2 < np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = v / np.sqrt(np.where(ok, len2, 1.0))
    return np.where(ok, unit, np.broadcast_to(np.asarray(fallback, float), v.shape))


def onb_frisvad(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """common.h CLAO_ONB_FRISVAD3 / `onb_frisvad` over (..., 3) unit normals: (t, b)."""
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    s = np.where(z >= 0, 1.0, -1.0)
    a = -1.0 / (s + z)
    c = x * y * a
    t = np.stack([1.0 + s * x * x * a, s * c, -s * x], -1)
    b = np.stack([c, s + y * y * a, -y], -1)
    return t, b


def clamp01(x: np.ndarray) -> np.ndarray:
    """common.h CLAO_CLAMP01 / `clamp01`: min(max(x, 0), 1), NaN -> 0."""
    return np.where(x > 0, np.where(x < 1, x, 1.0), 0.0)


def smoothstep01(x: np.ndarray) -> np.ndarray:
    """common.h CLAO_SMOOTHSTEP_OF_CLAMPED(CLAO_CLAMP01(x)), as ssao.cl takes it."""
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def project_to_pixel(p: np.ndarray, width: int, height: int, at: float, t: float,
                     shx: float = 0.0, shy: float = 0.0):
    """common.h CLAO_PROJECT (with CLAO_PROJECTION_CONSTANTS): continuous (x = column,
    y = row), (shx, shy) the principal point's shift; NaN behind the camera."""
    w = -p[..., 2]
    ok = w > 0
    ws = np.where(ok, w, 1.0)
    x = (p[..., 0] / (ws * at) + 1.0 - shx) * 0.5 * width
    y = (1.0 + shy - p[..., 1] / (ws * t)) * 0.5 * height
    return np.where(ok, x, np.nan), np.where(ok, y, np.nan)
