"""Constants that a kernel and its numpy twin share, defined once.

Kernels get them as `-D` defines (`kernel_defines`); the twins in `clao.reference` import
them from here. `kernels/common.h` holds a fallback copy for programs built by hand (without
these defines); `tests/test_constants.py` checks that the fallback equals these values.
"""
from __future__ import annotations

CLAO_EPS = 1e-20        # |v|^2 at or below this: a vector too short to normalise
SSAO_GS_EPS = 1e-6      # ssao: Gram-Schmidt while |r - n(r.n)|^2 > SSAO_GS_EPS |r|^2
SSAO_PIXELS_PER_ITEM = 8   # ssao: pixels of one row per work-item (float8 lanes)
BP_PIXELS_PER_ITEM = 8     # blinn_phong: likewise

SHARED = {"CLAO_EPS": CLAO_EPS, "SSAO_GS_EPS": SSAO_GS_EPS,
          "SSAO_PIXELS_PER_ITEM": SSAO_PIXELS_PER_ITEM, "BP_PIXELS_PER_ITEM": BP_PIXELS_PER_ITEM}


def kernel_defines(*names: str) -> dict[str, float | int]:
    """{name: value} for `Device.kernel(..., defines)`; all shared constants by default."""
    return {n: SHARED[n] for n in (names or SHARED)}
