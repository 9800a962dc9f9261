"""The timing behind `pixels_per_item: auto` for the filters written in float8 lanes
(clao/core/schedule_probe.py says why it is measured): fixed random images at PROBE_SIZE,
a stage's two forms run alternately through `run_stage_class`, kernel profiling events.

A stage opts in with

    pixels_per_item_probe = classmethod(...)   # (inputs, [parameter sets]) of a probe run
    time_pixels_per_item = classmethod(time_forms)
"""
from __future__ import annotations

import statistics

import numpy as np

from ..core.runner import run_stage_class

PROBE_SIZE = (640, 360)


def probe_images(width: int = PROBE_SIZE[0], height: int = PROBE_SIZE[1]) -> dict:
    """Fixed random images for a probe (seed 5): `src` AO in [0, 1), `depth` in [1, 4] with
    5 % background, camera-facing unit `normal`s, and every other pixel of each as the
    half-resolution `*_low` ones."""
    rng = np.random.default_rng(5)
    depth = rng.uniform(1.0, 4.0, (height, width)).astype(np.float32)
    depth[rng.random((height, width)) < 0.05] = np.inf
    normal = rng.normal(size=(height, width, 3))
    normal[..., 2] = np.abs(normal[..., 2]) + 1.0
    normal = (normal / np.linalg.norm(normal, axis=-1, keepdims=True)).astype(np.float32)
    src = rng.random((height, width)).astype(np.float32)
    return {"src": src, "depth": depth, "normal": normal,
            "src_low": np.ascontiguousarray(src[::2, ::2]),
            "depth_low": np.ascontiguousarray(depth[::2, ::2]),
            "normal_low": np.ascontiguousarray(normal[::2, ::2])}


def axis_blur_probe(stage_cls) -> tuple[dict, list[dict]]:
    """The probe run of a separable blur of AO guided by depth: both axes."""
    im = probe_images()
    return {"src": im["src"], "depth": im["depth"]}, [{"axis": "x"}, {"axis": "y"}]


def time_forms(stage_cls, device, lanes: int, runs: int) -> tuple[float, float]:
    """(median ms of the `lanes` form, of the one-pixel form) of `stage_cls`'s probe run,
    summed over its parameter sets: a warm-up of each form (the builds), then `runs` runs
    of each, interleaved so that load from other processes falls on both alike."""
    inputs, param_sets = stage_cls.pixels_per_item_probe()
    forms = (lanes, 1)
    for n in forms:
        for params in param_sets:
            run_stage_class(stage_cls, inputs, None, device, pixels_per_item=n, **params)
    times = {n: [] for n in forms}
    for _ in range(runs):
        for n in forms:
            times[n].append(sum(run_stage_class(stage_cls, inputs, None, device,
                                                pixels_per_item=n, **params)["_device_ms"]
                                for params in param_sets))
    return statistics.median(times[lanes]), statistics.median(times[1])
