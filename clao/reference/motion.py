"""Numpy float64 reference of `kernels/motion.cl`: screen-space motion vectors of a
G-buffer, from the previous frame's camera.

A pixel's surface point p (view space of this frame) is carried to the previous frame's
view space by M = V_prev · V_cur⁻¹ (world-to-view matrices, 4x4), and both points are
projected through the pinhole of docs/conventions.md to continuous pixel coordinates
(x right, y down, a pixel's centre at +0.5):

    x = (p.x / −p.z / (a·t) + 1) · W / 2,   y = (1 − p.y / −p.z / t) · H / 2

motion = (x_prev − x, y_prev − y): where the point was in the previous frame minus where it
is now, in pixels. Background pixels, and points on or behind the previous camera's plane
(−z ≤ 1e−6), get 0, as does every pixel of a first frame (no previous camera).
"""
from __future__ import annotations

import numpy as np

BEHIND = 1e-6          # -z at or below this: no previous projection (BEHIND in motion.cl)


def previous_from_current(view_matrix, previous_view_matrix) -> np.ndarray:
    """M = V_prev · V_cur⁻¹ (4x4 float64): this frame's view space → the previous frame's;
    exactly the identity for a camera that did not move (so a still camera's motion is 0)."""
    cur = np.asarray(view_matrix, np.float64)
    prev = np.asarray(previous_view_matrix, np.float64)
    if np.array_equal(cur, prev):
        return np.eye(4)
    return prev @ np.linalg.inv(cur)


def project(p: np.ndarray, width: int, height: int, at: float, t: float, shx: float = 0.0,
            shy: float = 0.0):
    """Continuous pixel coordinates (x, y) of view-space points (..., 3) and whether each
    lies in front of the camera (−z > BEHIND); (shx, shy) the principal point's shift
    (clao/core/view.py)."""
    z = -p[..., 2]
    front = z > BEHIND
    zs = np.where(front, z, 1.0)
    x = (p[..., 0] / zs / at + 1.0 - shx) * width / 2.0
    y = (1.0 + shy - p[..., 1] / zs / t) * height / 2.0
    return x, y, front


def motion_vectors(position: np.ndarray, depth: np.ndarray, view, matrix) -> np.ndarray:
    """(H, W, 2) float64 motion of each pixel's point (see the module); `matrix` is
    `previous_from_current(...)` or None (a first frame: all 0); `view` a `View`."""
    p = np.asarray(position, np.float64)
    h, w = p.shape[:2]
    out = np.zeros((h, w, 2))
    if matrix is None:
        return out
    m = np.asarray(matrix, np.float64)
    args = view.proj_args()
    q = p @ m[:3, :3].T + m[:3, 3]
    x0, y0, f0 = project(p, w, h, *args)
    x1, y1, f1 = project(q, w, h, *args)
    d = np.asarray(depth, np.float64)
    ok = (d < np.inf) & (d > 0) & f0 & f1
    out[..., 0] = np.where(ok, x1 - x0, 0.0)
    out[..., 1] = np.where(ok, y1 - y0, 0.0)
    return out
