"""Constants that a kernel and its numpy twin share, defined once.

Kernels get them as `-D` defines (`kernel_defines`); the twins in `clao.reference` import
them from here. `kernels/common.h` holds a fallback copy for programs built by hand (without
these defines); `tests/test_constants.py` checks that the fallback equals these values.
"""
from __future__ import annotations

CLAO_EPS = 1e-20        # |v|^2 at or below this: a vector too short to normalise
SSAO_GS_EPS = 1e-6      # ssao: Gram-Schmidt while |r - n(r.n)|^2 > SSAO_GS_EPS |r|^2
# the slice methods' first tap, pixels from the pixel's centre: past the pixel itself, whose
# own depth sample would otherwise occlude it
GTAO_MIN_PX = 1.3       # XeGTAO's value (its squared distribution starts there)
VBAO_MIN_PX = 1.3       # GTAO's taps, so GTAO's first tap
HBAO_MIN_PX = 1.0       # Bavoil and Sainz: uniform steps from one pixel out

SHARED = {"CLAO_EPS": CLAO_EPS, "SSAO_GS_EPS": SSAO_GS_EPS, "GTAO_MIN_PX": GTAO_MIN_PX,
          "VBAO_MIN_PX": VBAO_MIN_PX, "HBAO_MIN_PX": HBAO_MIN_PX}


def kernel_defines(*names: str) -> dict[str, float | int]:
    """{name: value} for `Device.kernel(..., defines)`; all shared constants by default."""
    return {n: SHARED[n] for n in (names or SHARED)}
