"""The speed measures (vector lanes, launches without a bounds test, GPU maths) keep
results unchanged, and the benchmark's yardsticks compute the same thing as the kernels
they measure.

- The bilateral kernel compiles in two launch forms (the schedule's `padded`): the exact
  image without a bounds test, and a padded grid with one. Both are forced here on every
  device and must agree bit for bit. SSAO and Blinn-Phong shade 1 or 8 pixels of a row
  per work-item (the schedule picks per device, `clao.core.schedule`); both are forced
  here, and widths that are and are not multiples of 8 cover full and partial blocks.
- The GPU maths (-DCLAO_NO_CPU_MATH=1: rsqrt, log2, exp2, convert_int) run on PoCL too,
  with both strategies; 1 pixel per item is what a GPU runs.
- The naive kernels of `bench/naive/` (the yardsticks of `bench/bench_seed.py`) agree with
  the tuned kernels.
"""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import synthetic_gbuffer
from seeds import get_seed, seed_note

from clao.core.schedule import LOCAL_2D, PIXELS_PER_ITEM_CHOICES, Schedule, global_2d
from clao.reference.blinn_phong import blinn_phong_reference
from clao.reference.ssao import ssao_reference
from clao.stages.bilateral import bilateral, gaussian_weights
from clao.stages.blinn_phong import DEFAULT_LIGHT, blinn_phong, pack_lights
from clao.stages import run_stage
from clao.stages.ssao import SSAOParams, sample_arrays, ssao

NAIVE = Path(__file__).resolve().parents[1] / "bench" / "naive"


def test_image_grid():
    grid = Schedule().grid
    assert grid(48, 32) == ((48, 32), False)
    assert grid(37, 23) == (global_2d(37, 23), True)
    assert grid(1280, 720) == ((1280, 720), False)
    assert grid(1366, 768) == (global_2d(1366, 768), True)
    assert Schedule(padded="always").grid(48, 32) == ((48, 32), True)


def _all_stages(device, gb, view, **schedule):
    ao = ssao(gb["position"], gb["normal"], gb["depth"], view, device=device, seed=3)
    inputs = {k: gb[k] for k in ("position", "normal", "depth")}
    ao_plane = run_stage("ao.ssao", inputs, view, device, node="ssao",
                         params=SSAOParams(depth_test="plane", seed=3))["ao"]
    blurred = bilateral(ao, gb["depth"], axis="y", device=device, **schedule)
    color = blinn_phong(gb["position"], gb["normal"], gb["albedo"], gb["mask"], blurred,
                        device=device)
    return ao, ao_plane, blurred, color


def test_padded_and_exact_grids_agree(device, monkeypatch):
    gb, view = synthetic_gbuffer(48, 32)                # LOCAL_2D tiles it: exact grid
    assert Schedule().grid(48, 32)[1] is False
    exact = _all_stages(device, gb, view)
    forced = _all_stages(device, gb, view, padded="always")
    for a, b in zip(exact, forced):
        np.testing.assert_array_equal(a, b)


def test_padded_grid_matches_reference(device):
    gb, view = synthetic_gbuffer(37, 23)                # not a multiple of 16x8: padded
    kernel, noise = sample_arrays(32, 4, 3)
    ao = ssao(gb["position"], gb["normal"], gb["depth"], view, device=device, seed=3)
    ref = ssao_reference(gb["position"], gb["normal"], gb["depth"], view, kernel, noise,
                         0.5, 0.025)
    diff = np.abs(ao - ref)
    assert (diff > 1e-4).mean() < 0.01 and diff.max() <= 2.0 / 32 + 1e-6


@pytest.fixture(params=PIXELS_PER_ITEM_CHOICES, ids=lambda n: f"ppi{n}")
def ppi(request):
    return request.param


@pytest.mark.parametrize("samples,width", [(1, 37), (7, 48), (33, 41), (32, 1)])
def test_ssao_sizes_and_sample_counts(device, ppi, samples, width):
    """Partial 8-pixel blocks at the right edge (widths 37, 41, 1) and odd sample counts."""
    gb, view = synthetic_gbuffer(width, 23)
    kernel, noise = sample_arrays(samples, 4, 11)
    ao = ssao(gb["position"], gb["normal"], gb["depth"], view, device=device,
              samples=samples, seed=11, bias=0.0, pixels_per_item=ppi)
    ref = ssao_reference(gb["position"], gb["normal"], gb["depth"], view, kernel, noise,
                         0.5, 0.0)
    diff = np.abs(ao - ref)
    assert (diff > 1e-4).mean() < 0.02 and diff.max() <= 2.0 / samples + 1e-6


def test_ssao_launch_grid():
    def grid(w, h, ppi=8):
        return Schedule(pixels_per_item=ppi).grid(w, h)[0]
    assert grid(48, 32) == (16, 32)          # 6 items, padded to 16
    assert grid(1280, 720) == (160, 720)
    assert grid(37, 23) == (16, 24)
    assert grid(1280, 720, 1) == (1280, 720)
    assert grid(37, 23, 1) == (48, 24)


@pytest.mark.parametrize("n_lights,width", [(0, 37), (1, 41), (1, 48), (3, 1), (2, 9)])
def test_blinn_phong_blocks_and_light_counts(device, ppi, n_lights, width):
    gb, _ = synthetic_gbuffer(width, 23)
    rng = np.random.default_rng(n_lights)
    ao = rng.random(gb["depth"].shape).astype(np.float32)
    lights = [DEFAULT_LIGHT] * n_lights
    table = pack_lights(lights)
    out = blinn_phong(gb["position"], gb["normal"], gb["albedo"], gb["mask"], ao,
                      lights=lights, device=device, pixels_per_item=ppi)
    ref = blinn_phong_reference(gb["position"], gb["normal"], gb["albedo"], gb["mask"], ao,
                                table)
    np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-6)


# ---- the naive yardsticks of bench/bench_seed.py ------------------------------------------

def _naive(device, name):
    return device.cl.Program(device.context, (NAIVE / f"{name}.cl").read_text()).build()


def _run(device, kern, shape, args, out_shape):
    cl = device.cl
    height, width = shape
    out = cl.Buffer(device.context, cl.mem_flags.READ_WRITE,
                    int(np.prod(out_shape)) * 4)
    buf = [out if a is None else a for a in args]
    kern(device.queue, global_2d(width, height), LOCAL_2D, *buf).wait()
    res = np.empty(out_shape, np.float32)
    cl.enqueue_copy(device.queue, res, out)
    return res


def _buf(device, a):
    cl = device.cl
    return cl.Buffer(device.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(a, np.float32))


def test_naive_ssao_agrees(device):
    gb, view = synthetic_gbuffer(37, 23)
    h, w = gb["depth"].shape
    kernel, noise = sample_arrays(16, 4, 5)
    _, _, at, t, _, _ = view.kernel_args()     # the naive kernel is symmetric-only
    assert view.symmetric
    args = [_buf(device, gb["position"]), _buf(device, gb["normal"]),
            _buf(device, gb["depth"]), _buf(device, kernel), _buf(device, noise), None,
            np.int32(w), np.int32(h), at, t, np.float32(0.5), np.float32(0.025),
            np.int32(16), np.int32(4)]
    naive = _run(device, _naive(device, "ssao").ssao_naive, (h, w), args, (h, w))
    fast = ssao(gb["position"], gb["normal"], gb["depth"], view, device=device, samples=16,
                seed=5, depth_test="nearest")          # the naive kernel is the seed's
    diff = np.abs(naive - fast)
    assert (diff > 1e-4).mean() < 0.01 and diff.max() <= 2.0 / 16 + 1e-6


@pytest.mark.parametrize("axis", ["x", "y"])
def test_naive_bilateral_agrees(device, axis):
    gb, _ = synthetic_gbuffer(37, 23)
    h, w = gb["depth"].shape
    src = np.random.default_rng(2).random((h, w)).astype(np.float32)
    args = [_buf(device, src), _buf(device, gb["depth"]),
            _buf(device, gaussian_weights(4, 2.0)), None, np.int32(w), np.int32(h),
            np.float32(0.05), np.int32(4), np.int32(axis == "x")]
    naive = _run(device, _naive(device, "bilateral").bilateral_naive, (h, w), args, (h, w))
    fast = bilateral(src, gb["depth"], axis=axis, device=device)
    np.testing.assert_allclose(naive, fast, rtol=1e-5, atol=1e-6)


def test_naive_blinn_phong_agrees(device):
    gb, _ = synthetic_gbuffer(37, 23)
    h, w = gb["depth"].shape
    ao = np.random.default_rng(4).random((h, w)).astype(np.float32)
    table = pack_lights([DEFAULT_LIGHT])
    args = [_buf(device, gb["position"]), _buf(device, gb["normal"]),
            _buf(device, gb["albedo"]), _buf(device, gb["mask"]), _buf(device, ao),
            _buf(device, table), None, np.int32(w), np.int32(h), np.int32(1),
            np.float32(0.3), np.float32(16.0), np.float32(2.0), np.int32(0),
            np.float32(0), np.float32(0), np.float32(0), np.int32(len(table))]
    naive = _run(device, _naive(device, "blinn_phong").blinn_phong_naive, (h, w), args,
                 (h, w, 3))
    fast = blinn_phong(gb["position"], gb["normal"], gb["albedo"], gb["mask"], ao,
                       lights=[DEFAULT_LIGHT], device=device)
    np.testing.assert_allclose(naive, fast, rtol=1e-4, atol=1e-5)


def test_work_group_checked(device):
    """Every launch checks its work-group against CL_KERNEL_WORK_GROUP_SIZE first: a size
    the compiled kernel cannot run is a bug (exit 1), not a failed launch."""
    from clao.errors import InternalError
    kern = device.kernel("bilateral.cl", "bilateral_x", {"RADIUS": 2})
    device.check_work_group(kern, (16, 8))
    limit = int(kern.get_work_group_info(device.cl.kernel_work_group_info.WORK_GROUP_SIZE,
                                         device.cl_device))
    with pytest.raises(InternalError, match="work-items"):
        device.check_work_group(kern, (limit + 1, 1))
    assert InternalError.exit_code == 1


@pytest.fixture
def gpu_math(monkeypatch):
    """Compile the seed kernels' non-x86 path (rsqrt, log2, exp2, convert_int8: what NVIDIA's
    compiler gets) on whatever device runs the tests."""
    from clao import constants
    plain = constants.kernel_defines

    def with_gpu_math(*names):
        return {**plain(*names), "CLAO_NO_CPU_MATH": 1}
    monkeypatch.setattr(constants, "kernel_defines", with_gpu_math)


@pytest.mark.parametrize("depth_test", ["nearest", "plane"])
def test_gpu_math_path_ssao(device, gpu_math, ppi, depth_test):
    gb, view = synthetic_gbuffer(45, 23)
    kernel, noise = sample_arrays(16, 4, 8)
    inputs = {k: gb[k] for k in ("position", "normal", "depth")}
    ao = run_stage("ao.ssao", inputs, view, device, node="ssao",
                   params=SSAOParams(samples=16, seed=8, depth_test=depth_test),
                   pixels_per_item=ppi)["ao"]
    ref = ssao_reference(gb["position"], gb["normal"], gb["depth"], view, kernel, noise,
                         0.5, 0.025, depth_test=depth_test)
    diff = np.abs(ao - ref)
    assert (diff > 1e-4).mean() < 0.02 and diff.max() <= 2.0 / 16 + 1e-6


@pytest.mark.parametrize("n_lights", [0, 1, 3])
def test_gpu_math_path_blinn_phong(device, gpu_math, ppi, n_lights):
    gb, _ = synthetic_gbuffer(45, 23)
    ao = np.random.default_rng(6).random(gb["depth"].shape).astype(np.float32)
    points = [SimpleNamespace(type="point", position=[0.5 * k, 1.0, -1.0],
                              color=[1.0, 0.5, 0.2], intensity=2.0, falloff="inverse_square")
              for k in range(2)]
    lights = [DEFAULT_LIGHT, *points][:n_lights]
    out = blinn_phong(gb["position"], gb["normal"], gb["albedo"], gb["mask"], ao,
                      lights=lights, device=device, pixels_per_item=ppi)
    ref = blinn_phong_reference(gb["position"], gb["normal"], gb["albedo"], gb["mask"], ao,
                                pack_lights(lights))
    np.testing.assert_allclose(out, ref, rtol=1e-4, atol=1e-5)


def test_bench_seed_times_strategies_side_by_side(tmp_path):
    """bench/bench_seed.py prints each stage's pixels-per-item choice and, with
    --pixels-per-item 8,1, both strategies' stage times in one table; a bad value is a
    usage error (exit 2)."""
    import json
    import os
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    script = root / "bench" / "bench_seed.py"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(root), *filter(None, [os.environ.get("PYTHONPATH")])]))
    out = tmp_path / "b.json"
    run = subprocess.run([sys.executable, str(script), "--devices", "cpu", "--size", "24x16",
                          "--runs", "1", "--no-naive", "--no-reference",
                          "--pixels-per-item", "8,1", "--json", str(out)],
                         capture_output=True, text=True, timeout=600, env=env)
    assert run.returncode == 0, run.stderr
    assert "side by side, pixels per item (8, 1)" in run.stdout
    assert "ssao 1 px/item (forced" in run.stdout and "shade 8 px/item (forced" in run.stdout
    dev = json.loads(out.read_text())["devices"][0]
    for st in ("8", "1"):
        assert dev["pixels_per_item"][st]["schedule"]["ssao"]["pixels_per_item"] == int(st)
        assert dev["pixels_per_item"][st]["kernel_ms"]["shade"] > 0
    bad = subprocess.run([sys.executable, str(script), "--pixels-per-item", "4"],
                         capture_output=True, text=True, timeout=600, env=env)
    assert bad.returncode == 2 and "--pixels-per-item" in bad.stderr


def _stages_including(header: str) -> list[str]:
    """The built-in AO stages whose kernel file (named in their module) includes `header`:
    found from the source, not listed."""
    import re

    from clao.resources import kernels_dir
    from clao.stages.index import builtin_index
    found = []
    for name, where in sorted(builtin_index().items()):
        kernels = re.findall(r"[\"']([A-Za-z0-9_]+\.cl)[\"']", Path(where.file).read_text())
        if name.startswith("ao.") and any(
                (kernels_dir() / k).is_file() and f'#include "{header}"' in
                (kernels_dir() / k).read_text() for k in kernels):
            found.append(name)
    return found


@pytest.mark.parametrize("stage", _stages_including("projection.h"))
def test_gpu_math_path_slice_methods(device, monkeypatch, stage):
    """The slice kernels (those that include projection.h) take CLAO_SQRT / CLAO_RSQRT from
    common.h alone, so -DCLAO_NO_CPU_MATH=1 gives them the GPU's sqrt and rsqrt builtins
    too: they build so and agree with the CPU path to float32 rounding of 1/sqrt (on CPU
    runtimes, where rsqrt is 1/sqrt, exactly)."""
    from clao.device import Device
    from helpers import random_gbuffer
    gb, view = random_gbuffer(seed=6)
    inputs = {k: gb[k] for k in ("position", "normal", "depth")}
    cpu = run_stage(stage, inputs, view, device, quality="low", seed=1)["ao"]
    plain = Device.kernel
    monkeypatch.setattr(Device, "kernel", lambda self, file, name, defines=None: plain(
        self, file, name, {**(defines or {}), "CLAO_NO_CPU_MATH": 1}))
    gpu = run_stage(stage, inputs, view, device, quality="low", seed=1)["ao"]
    assert np.isfinite(gpu).all()
    np.testing.assert_allclose(gpu, cpu, atol=1e-4)


@pytest.mark.parametrize("stage", ["ao.ssao", *_stages_including("projection.h")])
def test_gpu_device_path(device, monkeypatch, stage):
    """What a GPU build gets beyond the GPU maths: -DCLAO_DEVICE_GPU=1 (clao/device.py adds
    it for devices of type GPU) turns on native_recip (common.h's CLAO_RCP / CLAO_DIV) and
    drops the tap chains (lanes.h's VSEQ). Run here on PoCL, whose native_recip is exact,
    so that CI builds and checks that path against the CPU build: equal but for rounding
    (a tap within rounding of a pixel edge flips). Intel's CPU runtime's native_recip is a
    14-bit estimate, which is why CPUs never get the define: skipped there."""
    from clao.device import Device
    from helpers import random_gbuffer
    if "Portable Computing Language" not in device.info()["platform"]:
        pytest.skip("native_recip is exact on PoCL only among the CPU runtimes")
    seed = get_seed()
    gb, view = random_gbuffer(seed=seed)
    inputs = {k: gb[k] for k in ("position", "normal", "depth")}
    kw = {"quality": "low"} if stage != "ao.ssao" else {"samples": 16}
    cpu = run_stage(stage, inputs, view, device, seed=1, pixels_per_item=1, **kw)["ao"]
    plain = Device.kernel
    monkeypatch.setattr(Device, "kernel", lambda self, file, name, defines=None: plain(
        self, file, name, {**(defines or {}), "CLAO_NO_CPU_MATH": 1, "CLAO_DEVICE_GPU": 1}))
    gpu = run_stage(stage, inputs, view, device, seed=1, pixels_per_item=1, **kw)["ao"]
    assert np.isfinite(gpu).all()
    diff = np.abs(gpu.astype(np.float64) - cpu)
    assert (diff > 1e-4).mean() < 0.01, f"{(diff > 1e-4).sum()} pixels {seed_note(seed)}"
