"""Constants that a kernel and its numpy twin share, defined once.

Kernels get them as `-D` defines (`kernel_defines`); the twins in `clao.reference` import
them from here. `kernels/common.h` holds a fallback copy for programs built by hand (without
these defines); `tests/test_constants.py` checks that the fallback equals these values.
"""
from __future__ import annotations

CLAO_EPS = 1e-20        # |v|^2 at or below this: a vector too short to normalise
SSAO_GS_EPS = 1e-6      # ssao: Gram-Schmidt while |r - n(r.n)|^2 > SSAO_GS_EPS |r|^2
# ssao / blinn_phong: pixels of one row per work-item, chosen per device (clao/lanes.py)
# and passed as -DSSAO_PIXELS_PER_ITEM / -DBP_PIXELS_PER_ITEM; the kernels #error otherwise
SIMD_PIXELS_PER_ITEM = 8            # float8 lanes: CPUs
PIXELS_PER_ITEM_CHOICES = (1, SIMD_PIXELS_PER_ITEM)
# the CPU strategy's width under the kernels' own names (the kernels' fallback value)
SSAO_PIXELS_PER_ITEM = BP_PIXELS_PER_ITEM = SIMD_PIXELS_PER_ITEM

SHARED = {"CLAO_EPS": CLAO_EPS, "SSAO_GS_EPS": SSAO_GS_EPS}


def kernel_defines(*names: str) -> dict[str, float | int]:
    """{name: value} for `Device.kernel(..., defines)`; all shared constants by default."""
    return {n: SHARED[n] for n in (names or SHARED)}
