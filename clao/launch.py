"""Launch shapes for the image kernels that compile without a bounds test.

PoCL vectorises a kernel across the work-items of a work-group. A bounds test
(`if (j >= width) return;`) puts every load behind a mask, and x86 compilers then turn
loads of one address (sample tables, weights) into masked gathers, whose speed varies by an
order of magnitude between x86 cores. Where the fixed work-group tiles the image exactly,
the kernels compile with `CLAO_PADDED_GRID=0` and have no such test.
"""
from __future__ import annotations

from .device import LOCAL_2D
from .errors import KernelBuildError


def image_grid(width: int, height: int) -> tuple[tuple[int, int], int]:
    """(global size, CLAO_PADDED_GRID) for a width x height image launched with LOCAL_2D:
    the exact image where LOCAL_2D tiles it (0), else the grid padded up to it (1)."""
    lx, ly = LOCAL_2D
    if width % lx == 0 and height % ly == 0:
        return (int(width), int(height)), 0
    return (-(-int(width) // lx) * lx, -(-int(height) // ly) * ly), 1


def check_work_group(kernel, device, local=LOCAL_2D) -> None:
    """Raise `KernelBuildError` (exit 3) where the compiled kernel cannot run work-groups of
    `local` on this device (CL_KERNEL_WORK_GROUP_SIZE, e.g. a GPU compiler that needed
    many registers), instead of failing inside the launch."""
    cl = device.cl
    limit = int(kernel.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE,
                                           device.cl_device))
    size = 1
    for n in local:
        size *= int(n)
    if size > limit:
        raise KernelBuildError(
            f"kernel {kernel.function_name} runs at most {limit} work-items per work-group "
            f"on {device.name}; clao launches {'x'.join(map(str, local))} = {size}",
            fix="use another --device, or report this device and driver to clao")
