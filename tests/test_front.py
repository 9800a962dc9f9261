"""The one reading of a sweep (clao.evidence.front), its intervals (intervals) and the metric
table (metrics): worked on hand-made rows, no device."""
from __future__ import annotations

import math
import random

import numpy as np
import pytest

from clao.errors import UserError
from clao.evidence import front
from clao.evidence.intervals import (MAX_RUNS, MIN_RUNS, is_wide, median_interval,
                                     paired_difference_interval, timed_runs)
from clao.evidence.metrics import METRIC_TABLE, get_metric

MAE = get_metric("mae")


def row(tech, setting, ms, lo=None, hi=None, *, scene="s", camera=0, device="dev",
        size="32x18", **errors):
    """A sweep row with only what the front reads."""
    params = {f"{tech}.{k}": v for k, v in setting.items()}
    lo = ms if lo is None else lo
    hi = ms if hi is None else hi
    return {"id": f"{tech}{sorted(params.items())}{scene}{camera}", "device": device,
            "size": size, "technique": tech, "params": params, "scene": scene,
            "scene_file": scene, "camera": camera, "time_ms": ms, "time_ms_lo": lo,
            "time_ms_hi": hi, "time_noisy": bool((hi - lo) / ms > 0.1),
            "mask_pixels": 100, **errors}


# ---- the metric table ---------------------------------------------------------------------
def test_metric_table_names_direction_and_label():
    assert list(METRIC_TABLE) == ["mae", "rmse", "psnr", "ssim", "flip"]
    assert get_metric(None).name == "mae" and get_metric("PSNR").higher_is_better
    assert not get_metric("flip").higher_is_better and get_metric("ssim").label == "SSIM"
    psnr = get_metric("psnr")
    assert psnr.better(30.0, 20.0) and not MAE.better(0.3, 0.2)
    # PSNR of a row identical to the reference is stored as null: it is infinite
    assert psnr.value({"psnr": None, "rmse": 0.0, "mask_pixels": 5}) == math.inf
    assert MAE.value({"mae": "inf"}) == math.inf and MAE.value({}) is None


def test_unknown_metric_is_a_user_error():
    with pytest.raises(UserError) as exc:
        get_metric("rsme")
    assert "rmse" in str(exc.value) and "mae, rmse, psnr, ssim, flip" in str(exc.value)


# ---- intervals ----------------------------------------------------------------------------
def test_median_interval_is_reproducible_and_holds_the_median():
    x = np.random.default_rng(4).normal(10, 1, 20)
    med, lo, hi = median_interval(x, seed=7)
    assert lo <= med <= hi and median_interval(x, seed=7) == (med, lo, hi)
    assert median_interval([3.0] * 6, seed=1) == (3.0, 3.0, 3.0)
    # more runs of the same spread: a narrower interval
    y = np.random.default_rng(4).normal(10, 1, 400)
    _, lo2, hi2 = median_interval(y, seed=7)
    assert hi2 - lo2 < hi - lo


def test_timed_runs_stop_when_sure_and_flag_noise():
    calls = []

    def steady():
        calls.append(1)
        return 2.0 + 1e-4 * len(calls), {"ao": 2.0}
    t = timed_runs(steady, seed=1, runs=1)
    assert t["runs"] == MIN_RUNS == len(calls) and not t["time_noisy"]     # at least 5 runs
    assert t["time_ms_lo"] <= t["time_ms"] <= t["time_ms_hi"] and t["stage_ms"] == {"ao": 2.0}
    rng = random.Random(3)
    noisy = timed_runs(lambda: (rng.lognormvariate(0, 1.0), {}), seed=1)
    assert noisy["runs"] == MAX_RUNS and noisy["time_noisy"]
    assert is_wide(noisy["time_ms"], noisy["time_ms_lo"], noisy["time_ms_hi"])
    # a wide start that settles: more runs than the minimum, fewer than the cap, not noisy
    seq = iter([1.0, 3.0, 1.0, 3.0, 2.0] + [2.0] * 100)
    settled = timed_runs(lambda: (next(seq), {}), seed=1)
    assert MIN_RUNS < settled["runs"] < MAX_RUNS and not settled["time_noisy"]


def test_paired_difference_separates_what_view_spread_hides():
    # B is worse than A on every view by 0.01, while the views differ by 0.3
    a = [0.1, 0.4, 0.2]
    b = [x + 0.01 for x in a]
    lo, hi = paired_difference_interval(a, b, seed=2)
    assert hi < 0
    lo, hi = paired_difference_interval([0.1, 0.2], [0.15, 0.15], seed=2)
    assert lo <= 0 <= hi                                  # better on one, worse on the other


# ---- the front and ties -------------------------------------------------------------------
def test_front_drops_what_is_clearly_beaten_and_keeps_ties():
    rows = [row("ssao", {"samples": 4}, 1.0, 0.95, 1.05, mae=0.10),
            row("ssao", {"samples": 8}, 2.0, 1.9, 2.1, mae=0.05),
            row("sao", {"samples": 4}, 2.5, 2.4, 2.6, mae=0.08),      # beaten by ssao 8
            # beaten by ssao 8 on the point values, but its time interval and its error
            # overlap it: tied, so it stays on the front beside it
            row("gtao", {"quality": "low"}, 2.1, 1.5, 3.0, mae=0.05)]
    a = front.analyse(rows, "mae")
    (panel,) = a.panels
    keys = [e.key for e in panel.front]
    assert keys == ["ssao · samples=4", "ssao · samples=8", "gtao · quality=low"]
    assert [e.number for e in panel.front] == [1, 2, 3]
    gt = panel.front[2]
    assert not gt.strict and gt.tied_with == ["ssao · samples=8"]
    assert panel.front[1].tied_with == ["gtao · quality=low"]
    assert "sao · samples=4" not in keys


def test_higher_is_better_turns_the_front_round():
    rows = [row("ssao", {"samples": 4}, 1.0, psnr=20.0, mae=0.1),
            row("ssao", {"samples": 8}, 2.0, psnr=25.0, mae=0.2),
            row("ssao", {"samples": 16}, 3.0, psnr=22.0, mae=0.05)]
    by_psnr = [e.setting for e in front.analyse(rows, "psnr").panels[0].front]
    by_mae = [e.setting for e in front.analyse(rows, "mae").panels[0].front]
    assert by_psnr == ["samples=4", "samples=8"]
    assert by_mae == ["samples=4", "samples=16"]


def test_views_give_an_error_interval_and_paired_ties():
    rows = []
    for cam, base in enumerate((0.1, 0.3)):             # a hard view and an easy one
        rows += [row("ssao", {"samples": 4}, 1.0, 0.9, 1.1, camera=cam, mae=base + 0.02),
                 row("sao", {"samples": 4}, 1.05, 0.95, 1.15, camera=cam, mae=base),
                 row("hbao", {"quality": "low"}, 1.02, 0.9, 1.1, camera=cam,
                     mae=base + (0.01 if cam else -0.01))]
    (panel,) = front.analyse(rows, "mae").panels
    e = {x.technique: x for x in panel.entries}
    assert e["ssao"].value == pytest.approx(0.22) and e["ssao"].value_lo < e["ssao"].value_hi
    # sao is better than ssao on both views: not tied, although their spreads overlap
    assert not front.tied(e["sao"], e["ssao"])
    # hbao is better on one view and worse on the other: tied with sao
    assert front.tied(e["sao"], e["hbao"])


def test_budget_picks_ties_and_what_fits_nothing():
    rows = [row("ssao", {"samples": 4}, 1.5, 1.45, 1.55, mae=0.10),
            row("ssao", {"samples": 8}, 3.0, 2.9, 3.1, mae=0.06),
            row("sao", {"samples": 8}, 3.8, 3.0, 4.6, mae=0.04),    # straddles a 4 ms budget
            row("gtao", {"quality": "low"}, 7.0, 6.9, 7.1, mae=0.02)]
    a = front.analyse(rows, "mae", budgets=[1, 2, 4, 8])
    (panel,) = a.panels
    none = panel.pick_at(1, "all")
    assert none.best is None and none.fastest.key == "ssao · samples=4"
    assert panel.pick_at(2, "all").best.key == "ssao · samples=4"
    four = panel.pick_at(4, "all")
    # sao fits by its median but not surely; ssao 8 surely does: a repeat may pick either
    assert four.is_tie and [e.key for e in four.contenders] == ["sao · samples=8",
                                                                 "ssao · samples=8"]
    assert panel.pick_at(8, "all").best.key == "gtao · quality=low"
    assert panel.pick_at(8, "ssao").best.key == "ssao · samples=8"
    assert panel.pick_at(1, "gtao").best is None
    assert a.median_budget() == 4            # the middle of the budgets something meets


def test_default_and_given_budgets():
    assert front.default_budgets([{"time_ms": 12.0}, {"time_ms": 0.3}]) == [1, 2, 4, 8, 16]
    assert front.default_budgets([{"time_ms": 0.2}]) == [1.0]
    assert front.parse_budgets("8.3, 2,2ms") == [2.0, 8.3]
    for bad in ("", "x", "-1", "4,inf", "0"):
        with pytest.raises(UserError, match="--budgets"):
            front.parse_budgets(bad)


def test_setting_labels_name_the_node_where_names_clash():
    assert front.setting_label({"params": {"ssao.samples": 8}}) == "samples=8"
    assert front.setting_label({"params": {"ssao.radius": 1, "blur_x.radius": 2}}) == \
        "blur_x.radius=2, ssao.radius=1"
    assert front.setting_label({"params": {}}) == "defaults"


# ---- axes ---------------------------------------------------------------------------------
def test_outliers_do_not_crush_the_error_axis():
    vals = [0.030, 0.032, 0.035, 0.036, 0.04, 0.041, 0.9, 1.2]      # two far outliers
    axis = front.value_axis([(v, v, v) for v in vals], MAE)
    assert axis.clipped_high is not None and 0.041 <= axis.clipped_high < 0.9
    y, off = axis.place(1.2)
    assert off == "high" and 0.041 < y < axis.hi and axis.place(0.035) == (0.035, "")
    # the ordinary points fill most of the axis, not its bottom eighth
    frac = lambda v: ((math.log10(v) - math.log10(axis.lo)) /                 # noqa: E731
                      (math.log10(axis.hi) - math.log10(axis.lo))) if axis.log else \
        (v - axis.lo) / (axis.hi - axis.lo)
    assert frac(0.041) - frac(0.030) > 0.3


def test_log_axis_ticks_read_as_plain_numbers():
    axis = front.value_axis([(v, v, v) for v in (0.002, 0.01, 0.05, 0.3)], MAE)
    assert axis.log
    assert all("×" not in t and "e" not in t for t in axis.labels), axis.labels
    assert "0.01" in axis.labels and "0.1" in axis.labels
    assert front.log_ticks(7.5, 42) == [10.0, 20.0, 30.0]
    assert front.log_ticks(0.5, 30) == [0.5, 1.0, 2.0, 5.0, 10.0, 20.0]
    assert front.tick_label(2.0) == "2" and front.tick_label(0.005) == "0.005"
    t = front.time_axis([(0.9, 1.0, 1.1), (30, 35, 40)])
    assert t.log and t.labels[:3] == ["1", "2", "5"]
