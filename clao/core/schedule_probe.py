"""Pixels per work-item measured on the device, for stages whose better form depends on the
CPU model and not only on what the device reports.

A stage written in float8 lanes (kernels/lanes.h) can also run one pixel a work-item. On
a CPU the lanes make every read eight scalar loads and need no help from the compiler; the
one-pixel form is as fast only where the runtime vectorises across work-items itself and
its neighbour reads become vector loads. Which wins is the compiler's cost model for the
CPU at hand, which no device query tells: the same PoCL 3.0 (LLVM 14) declines the
one-pixel stencils on AMD's znver3 target (XeGTAO's denoiser 12-25x slower than its lanes
on a Zen 4) and takes them 16 wide on an Intel Emerald Rapids, where the lanes are
1.3-1.9x slower (bench/RESULTS.md, "Filters in float8 lanes on two CPU models").

So a stage may declare `time_pixels_per_item(device, lanes, runs)`, the median ms of its
two forms on a small run (clao/stages/lane_probe.py: a warm-up of each, then `runs`
interleaved runs, kernel profiling events). On a device with SIMD lanes,
`pixels_per_item: auto` then times them once and keeps the one-pixel form only where it
is faster by more than PROBE_MARGIN; the verdict is
cached per device, driver and CPU in `$CLAO_CACHE/schedule_probes.json` (as the device
probe's), so the cost (~1 s a stage, once) is paid on a device's first use. Both forms
compute the same values (each such stage's tests compare them), so the choice moves only
time, never an output.
"""
from __future__ import annotations

import json

PROBE_RUNS = 5
#: the one-pixel form must beat the lanes by this fraction to be chosen (within it, noise)
PROBE_MARGIN = 0.05
PROBE_VERSION = 1
_MEMO: dict[str, tuple[int, str]] = {}


def _cache_file():
    from ..resources import user_cache_dir
    return user_cache_dir() / "schedule_probes.json"


def _key(stage_cls, device) -> str:
    from ..runtimes import device_key
    d = device.cl_device
    return f"{device_key(d.platform, d)}-{stage_cls.name}-ppi{PROBE_VERSION}"


def measured_pixels_per_item(stage_cls, device, lanes: int) -> tuple[int, str]:
    """(pixels per work-item, why) for `stage_cls` on `device`: `lanes` unless the one-pixel
    form measured faster by more than PROBE_MARGIN; timed once, then cached."""
    key = _key(stage_cls, device)
    if key in _MEMO:
        return _MEMO[key]
    path = _cache_file()
    try:
        cached = json.loads(path.read_text()).get(key)
    except (OSError, ValueError, AttributeError):
        cached = None
    if isinstance(cached, dict) and cached.get("pixels_per_item") in (1, lanes):
        verdict = (int(cached["pixels_per_item"]), str(cached.get("why", "measured")))
        _MEMO[key] = verdict
        return verdict
    t_lanes, t_one = stage_cls.time_pixels_per_item(device, lanes, PROBE_RUNS)
    n = 1 if t_one < (1.0 - PROBE_MARGIN) * t_lanes else lanes
    why = (f"measured on this device: {lanes} lanes {t_lanes:.3f} ms, 1 pixel {t_one:.3f} ms "
           f"(median of {PROBE_RUNS})")
    _MEMO[key] = (n, why)
    from ..files import store_json_entry      # a read-only cache: once per process instead
    store_json_entry(path, key, {"pixels_per_item": n, "why": why, "device": device.describe()})
    return n, why

