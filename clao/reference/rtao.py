"""Float64 twin of the ray-traced AO references' per-ray geometry (`ao.rtao`'s rtao.cl and
`ao.rtao_embree`): the geometric normal of the hit triangle, and SPEC's convention for a
direction sampled about the shading normal that falls below the geometric plane.

Both stages do these in the order written here; their tests compare against these.
"""
from __future__ import annotations

import numpy as np

from .common import safe_normalize


def face_normals_toward(v0: np.ndarray, v1: np.ndarray, v2: np.ndarray,
                        eye: np.ndarray) -> np.ndarray:
    """Unit face normals of triangles (v0, v1, v2) (each (..., 3)), turned to the side of
    `eye` (a point, (3,) or (..., 3)): n_g = normalize((v1 − v0) × (v2 − v0)), negated
    where n_g·(eye − v0) < 0. Degenerate triangles get (0, 0, 0)."""
    ng = safe_normalize(np.cross(v1 - v0, v2 - v0), (0.0, 0.0, 0.0))
    side = (ng * (np.asarray(eye, np.float64) - v0)).sum(-1, keepdims=True)
    return np.where(side < 0, -ng, ng)


def reflect_below(omega: np.ndarray, ng: np.ndarray) -> np.ndarray:
    """SPEC: a direction below the geometric plane (n_g·ω < 0) is reflected into it,
    ω − 2(n_g·ω) n_g; others are kept. `omega`, `ng` (..., 3); `ng` unit (or 0: no-op).

    Order of operations (the stages do the same): d = n_g.x ω.x + n_g.y ω.y + n_g.z ω.z,
    then, where d < 0, each component ω.k − (2 d) n_g.k."""
    d = omega[..., 0] * ng[..., 0] + omega[..., 1] * ng[..., 1] + omega[..., 2] * ng[..., 2]
    two_d = np.where(d < 0, 2.0 * d, 0.0)[..., None]
    return np.where(d[..., None] < 0, omega - two_d * ng, omega)
