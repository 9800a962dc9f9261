"""`pixels_per_item: auto` measured on the device for the filters written in float8 lanes
(clao/core/schedule_probe.py, clao/stages/lane_probe.py): the faster form is chosen by the margin rule, the verdict is
cached per device and stage, the report says why, and a forced value is never probed."""
from __future__ import annotations

import json

import numpy as np
import pytest

from clao.core import schedule_probe
from clao.core.runner import run_stage_class
from clao.core.schedule import choose_schedule
from clao.stages.hbao_blur import HBAOBlur, HBAOBlurParams
from clao.stages.sao import SAOBlur
from clao.stages.upsample import Upsample
from clao.stages.xegtao_denoise import XeGTAODenoise

PROBED = [XeGTAODenoise, HBAOBlur, SAOBlur, Upsample]


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path))
    monkeypatch.setattr(schedule_probe, "_MEMO", {})
    return tmp_path / "schedule_probes.json"


def is_simd(device) -> bool:
    return int(device.cl_device.native_vector_width_float) >= 4


@pytest.mark.parametrize("cls", PROBED, ids=lambda c: c.name)
def test_probe_inputs_run_in_both_forms(device, cls):
    """Every probe's inputs are a valid run of its stage, and both forms agree on them."""
    inputs, param_sets = cls.pixels_per_item_probe()
    for params in param_sets:
        outs = [run_stage_class(cls, inputs, None, device, pixels_per_item=n, **params)
                for n in (1, 8)]
        key = next(iter(cls.outputs))
        np.testing.assert_allclose(outs[0][key], outs[1][key], atol=1e-6)


@pytest.mark.parametrize("timed,want", [((10.0, 9.0), 1), ((10.0, 9.7), 8), ((3.0, 30.0), 8)])
def test_margin_rule_and_cache(device, fresh_cache, monkeypatch, timed, want):
    if not is_simd(device):
        pytest.skip("the probe runs on devices with SIMD lanes only")
    calls = []
    monkeypatch.setattr(HBAOBlur, "time_pixels_per_item", classmethod(
        lambda cls, dev, lanes, runs: calls.append(cls.name) or timed))
    sch = choose_schedule(HBAOBlur, HBAOBlurParams(), device)
    assert sch.pixels_per_item == want and len(calls) == 1
    assert "measured on this device" in sch.why["pixels_per_item"]
    data = json.loads(fresh_cache.read_text())
    (entry,) = [v for k, v in data.items() if k.endswith("filter.hbao_blur-ppi1")]
    assert entry["pixels_per_item"] == want
    # the next run in this process and a fresh process (the file) reuse the verdict
    assert choose_schedule(HBAOBlur, HBAOBlurParams(), device).pixels_per_item == want
    monkeypatch.setattr(schedule_probe, "_MEMO", {})
    assert choose_schedule(HBAOBlur, HBAOBlurParams(), device).pixels_per_item == want
    assert len(calls) == 1


def test_forced_and_deviceless_never_probe(device, fresh_cache, monkeypatch):
    def boom(*a):
        raise AssertionError("probed")
    monkeypatch.setattr(HBAOBlur, "time_pixels_per_item", classmethod(boom))
    for n in (1, 8):
        sch = choose_schedule(HBAOBlur, HBAOBlurParams(), device, {"pixels_per_item": n})
        assert sch.pixels_per_item == n and sch.why["pixels_per_item"] == "forced"
    assert choose_schedule(HBAOBlur, HBAOBlurParams(), None).pixels_per_item == 8
    assert not fresh_cache.exists()


def test_measured_choice_is_real(device, fresh_cache):
    """Unmocked: the probe times both forms on this device and records the two medians."""
    if not is_simd(device):
        pytest.skip("the probe runs on devices with SIMD lanes only")
    n, why = schedule_probe.measured_pixels_per_item(XeGTAODenoise, device, 8)
    assert n in (1, 8)
    lanes_ms, one_ms = (float(part.split(" ms")[0].split()[-1])
                        for part in why.split(": ", 1)[1].split(", "))
    assert lanes_ms > 0 and one_ms > 0
    assert (n == 1) == (one_ms < (1 - schedule_probe.PROBE_MARGIN) * lanes_ms)
