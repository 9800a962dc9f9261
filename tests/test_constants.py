"""Constants shared by kernels and their numpy twins come from `clao.constants` alone:
the kernels get them as -D defines, and the fallback copies in the kernel sources (for
programs built by hand) equal them."""
from __future__ import annotations

import re

import numpy as np
import pytest

from clao import constants
from clao.reference import common as ref_common
from clao.reference import ssao as ref_ssao
from clao.resources import kernels_dir


def _fallbacks(text: str) -> dict[str, float]:
    pat = re.compile(r"#ifndef (\w+)\s*\n#define \1 ([0-9.eE+-]+)f?\s*\n#endif")
    return {name: float(value) for name, value in pat.findall(text)}


@pytest.mark.parametrize("file", ["common.h", "ssao.cl", "gtao_estimator.h", "hbao_estimator.h",
                                  "vbao_estimator.h"])
def test_kernel_fallbacks_equal_constants(file):
    found = _fallbacks((kernels_dir() / file).read_text())
    shared = {k: v for k, v in found.items() if k in constants.SHARED}
    assert shared, f"{file} names no shared constant"
    for name, value in shared.items():
        assert np.float32(value) == np.float32(constants.SHARED[name]), name


def test_twins_use_the_constants():
    assert ref_common.CLAO_EPS is constants.CLAO_EPS
    assert ref_ssao.GS_EPS is constants.SSAO_GS_EPS


def test_kernel_defines_reach_the_build(device):
    """The stages pass the constants as -D: a kernel sees the value from constants.py."""
    src = ("__kernel void k(__global float* out) { out[0] = CLAO_EPS * 1e20f; "
           "out[1] = SSAO_GS_EPS; out[2] = 1.0f; }")
    cl = device.cl
    opts = [f"-D{k}={v!r}{'f' if isinstance(v, float) else ''}"
            for k, v in constants.kernel_defines().items()]
    prog = cl.Program(device.context, src).build(options=opts)
    buf = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, 12)
    prog.k(device.queue, (1,), None, buf)
    out = np.empty(3, np.float32)
    cl.enqueue_copy(device.queue, out, buf)
    np.testing.assert_allclose(out, [1.0, constants.SSAO_GS_EPS, 1.0], rtol=1e-6)


def test_kernel_defines_subset():
    assert constants.kernel_defines("CLAO_EPS") == {"CLAO_EPS": constants.CLAO_EPS}


@pytest.mark.parametrize("file,define", [("ssao.cl", "SSAO_PIXELS_PER_ITEM"),
                                         ("blinn_phong.cl", "BP_PIXELS_PER_ITEM"),
                                         ("gtao.cl", "SLICE_PIXELS_PER_ITEM"),
                                         ("vbao.cl", "SLICE_PIXELS_PER_ITEM"),
                                         ("hbao.cl", "SLICE_PIXELS_PER_ITEM")])
def test_pixels_per_item_choices_build_and_others_fail(device, file, define):
    """The kernels build for exactly the choices of the schedule's PIXELS_PER_ITEM_CHOICES
    (clao/core/schedule.py) and #error on any other value."""
    from clao.core.schedule import PIXELS_PER_ITEM_CHOICES
    from clao.errors import KernelBuildError
    name = file.removesuffix(".cl")
    for n in PIXELS_PER_ITEM_CHOICES:
        device.kernel(file, name, {define: n, **constants.kernel_defines()})
    with pytest.raises(KernelBuildError):
        device.kernel(file, name, {define: 4, **constants.kernel_defines()})


@pytest.mark.parametrize("file,define", [("ssao.cl", "SSAO_PIXELS_PER_ITEM"),
                                         ("blinn_phong.cl", "BP_PIXELS_PER_ITEM"),
                                         ("projection.h", "SLICE_PIXELS_PER_ITEM")])
def test_pixels_per_item_fallback_is_the_cpu_schedule(file, define):
    from clao.core.schedule import SIMD_PIXELS_PER_ITEM
    found = _fallbacks((kernels_dir() / file).read_text())
    assert found[define] == SIMD_PIXELS_PER_ITEM
