"""The camera every stage shares: a pinhole looking down -Z, square pixels, with an optional
principal-point shift (an asymmetric frustum and a frame's sub-pixel jitter; SPEC's
"Conventions": the symmetric fov_y formula is the special case of no shift).

The model (docs/conventions.md, "Spaces and the camera"). A perspective matrix acting on
column vectors with m00 = sx, m02 = cx, m11 = sy, m12 = cy maps a view point p to
ndc_x = sx px/(-pz) - cx, ndc_y = sy py/(-pz) - cy, and pixels to x = (ndc_x + 1) W/2,
y = (1 - ndc_y) H/2 (x right, y down, a pixel's centre at +0.5). With at = 1/sx = a t,
t = 1/sy = tan(fov_y/2) (square pixels: sy/sx = W/H) and the shift (shx, shy), the
unnormalised ray through the continuous image point (x, y) is

    r = ((2x/W - 1 + shx) at, (1 - 2y/H + shy) t, -1),

i.e. x = ox + f px/(-pz), y = oy - f py/(-pz) with the focal length f = H/(2t) pixels and
the principal point (ox, oy) = ((1 - shx) W/2, (1 + shy) H/2). A jitter (jx, jy) (pixels,
x right, y down) moves the point pixel (i, j) samples to (j + 0.5 + jx, i + 0.5 + jy), which
is the shift shx = cx + 2 jx/W, shy = cy - 2 jy/H: every stage then samples pixel centres
of the shifted model. The kernels take (width, height, at, t, shx, shy) as arguments.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class View:
    """Camera intrinsics shared by every stage: pinhole, square pixels, looking down -Z,
    principal point shifted by (shx, shy) in NDC units (0, 0: SPEC's symmetric case)."""
    width: int
    height: int
    fov_y: float            # degrees
    near: float = 0.0
    far: float = math.inf
    shx: float = 0.0        # principal-point shift, NDC x (the matrix's m02 plus jitter)
    shy: float = 0.0        # NDC y (m12 plus jitter)

    @property
    def tan_half(self) -> float:
        return math.tan(math.radians(self.fov_y) / 2.0)

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def focal_px(self) -> float:
        """f = H / (2 tan(fov_y/2)): pixels per unit of view-space length at depth 1."""
        return 0.5 * self.height / self.tan_half

    @property
    def principal_point(self) -> tuple[float, float]:
        """(ox, oy): where the optical axis meets the image, continuous pixel coordinates."""
        return ((1.0 - self.shx) * 0.5 * self.width, (1.0 + self.shy) * 0.5 * self.height)

    @property
    def symmetric(self) -> bool:
        return self.shx == 0.0 and self.shy == 0.0

    def proj_args(self) -> tuple[float, float, float, float]:
        """(at, t, shx, shy) in float64, as the twins take the projection."""
        t = self.tan_half
        return (self.aspect * t, t, float(self.shx), float(self.shy))

    def kernel_args(self):
        """(width, height, a·t, t, shx, shy) as the kernels' projection arguments."""
        at, t, shx, shy = self.proj_args()
        return (np.int32(self.width), np.int32(self.height), np.float32(at), np.float32(t),
                np.float32(shx), np.float32(shy))

    def matrix(self, near: float = 0.05, far: float = 1000.0) -> np.ndarray:
        """The OpenGL-style projection of this view (acting on column vectors, depth row of
        [-1, 1] NDC), with the shift as its m02, m12."""
        at, t, shx, shy = self.proj_args()
        m = np.zeros((4, 4))
        m[0, 0], m[1, 1] = 1.0 / at, 1.0 / t
        m[0, 2], m[1, 2] = shx, shy
        m[2, 2], m[2, 3] = -(far + near) / (far - near), -2.0 * far * near / (far - near)
        m[3, 2] = -1.0
        return m


def shift_of(m02: float, m12: float, jitter, width: int, height: int) -> tuple[float, float]:
    """The NDC shift (shx, shy) of a matrix's off-axis terms and a jitter in pixels (x right,
    y down; see the module docstring). The one place jitter's sign and axes are defined."""
    jx, jy = (float(jitter[0]), float(jitter[1])) if jitter is not None else (0.0, 0.0)
    return (float(m02) + 2.0 * jx / width, float(m12) - 2.0 * jy / height)


def view_rays(view: View, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Unnormalised view rays (z = -1) through pixel centres (float64, (..., 3))."""
    t = view.tan_half
    # the symmetric formula's own order of operations (shx = 0 adds exactly nothing)
    x = (2.0 * (cols + 0.5) / view.width - 1.0 + view.shx) * view.aspect * t
    y = (1.0 - 2.0 * (rows + 0.5) / view.height + view.shy) * t
    return np.stack([x, y, -np.ones_like(x)], axis=-1)


def view_directions(view: View, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Unit view-space directions through pixel centres (float64, (..., 3)): SPEC's
    pixel-ray formula, with the view's principal-point shift."""
    d = view_rays(view, rows, cols)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)
