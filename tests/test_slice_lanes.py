"""The slice methods' two forms agree: GTAO, VBAO and HBAO shading 8 pixels of a row per
work-item in float8 lanes (pixels_per_item = 8, the CPUs' default) and one pixel per
work-item (pixels_per_item = 1, SIMT GPUs), written once in kernels/slice_kernel.h and its
headers on lanes.h's vfloat / vint.

Both forms evaluate the same float32 expressions per pixel in the same order, so on one
device they should agree to rounding (the compiler may contract or reorder differently in
the two forms; on PoCL and Intel's runtime here they agreed exactly in every case); the
bound is 1e-5 on AO and on the bent normal's components, on fresh random
G-buffers (tests/helpers.py's blocky depths and random camera-facing normals, seeds fixed
and printed) whose widths are not multiples of 8 (37 and 45: the last work-item of a row has
lanes past the edge, which work on the edge pixel and must not be stored) and a 5-pixel-wide
one (a single, partial work-item a row), for every technique and its main option
combinations: the unrolled and the runtime loops, the far-step depth MIP (given, and built by
the node itself, whose MIP kernels run one texel a work-item under the slice stage's
schedule), the thin-occluder
distance, GTAO's second layer, bent normal, multi-bounce, normalise off and the clamp at 1
off, the hard cut, HBAO's angle bias off. Each case also checks that its AO is occluded
somewhere (so a form that wrote nothing, or 1 everywhere, would fail)."""
from __future__ import annotations

import numpy as np
import pytest
from helpers import random_gbuffer
from seeds import get_seed, seed_note

from clao.core.schedule import choose_schedule
from clao.reference.depth_mip import depth_mip_xegtao_reference
from clao.stages.gtao import GTAO, GTAOParams, gtao
from clao.stages.hbao import HBAO, HBAOParams, hbao
from clao.stages.vbao import VBAO, VBAOParams, vbao

TOL = 1e-5
SIZES = ((37, 23), (45, 17), (5, 9))

CASES = {
    "gtao": [
        {}, {"quality": "low"}, {"quality": "ultra"}, {"loops": "runtime"},
        {"falloff": False}, {"normalize": False, "clamp_above": False},
        {"bent_normal": True}, {"multibounce": True, "albedo": True},
        {"mip_offset": 1.0, "mip": True}, {"mip_offset": 1.0}, {"thin_occluder": 0.5},
        {"depth2": True}, {"depth2": True, "mip_offset": 1.0, "mip": True,
                           "thin_occluder": 0.5, "bent_normal": True, "loops": "runtime"},
    ],
    "vbao": [
        {}, {"quality": "ultra"}, {"loops": "runtime"}, {"normalize": False},
        {"thickness": 0.05}, {"mip_offset": 1.0, "mip": True}, {"mip_offset": 1.0},
        {"thin_occluder": 0.5},
        {"mip_offset": 1.0, "mip": True, "thin_occluder": 0.5, "loops": "runtime"},
    ],
    "hbao": [
        {}, {"quality": "ultra"}, {"loops": "runtime"}, {"falloff": False},
        {"angle_bias": 0.0}, {"mip_offset": 1.0, "mip": True}, {"mip_offset": 1.0},
        {"thin_occluder": 0.5},
        {"mip_offset": 1.0, "mip": True, "thin_occluder": 0.5, "loops": "runtime"},
    ],
}
FUNCS = {"gtao": gtao, "vbao": vbao, "hbao": hbao}


def _inputs(kw: dict, gb: dict, seed: int) -> dict:
    """The call's keyword arguments: the case's parameters with its extra inputs made."""
    kw = dict(kw)
    if kw.pop("albedo", False):
        rng = np.random.default_rng(seed + 1)
        kw["albedo"] = rng.uniform(0.0, 1.0, gb["position"].shape).astype(np.float32)
    if kw.pop("mip", False):
        kw["mip"] = [m.astype(np.float32) for m in depth_mip_xegtao_reference(gb["depth"], 5)]
    if kw.pop("depth2", False):
        rng = np.random.default_rng(seed + 2)
        d2 = gb["depth"] + rng.uniform(0.05, 0.5, gb["depth"].shape)
        d2[rng.random(d2.shape) < 0.3] = np.inf             # nothing behind, in places
        kw["depth2"] = d2.astype(np.float32)
    return kw


def _outputs(result) -> tuple:
    return result if isinstance(result, tuple) else (result,)


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("technique,case", [(t, c) for t, cases in CASES.items()
                                            for c in cases],
                         ids=lambda v: v if isinstance(v, str) else
                         ",".join(f"{k}={val}" for k, val in v.items()) or "default")
def test_lanes_match_one_pixel(device, technique, case, size):
    seed = get_seed() + size[0]
    gb, view = random_gbuffer(width=size[0], height=size[1], seed=seed)
    kw = _inputs(case, gb, seed)
    args = (gb["position"], gb["normal"], gb["depth"], view)
    one = _outputs(FUNCS[technique](*args, device=device, pixels_per_item=1, **kw))
    eight = _outputs(FUNCS[technique](*args, device=device, pixels_per_item=8, **kw))
    note = f"{technique} {case} {size[0]}x{size[1]} {seed_note(seed)}"
    for a, b in zip(one, eight):
        assert a.shape == b.shape and np.isfinite(b).all(), note
        diff = float(np.abs(a.astype(np.float64) - b).max())
        assert diff <= TOL, f"8 lanes against 1 pixel: max |diff| {diff:.3g} > {TOL}; {note}"
    fg = np.isfinite(gb["depth"])
    assert (eight[0][~fg] == 1.0).all(), note                 # background exactly 1
    assert (eight[0][fg] < 0.99).any(), f"nothing occluded: the check is vacuous; {note}"


class _Device:
    """A device with the properties the schedule reads (clao.core.schedule)."""
    def __init__(self, width, preferred=None):
        props = {"native_vector_width_float": width, "max_work_group_size": 1024,
                 "max_work_item_sizes": [1024, 1024, 64]}
        if preferred is not None:
            props["preferred_vector_width_float"] = preferred
        self.cl_device = type("D", (), props)()


@pytest.mark.parametrize("cls,params,implicit", [(GTAO, GTAOParams(), 8),
                                                 (VBAO, VBAOParams(), 1),
                                                 (HBAO, HBAOParams(), 8)],
                         ids=["gtao", "vbao", "hbao"])
def test_schedule_picks_lanes_on_simd_devices(cls, params, implicit):
    """8 on SIMD devices (PoCL: preferred width = native), 1 on SIMT GPUs; on a SIMD device
    whose compiler vectorises across work-items (preferred float width 1: Intel's CPU
    runtime) the stage's own choice (VBAO 1, measured); forcing wins everywhere."""
    assert "pixels_per_item" in cls.schedule_knobs
    assert choose_schedule(cls, params, _Device(16)).pixels_per_item == 8
    assert choose_schedule(cls, params, _Device(16, 16)).pixels_per_item == 8
    assert choose_schedule(cls, params, _Device(1, 1)).pixels_per_item == 1
    sched = choose_schedule(cls, params, _Device(16, 1))
    assert sched.pixels_per_item == implicit
    assert ("preferred float vector width 1" in sched.why["pixels_per_item"]) == \
        (implicit != 8)
    for dev in (_Device(16), _Device(16, 1), _Device(1, 1)):
        for n in (1, 8):
            assert choose_schedule(cls, params, dev,
                                   {"pixels_per_item": n}).pixels_per_item == n
