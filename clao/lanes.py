"""Pixels per work-item for the image kernels written in explicit vector lanes
(`kernels/ssao.cl`, `kernels/blinn_phong.cl`), chosen per device from its reported
properties, never its name.

A device whose work-items have SIMD lanes of their own (CPUs: PoCL reports a native float
vector width of 4-16) runs a float8 of eight neighbouring pixels as vector instructions:
8 pixels per item (on PoCL several times faster than 1, `bench/bench_seed.py
--pixels-per-item 1,8`). A device whose work-item is one scalar lane of a SIMT warp (GPUs
report width 1) runs a float8 as eight serial lanes: 8x fewer work-items to hide latency,
8x the registers, strided loads. One pixel per item there. The threshold is the one the
BVH layout uses (`clao.accel.upload.WIDE_MIN_VECTOR_WIDTH`), for the same reason.
"""
from __future__ import annotations

from dataclasses import dataclass

from .accel.upload import WIDE_MIN_VECTOR_WIDTH
from .constants import PIXELS_PER_ITEM_CHOICES, SIMD_PIXELS_PER_ITEM

#: The values a stage's `pixels_per_item` parameter takes.
PIXELS_PER_ITEM_DOC = ("pixels of one row per work-item: auto picks 8 (float8 lanes) where "
                       "the device's native float vector width is >= "
                       f"{WIDE_MIN_VECTOR_WIDTH} (CPUs), else 1 (GPUs); 1 or 8 forces it")


def exact_pixels_per_item(value):
    """A pydantic before-validator: "auto" or an int, not a bool or float that equals one
    (YAML `true` would otherwise pass as 1)."""
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise ValueError(f"pixels_per_item must be auto, "
                         f"{' or '.join(map(str, PIXELS_PER_ITEM_CHOICES))}, not {value!r}")
    return value


@dataclass(frozen=True)
class PixelsChoice:
    pixels_per_item: int
    reason: str

    def report(self) -> dict:
        return {"pixels_per_item": self.pixels_per_item,
                "pixels_per_item_reason": self.reason}


def auto_pixels_per_item(cl_device) -> PixelsChoice:
    """8 where the device reports native float vector width >= WIDE_MIN_VECTOR_WIDTH, else 1."""
    width = int(getattr(cl_device, "native_vector_width_float", 1) or 1)
    if width >= WIDE_MIN_VECTOR_WIDTH:
        return PixelsChoice(SIMD_PIXELS_PER_ITEM, f"native float vector width {width} >= "
                            f"{WIDE_MIN_VECTOR_WIDTH}: float{SIMD_PIXELS_PER_ITEM} lanes are "
                            "SIMD per work-item")
    return PixelsChoice(1, f"native float vector width {width} < {WIDE_MIN_VECTOR_WIDTH}: "
                        "scalar work-items (SIMT), one pixel each")


def choose_pixels_per_item(device, requested="auto") -> PixelsChoice:
    """The strategy for `device` (a clao Device): `requested` 1 or 8 forces it."""
    if requested != "auto":
        n = int(requested)
        if n not in PIXELS_PER_ITEM_CHOICES:
            raise ValueError(f"pixels_per_item {requested!r}: one of auto, "
                             f"{', '.join(map(str, PIXELS_PER_ITEM_CHOICES))}")
        return PixelsChoice(n, "forced by the stage's pixels_per_item parameter")
    return auto_pixels_per_item(device.cl_device)
