"""The camera every stage shares: a pinhole looking down -Z (SPEC's pixel-ray formula)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class View:
    """Camera intrinsics shared by every stage: pinhole, square pixels, looking down -Z."""
    width: int
    height: int
    fov_y: float            # degrees
    near: float = 0.0
    far: float = math.inf

    @property
    def tan_half(self) -> float:
        return math.tan(math.radians(self.fov_y) / 2.0)

    @property
    def aspect(self) -> float:
        return self.width / self.height

    def kernel_args(self):
        """(width, height, aspect·tan, tan) as the kernels' projection arguments."""
        return (np.int32(self.width), np.int32(self.height),
                np.float32(self.aspect * self.tan_half), np.float32(self.tan_half))


def view_directions(view: View, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Unit view-space directions through pixel centres (float64, (..., 3)): SPEC's
    pixel-ray formula."""
    t = view.tan_half
    x = (2.0 * (cols + 0.5) / view.width - 1.0) * view.aspect * t
    y = (1.0 - 2.0 * (rows + 0.5) / view.height) * t
    d = np.stack([x, y, -np.ones_like(x)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)
