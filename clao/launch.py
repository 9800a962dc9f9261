"""Launch shapes for the image kernels that compile without a bounds test.

PoCL vectorises a kernel across the work-items of a work-group. A bounds test
(`if (j >= width) return;`) puts every load behind a mask, and x86 compilers then turn
loads of one address (sample tables, weights) into masked gathers, whose speed varies by an
order of magnitude between x86 cores. Where the fixed work-group tiles the image exactly,
the kernels compile with `CLAO_PADDED_GRID=0` and have no such test.
"""
from __future__ import annotations

from .device import LOCAL_2D


def image_grid(width: int, height: int) -> tuple[tuple[int, int], int]:
    """(global size, CLAO_PADDED_GRID) for a width x height image launched with LOCAL_2D:
    the exact image where LOCAL_2D tiles it (0), else the grid padded up to it (1)."""
    lx, ly = LOCAL_2D
    if width % lx == 0 and height % ly == 0:
        return (int(width), int(height)), 0
    return (-(-int(width) // lx) * lx, -(-int(height) // ly) * ly), 1
