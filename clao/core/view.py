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
