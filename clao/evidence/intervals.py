"""How sure a number is: 95 % bootstrap intervals, and timing that runs until it is sure.

A device time is the median of repeated runs; its interval is the 2.5th and 97.5th
percentiles of the median over bootstrap resamples of those runs. Resampling uses a seed
derived from what is measured (a row's id), so the same runs always give the same
interval. `timed_runs` runs at least `MIN_RUNS` times and, while the interval is wider than
`WIDE` of the median, more, up to `MAX_RUNS`; a measurement still wide then is noisy, and
says so rather than pretend.
"""
from __future__ import annotations

import hashlib
from typing import Callable

import numpy as np

CONFIDENCE = 0.95
RESAMPLES = 2000
MIN_RUNS = 5              # fewer runs give no interval worth the name
MAX_RUNS = 30
WIDE = 0.10               # an interval wider than this share of its median is noisy
STEP = 5                  # runs added at a time while the interval is wide


def seed_of(text: str) -> int:
    """A resampling seed from a stable name (a row's id, a bench row's key)."""
    return int(hashlib.sha256(str(text).encode()).hexdigest()[:12], 16)


def _bootstrap(values, statistic, seed: int) -> tuple[float, float]:
    x = np.asarray(values, np.float64)
    if len(x) < 2 or np.all(x == x[0]):
        v = float(statistic(x[None, :], axis=1)[0]) if len(x) else float("nan")
        return v, v
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(x), size=(RESAMPLES, len(x)))
    stats = statistic(x[idx], axis=1)
    tail = (1 - CONFIDENCE) / 2 * 100
    lo, hi = np.percentile(stats, [tail, 100 - tail])
    return float(lo), float(hi)


def median_interval(values, seed: int) -> tuple[float, float, float]:
    """(median, lo, hi): the median of `values` and a 95 % bootstrap interval of it."""
    x = np.asarray(values, np.float64)
    lo, hi = _bootstrap(x, np.median, seed)
    return float(np.median(x)), lo, hi


def mean_interval(values, seed: int) -> tuple[float, float, float]:
    """(mean, lo, hi): the mean of `values` and a 95 % bootstrap interval of it (one value:
    a point)."""
    x = np.asarray(values, np.float64)
    lo, hi = _bootstrap(x, np.mean, seed)
    return float(np.mean(x)), lo, hi


def is_wide(median: float, lo: float, hi: float, wide: float = WIDE) -> bool:
    """Whether the interval is wider than `wide` of its median."""
    if not np.isfinite(median) or median <= 0:
        return bool(hi > lo)
    return bool((hi - lo) / median > wide)


def timed_runs(measure: Callable[[], tuple[float, dict]], seed: int, runs: int = MIN_RUNS,
               max_runs: int = MAX_RUNS) -> dict:
    """Call `measure()` (→ (total ms, {node: ms})) `max(runs, MIN_RUNS)` times, then in steps
    of `STEP` while the median's interval is wide, up to `max(max_runs, runs)` times.
    Returns {"time_ms", "time_ms_lo", "time_ms_hi", "time_noisy", "runs", "times_ms",
    "stage_ms"} (stage_ms: each node's median)."""
    first = max(int(runs), MIN_RUNS)
    cap = max(int(max_runs), first)
    totals, per_node = [], {}

    def take(n):
        for _ in range(n):
            total, nodes = measure()
            totals.append(float(total))
            for k, v in nodes.items():
                per_node.setdefault(k, []).append(float(v))

    take(first)
    med, lo, hi = median_interval(totals, seed)
    while is_wide(med, lo, hi) and len(totals) < cap:
        take(min(STEP, cap - len(totals)))
        med, lo, hi = median_interval(totals, seed)
    return timing_fields(totals, per_node, seed)


def timing_fields(totals, per_node: dict, seed: int) -> dict:
    """A row's timing columns from its runs' totals and per-node times."""
    med, lo, hi = median_interval(totals, seed)
    return {"time_ms": med, "time_ms_lo": lo, "time_ms_hi": hi,
            "time_noisy": is_wide(med, lo, hi), "runs": len(totals),
            "times_ms": [float(t) for t in totals],
            "stage_ms": {k: float(np.median(v)) for k, v in per_node.items()}}


def paired_difference_interval(a, b, seed: int) -> tuple[float, float]:
    """95 % bootstrap interval of mean(a − b) over paired values (views): resampling the
    views together keeps what every setting shares (a hard view is hard for all)."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    return _bootstrap(d, np.mean, seed)
