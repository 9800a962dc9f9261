"""`ao.crease` against its float64 twin, on an open plane, and in a crease.

Runs wherever clao and this package are installed: `python -m pytest tests` here, or
through clao's own tests/test_plugin.py, which installs the package into a fresh venv."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

import clao
from clao.graph.spec import load_graph
from clao.scene import scene_from_dict
from clao.stages import View, get_stage, run_stage, stage_owner
from clao_ao_example import GRAPH, gaussian_weights
from clao_ao_example.crease import CREASE_REL_EPS
from clao_ao_example.reference import crease_reference


@pytest.fixture(scope="module")
def device():
    from clao.device import get_device
    return get_device(os.environ.get("CLAO_DEVICE") or "cpu")


def _twin(depth, radius=0.5, strength=1.0, half=4, sigma=2.0):
    return crease_reference(depth, gaussian_weights(half, sigma).astype(np.float64),
                            radius, strength, CREASE_REL_EPS)


def _kernel(depth, device, **params):
    view = View(depth.shape[1], depth.shape[0], 60.0)
    return run_stage("ao.crease", {"depth": depth}, view, device, **params)["ao"]


def test_found_through_its_entry_point():
    assert get_stage("ao.crease").kernel_package == "clao_ao_example"
    assert stage_owner("ao.crease").startswith("plugin 'crease'")   # its entry point
    assert load_graph(str(GRAPH)).nodes["crease"].stage == "ao.crease"


@pytest.mark.parametrize("half,sigma,radius,strength", [(4, 2.0, 0.5, 1.0), (1, 0.7, 0.1, 3.0),
                                                        (7, 4.0, 2.0, 0.5)])
def test_kernel_matches_twin_on_random_depth(device, half, sigma, radius, strength):
    rng = np.random.default_rng(half)
    depth = (2.0 + rng.uniform(0.0, 1.5 * radius, (23, 37))).astype(np.float32)
    depth[rng.uniform(size=depth.shape) < 0.15] = np.inf
    depth[3, 4] = np.nan
    got = _kernel(depth, device, half_window=half, sigma=sigma, radius=radius,
                  strength=strength)
    ref = _twin(depth, radius, strength, half, sigma)
    assert np.isfinite(got).all() and got.min() >= 0 and got.max() <= 1
    assert np.abs(got - ref).max() < 1e-4
    assert (got[~(depth < np.inf)] == 1).all()
    assert (got < 0.99).mean() > 0.2                  # random depth is full of creases


def _scene(width=64, height=40):
    return scene_from_dict({
        "camera": {"position": [2.0, 1.6, 2.6], "look_at": [0, 0.3, 0], "fov_y": 50},
        "image": {"width": width, "height": height},
        "objects": [{"primitive": "plane", "size": [30, 30]},
                    {"primitive": "box", "extents": [1, 1, 1],
                     "transform": {"translate": [0, 0.5, 0]}}]})


def test_graph_renders_and_matches_twin_on_a_real_gbuffer(device):
    out = clao.render(_scene(), load_graph(str(GRAPH)), device=device,
                      outputs=["ao", "gbuffer.depth", "gbuffer.mask"]).outputs
    ao, depth = out["ao"], out["gbuffer.depth"]
    assert np.abs(ao - _twin(depth)).max() < 1e-4
    assert (ao[out["gbuffer.mask"] == 0] == 1).all()
    # the floor along the box's base is a crease; the box's own faces are not
    assert ao.min() < 0.9


def test_open_plane_is_exactly_one(device):
    """A tilted open plane's depth is convex in screen space (1 / linear), so its
    neighbourhood is never nearer on average: nothing is darkened, at any tilt."""
    h, w = 40, 64
    t = math.tan(math.radians(30.0))
    rows, cols = np.mgrid[0:h, 0:w]
    ry = (1 - 2 * (rows + 0.5) / h) * t
    for tilt in (5.0, 30.0, 80.0):                # degrees between view axis and plane
        a = math.radians(tilt)
        # plane through (0, 0, -3) with normal (0, cos a, sin a); ray (rx, ry, -1)
        denom = ry * math.cos(a) - math.sin(a)
        depth = np.where(denom < 0, (-3 * math.sin(a)) / denom, np.inf).astype(np.float32)
        got = _kernel(depth, device)
        assert (got == 1).all(), tilt
        assert (_twin(depth) == 1).all(), tilt
