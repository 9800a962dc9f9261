"""`ao.ssao`: smoke, numpy reference, invariants and hard cases, on every OpenCL device.

Reference tolerance: the float32 kernel and the float64 reference can disagree about a
sample that lands within rounding of a pixel edge or of the bias threshold; each such flip
moves AO by at most 1/N. So at most 1% of pixels may differ by more than 1e-4, and none by
more than 2/N.

Every kernel test runs for both strategies, 1 and 8 pixels per work-item (fixture `ppi`),
and the GPU maths path (-DCLAO_NO_CPU_MATH=1) with 1 pixel per item is what a GPU runs.
"""
from __future__ import annotations

import zlib

import numpy as np
import pytest
from conftest import synthetic_gbuffer
from helpers import random_gbuffer
from seeds import get_seed, seed_note
from pydantic import ValidationError

import clao
from clao.core.schedule import (PIXELS_PER_ITEM_CHOICES, SIMD_MIN_VECTOR_WIDTH,
                                 choose_schedule)
from clao.stages.ssao import SSAO
from clao.reference.ssao import ssao_reference
from clao.stages import View, get_stage
from clao.stages.ssao import SSAOParams, make_kernel, make_noise, sample_arrays, ssao


@pytest.fixture(params=PIXELS_PER_ITEM_CHOICES, ids=lambda n: f"ppi{n}")
def ppi(request):
    """Pixels per work-item, forced through the stage's `pixels_per_item` parameter."""
    return request.param


def run_ssao(device, ppi, gb, view, **params):
    return ssao(gb["position"], gb["normal"], gb["depth"], view, device=device,
                pixels_per_item=ppi, **params)


def reference(gb, view, samples=32, noise_size=4, seed=0, radius=0.5, bias=0.025):
    kernel, noise = sample_arrays(samples, noise_size, seed)
    return ssao_reference(gb["position"], gb["normal"], gb["depth"], view, kernel, noise,
                          radius, bias)


def assert_close_to_reference(ao, ref, samples, note=""):
    diff = np.abs(ao.astype(np.float64) - ref)
    assert (diff > 1e-4).mean() < 0.01, f"{(diff > 1e-4).sum()} pixels differ > 1e-4 {note}"
    assert diff.max() <= 2.0 / samples + 1e-6, f"max diff {diff.max()} {note}"


class TestSSAOSmoke:
    def test_registered(self):
        cls = get_stage("ao.ssao")
        assert set(cls.inputs) == {"position", "normal", "depth"}
        assert set(cls.outputs) == {"ao"}
        assert cls.outputs["ao"].kind == "scalar"

    def test_shape_range_background(self, device, ppi):
        gb, view = synthetic_gbuffer()
        ao = run_ssao(device, ppi, gb, view, seed=1)
        assert ao.shape == (32, 48) and ao.dtype == np.float32
        assert np.isfinite(ao).all()
        assert ao.min() >= 0.0 and ao.max() <= 1.0
        assert (ao[gb["mask"] == 0] == 1.0).all()
        assert ao[gb["mask"] == 1].min() < 0.95          # the sphere's contact crease

    def test_one_sample(self, device, ppi):
        gb, view = synthetic_gbuffer()
        ao = run_ssao(device, ppi, gb, view, samples=1, seed=2)
        assert np.isfinite(ao).all() and ao.min() >= 0.0 and ao.max() <= 1.0
        assert_close_to_reference(ao, reference(gb, view, samples=1, seed=2), 1)

    @pytest.mark.parametrize("bad", [{"radius": 0.0}, {"radius": -1.0}, {"samples": 0},
                                     {"bias": -0.1}, {"noise_size": 0}, {"colour": 1},
                                     {"radius": float("inf")}])
    def test_params_rejected(self, bad):
        with pytest.raises(ValidationError):
            SSAOParams(**bad)

    def test_defaults(self):
        p = SSAOParams()
        assert (p.samples, p.radius, p.bias, p.noise_size, p.seed) == (32, 0.5, 0.025, 4, None)
        assert "pixels_per_item" not in SSAOParams.model_fields     # a schedule knob now
        from clao.core.schedule import split_schedule
        assert split_schedule(SSAO, {"pixels_per_item": 1, "samples": 8}) == \
            ({"samples": 8}, {"pixels_per_item": 1})
        for bad in (2, 4, 16, "eight", "8", True, 8.0):
            with pytest.raises(ValueError):
                split_schedule(SSAO, {"pixels_per_item": bad})


class TestSSAOReference:
    def test_synthetic(self, device, ppi):
        gb, view = synthetic_gbuffer()
        ao = run_ssao(device, ppi, gb, view, seed=7)
        assert_close_to_reference(ao, reference(gb, view, seed=7), 32)

    def test_random_gbuffer(self, device, ppi):
        seed = get_seed()
        gb, view = random_gbuffer(seed=seed)
        ao = run_ssao(device, ppi, gb, view, seed=11, radius=1.0, bias=0.01, samples=8,
                      noise_size=3)
        ref = reference(gb, view, samples=8, noise_size=3, seed=11, radius=1.0, bias=0.01)
        assert_close_to_reference(ao, ref, 8, note=seed_note(seed))
        assert (ao[gb["mask"] == 0] == 1.0).all()

    def test_derived_seed(self, device, ppi):
        """Without its own seed a node uses crc32("base:node") (RunContext.seed_for)."""
        gb, view = synthetic_gbuffer()
        ao = run_ssao(device, ppi, gb, view)
        seed = zlib.crc32(b"0:ssao") & 0x7FFFFFFF
        assert_close_to_reference(ao, reference(gb, view, seed=seed), 32)


class TestSSAOInvariants:
    def test_deterministic_and_seeded(self, device, ppi):
        gb, view = random_gbuffer(seed=3)
        a = run_ssao(device, ppi, gb, view, seed=5)
        b = run_ssao(device, ppi, gb, view, seed=5)
        c = run_ssao(device, ppi, gb, view, seed=6)
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)

    def test_fronto_parallel_plane_is_unoccluded(self, device, ppi):
        """Samples of a plane facing the camera all lie in front of it: AO exactly 1."""
        gb, view = random_gbuffer(seed=4, background=0.0)
        h, w = gb["depth"].shape
        t = view.tan_half
        j, i = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        ray = np.stack([(2 * j / w - 1) * view.aspect * t, (1 - 2 * i / h) * t,
                        -np.ones_like(j)], -1)
        gb["depth"] = np.full((h, w), 2.0, np.float32)
        gb["position"] = (ray * 2.0).astype(np.float32)
        gb["normal"] = np.broadcast_to(np.float32([0, 0, 1]), (h, w, 3)).copy()
        ao = run_ssao(device, ppi, gb, view, seed=1)
        assert (ao == 1.0).all()

    def test_all_background(self, device, ppi):
        view = View(37, 23, 60.0)
        gb = {"position": np.zeros((23, 37, 3), np.float32),
                  "normal": np.zeros((23, 37, 3), np.float32),
                  "depth": np.full((23, 37), np.inf, np.float32)}
        assert (run_ssao(device, ppi, gb, view, seed=1) == 1.0).all()

    def test_normals_parallel_to_noise(self, device, ppi):
        """Gram-Schmidt degenerates where the normal is parallel to the pixel's noise
        vector; the Frisvad fallback keeps the result finite and as in the reference."""
        gb, view = random_gbuffer(seed=5, background=0.0)
        h, w = gb["depth"].shape
        _, noise = sample_arrays(32, 4, 9)
        r = noise[np.arange(h)[:, None] % 4, np.arange(w)[None, :] % 4].astype(np.float64)
        n = r / np.linalg.norm(r, axis=-1, keepdims=True)
        n[::2] *= -1                                     # both signs of the parallel case
        gb["normal"] = n.astype(np.float32)
        ao = run_ssao(device, ppi, gb, view, seed=9)
        assert np.isfinite(ao).all() and ao.min() >= 0.0 and ao.max() <= 1.0
        assert_close_to_reference(ao, reference(gb, view, seed=9), 32)

    def test_degenerate_normals_finite(self, device, ppi):
        """Zero and non-finite normals at geometry pixels (bad input) stay finite."""
        gb, view = synthetic_gbuffer()
        fg = np.argwhere(gb["mask"] == 1)
        gb["normal"][tuple(fg[::3].T)] = 0.0
        gb["normal"][tuple(fg[1::7].T)] = np.nan
        ao = run_ssao(device, ppi, gb, view, seed=1)
        assert np.isfinite(ao).all() and ao.min() >= 0.0 and ao.max() <= 1.0

    def test_sample_arrays(self):
        k = make_kernel(64, np.random.default_rng(0))
        assert k.shape == (64, 3) and k.dtype == np.float32
        assert (k[:, 2] >= 0).all()
        lengths = np.linalg.norm(k, axis=1)
        assert (lengths <= 1.0 + 1e-6).all() and lengths[0] <= 0.1 + 1e-6
        noise = make_noise(5, np.random.default_rng(0))
        assert noise.shape == (5, 5, 3) and (noise[..., 2] == 0).all()
        assert np.abs(noise).max() <= 1.0
        a, b = sample_arrays(16, 4, 3), sample_arrays(16, 4, 3)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


# ---- the per-device strategy: pixels per work-item ------------------------------------------

@pytest.fixture
def gpu_math(monkeypatch):
    """Compile the non-x86 maths (rsqrt, convert_int: what NVIDIA's compiler gets)."""
    from clao import constants
    plain = constants.kernel_defines

    def with_gpu_math(*names):
        return {**plain(*names), "CLAO_NO_CPU_MATH": 1}
    monkeypatch.setattr(constants, "kernel_defines", with_gpu_math)


class TestPixelsPerItem:
    def test_auto_reads_properties_not_names(self):
        """The choice follows the reported native float vector width, whatever the name
        (the BVH width's threshold too, SIMD_MIN_VECTOR_WIDTH)."""
        from types import SimpleNamespace

        class Dev:
            def __init__(self, width, name):
                self.native_vector_width_float, self.name = width, name
        for width, name, want in [(1, "pthread-Intel(R) Xeon", 1), (16, "NVIDIA H100", 8),
                                  (SIMD_MIN_VECTOR_WIDTH, "x", 8),
                                  (SIMD_MIN_VECTOR_WIDTH - 1, "CPU", 1), (0, "cpu", 1)]:
            sched = choose_schedule(SSAO, SSAOParams(), SimpleNamespace(cl_device=Dev(width, name)))
            assert sched.pixels_per_item == want, (width, name)
            assert f"vector width {width or 1}" in sched.why["pixels_per_item"]

    def test_work_group_shape_follows_the_lanes(self):
        """Scalar (SIMT) devices get LOCAL_2D_SIMT where they can run it, SIMD ones LOCAL_2D;
        a forced shape wins; a device too small for 32x8 keeps 16x8."""
        from types import SimpleNamespace

        from clao.core.schedule import LOCAL_2D, LOCAL_2D_SIMT

        class Dev:
            def __init__(self, width, group, items=(1024, 1024, 64)):
                self.native_vector_width_float, self.name = width, "a device"
                self.max_work_group_size, self.max_work_item_sizes = group, items
        for dev, forced, want in [(Dev(1, 1024), None, LOCAL_2D_SIMT),
                                  (Dev(8, 8192), None, LOCAL_2D),
                                  (Dev(1, 128), None, LOCAL_2D),
                                  (Dev(1, 1024, (16, 1024, 64)), None, LOCAL_2D),
                                  (Dev(1, 1024), {"local": (8, 8)}, (8, 8))]:
            sched = choose_schedule(SSAO, SSAOParams(), SimpleNamespace(cl_device=dev), forced)
            assert tuple(sched.local) == want, (dev.__dict__, forced)
        from clao.stages.rtao import RTAO, RTAOParams
        sched = choose_schedule(RTAO, RTAOParams(), SimpleNamespace(cl_device=Dev(1, 1024)))
        assert tuple(sched.local) == LOCAL_2D          # the tracers were not measured at 32x8

    def test_choice_is_reported(self, device):
        """report.json's stage entries say which schedule ran and why, forced or auto."""
        picked = choose_schedule(SSAO, SSAOParams(), device).pixels_per_item
        for forced in (None, 1, 8):
            over = {} if forced is None else {"ssao.pixels_per_item": forced,
                                              "shade.pixels_per_item": forced}
            res = clao.render("demo", device=device, size=(40, 24), outputs=["image"],
                              overrides=over)
            notes = {s["node"]: s.get("schedule") for s in res.report["stages"]}
            for node in ("ssao", "shade"):
                assert notes[node]["pixels_per_item"] == (forced or picked), (node, forced)
                assert "pixels_per_item" not in next(
                    s["params"] for s in res.report["stages"] if s["node"] == node)
                reason = notes[node]["why"]["pixels_per_item"]
                assert ("forced" in reason) if forced else ("vector width" in reason)

    @pytest.mark.parametrize("depth_test", ["gradient", "nearest", "plane"])
    def test_strategies_agree(self, device, depth_test):
        """Both strategies compute the same AO (bit for bit on x86 CPUs, where the maths
        is exact sqrt and division in both)."""
        gb, view = random_gbuffer(45, 17, seed=8)
        a, b = (run_ssao(device, n, gb, view, seed=4, depth_test=depth_test)
                for n in PIXELS_PER_ITEM_CHOICES)
        assert_close_to_reference(a, b.astype(np.float64), 32)
        if device.type == "CPU":
            np.testing.assert_array_equal(a, b)

    @pytest.mark.parametrize("depth_test", ["gradient", "nearest", "plane"])
    def test_gpu_path_one_pixel_per_item(self, device, gpu_math, depth_test):
        """What a GPU runs: the non-x86 maths with one pixel per work-item, against the
        float64 twin, on a width that is no multiple of the work-group."""
        gb, view = random_gbuffer(45, 23, seed=12)
        ao = run_ssao(device, 1, gb, view, seed=6, samples=16, radius=1.0, bias=0.01,
                      depth_test=depth_test)
        kernel, noise = sample_arrays(16, 4, 6)
        ref = ssao_reference(gb["position"], gb["normal"], gb["depth"], view, kernel, noise,
                             1.0, 0.01, depth_test=depth_test)
        assert_close_to_reference(ao, ref, 16)
        assert (ao[gb["mask"] == 0] == 1.0).all()

    @pytest.mark.parametrize("case", ["grazing_0.01deg", "depth_jump_1000x", "tiny_1e-4",
                                      "size_997x13"])
    def test_hard_cases_gpu_path_one_pixel_per_item(self, device, gpu_math, tmp_path, case):
        """The hard G-buffers (tests/hardcases.py) through the GPU path, 1 pixel per item,
        against the float64 twin with test_hard_cases.py's tolerances (8 pixels per item
        on x86 is what test_hard_cases.py runs on PoCL)."""
        from hardcases import build
        scene, L = build(case, tmp_path)
        gb = {k.split(".")[1]: v for k, v in clao.render(
            scene, device=device, outputs=["gbuffer.position", "gbuffer.normal",
                                           "gbuffer.depth"]).outputs.items()}
        for depth_test in ("gradient", "nearest", "plane"):
            ao = run_ssao(device, 1, gb, scene.view, samples=16, radius=0.5 * L,
                          bias=0.025 * L, seed=7, depth_test=depth_test)
            kernel, noise = sample_arrays(16, 4, 7)
            ref = ssao_reference(gb["position"], gb["normal"], gb["depth"], scene.view,
                                 kernel, noise, 0.5 * L, 0.025 * L, depth_test=depth_test)
            diff = np.abs(ao - ref)
            assert np.mean(diff > 1e-4) < 0.02, (case, depth_test)
            assert diff.max() <= 3.0 / 16 + 1e-6, (case, depth_test)
