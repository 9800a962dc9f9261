"""Numpy float64 twins of `kernels/projection.h`: view vectors, the slice basis, screen
directions and the search extent of the slice methods. Arrays are (..., 3) vectors."""
from __future__ import annotations

import numpy as np


def _unit(v: np.ndarray, fallback) -> np.ndarray:
    l2 = (v * v).sum(-1, keepdims=True)
    ok = l2 > 1e-30
    out = v / np.sqrt(np.where(ok, l2, 1.0))
    return np.where(ok, out, np.broadcast_to(np.asarray(fallback, float), v.shape))


def view_vector(p: np.ndarray) -> np.ndarray:
    """V = -P / |P| (towards the camera); +z where P is zero."""
    return _unit(-np.asarray(p, np.float64), [0.0, 0.0, 1.0])


def view_basis(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(e1, e2): orthonormal basis of the plane perpendicular to V; e1 = normalize(y x V)."""
    vx, vz = v[..., 0], v[..., 2]
    e1 = _unit(np.stack([vz, np.zeros_like(vz), -vx], -1), [1.0, 0.0, 0.0])
    return e1, np.cross(v, e1)


def slice_screen_direction(o: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(..., 2) unit pixel direction (x right, y down) of the slice plane span(V, o)."""
    k = o[..., 2] / np.maximum(v[..., 2], 1e-30)
    d = o[..., :2] - v[..., :2] * k[..., None]
    d = d * np.array([1.0, -1.0])
    l2 = (d * d).sum(-1, keepdims=True)
    ok = l2 > 1e-30
    return np.where(ok, d / np.sqrt(np.where(ok, l2, 1.0)), [1.0, 0.0])


def search_extent_px(radius: float, depth: np.ndarray, f_px: float, max_px: float):
    """radius * f_px / (depth - radius), or max_px where depth <= radius; at most max_px."""
    den = np.asarray(depth, np.float64) - radius
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.where(den > 0, radius * f_px / np.where(den > 0, den, 1.0), max_px)
    return np.minimum(e, max_px)


def focal_px(view) -> float:
    """Pixels per unit of view-space length at depth 1: H / (2 tan(fov_y / 2))."""
    return view.height / (2.0 * np.tan(np.radians(view.fov_y) / 2.0))
