"""The schedule knob `taps` of the slice methods: `packed` (kernels/pack_taps.cl packs each
pixel's depth and normal into one float4, read by horizon.h with TAP_PACKED) copies values,
so every slice stage must give exactly what `planar` gives, in both pixel-per-item forms,
with the options that change what a tap reads (depth MIP, thin occluder, second layer).
Random G-buffers with fixed, printed seeds (tests/seeds.py)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from helpers import random_gbuffer
from seeds import get_seed, seed_note

from clao.core.schedule import choose_schedule
from clao.stages import get_stage, run_stage

CASES = [("ao.gtao", {}), ("ao.gtao", {"mip_offset": 3.3}),
         ("ao.gtao", {"thin_occluder": 0.5}), ("ao.vbao", {}), ("ao.hbao", {})]


@pytest.mark.parametrize("stage,extra", CASES, ids=lambda v: str(v))
@pytest.mark.parametrize("ppi", [1, 8])
def test_packed_taps_match_planar(device, stage, extra, ppi):
    seed = get_seed()
    gb, view = random_gbuffer(seed=seed)
    inputs = {k: gb[k] for k in ("position", "normal", "depth")}
    out = {taps: run_stage(stage, inputs, view, device, seed=3, taps=taps,
                           pixels_per_item=ppi, quality="low", **extra)["ao"]
           for taps in ("planar", "packed")}
    assert np.isfinite(out["packed"]).all()
    np.testing.assert_array_equal(out["packed"], out["planar"], err_msg=seed_note(seed))


def test_packed_taps_with_a_second_layer(device):
    seed = get_seed()
    gb, view = random_gbuffer(seed=seed)
    inputs = {k: gb[k] for k in ("position", "normal", "depth")}
    inputs["depth2"] = np.where(np.isfinite(gb["depth"]), gb["depth"] + 0.3,
                                np.inf).astype(np.float32)
    out = {taps: run_stage("ao.gtao", inputs, view, device, seed=3, taps=taps,
                           quality="low")["ao"] for taps in ("planar", "packed")}
    np.testing.assert_array_equal(out["packed"], out["planar"], err_msg=seed_note(seed))


def _device(width):
    return SimpleNamespace(cl_device=SimpleNamespace(native_vector_width_float=width,
                                                     name="x", max_work_group_size=1024,
                                                     max_work_item_sizes=[1024, 1024, 64]))


@pytest.mark.parametrize("stage,simt", [("ao.hbao", "packed"), ("ao.gtao", "planar"),
                                        ("ao.vbao", "planar")])
def test_auto_taps_follow_the_device_and_the_stage(stage, simt):
    """SIMD devices read planar taps; SIMT ones what the stage measured faster
    (`Stage.simt_taps`); a forced value wins and says so."""
    cls = get_stage(stage)
    params = cls.Params()
    assert choose_schedule(cls, params, _device(16)).taps == "planar"
    sched = choose_schedule(cls, params, _device(1))
    assert sched.taps == simt and "measured" in sched.why["taps"]
    forced = choose_schedule(cls, params, _device(1), {"taps": "planar"})
    assert forced.taps == "planar" and forced.why["taps"] == "forced"
    assert choose_schedule(cls, params, _device(1)).report()["taps"] == simt
