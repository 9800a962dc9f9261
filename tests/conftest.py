"""Shared fixtures. `device` yields each OpenCL device named in $CLAO_TEST_DEVICES
(comma-separated specs; default: every device present), so kernel tests run on every CPU
runtime in CI and on a GPU where there is one. A device whose compiler cannot build (its
probe failed, `clao devices` says why) is skipped with that reason."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from clao.device import all_devices, device_verdict, select_device

SHARED_SCENES = Path(os.environ.get("CLAO_SHARED_SCENES") or
                     Path(__file__).resolve().parents[1].parent / "shared" / "scenes")


def _device_specs():
    env = os.environ.get("CLAO_TEST_DEVICES")
    if env:
        return [s.strip() for s in env.split(",") if s.strip()]
    return [f"{pi}:{di}" for pi, di, _, _ in all_devices()]


def _unusable_reason(spec: str) -> str | None:
    """Why the device `P:D` cannot be used, or None (other specs are resolved as given)."""
    for pi, di, platform, dev in all_devices():
        if spec == f"{pi}:{di}":
            v = device_verdict(platform, dev)
            return None if v.usable else f"{dev.name.strip()} on {platform.name.strip()}: " \
                                         f"{v.reason} (fix: {v.fix})"
    return None


@pytest.fixture(params=_device_specs() or ["none"], scope="session")
def device(request):
    if request.param == "none":
        pytest.skip("no OpenCL device present")
    reason = _unusable_reason(request.param)
    if reason:
        pytest.skip(f"device {request.param} cannot build kernels: {reason}")
    return select_device(request.param)


@pytest.fixture
def shared_scenes():
    if not SHARED_SCENES.is_dir():
        pytest.skip(f"real test meshes not present ({SHARED_SCENES} is absent)")
    return SHARED_SCENES


def synthetic_gbuffer(width=48, height=32, fov_y=60.0, seed=0):
    """A G-buffer with plane, sphere and background, made analytically in float64.

    A floor plane y = -1 seen from slightly above and a unit sphere resting on it, plus
    background at the top rows: contact creases, silhouettes and depth discontinuities.
    Returns dict(position, normal, albedo, depth, mask) as float32 and the View.
    """
    from clao.stages import View

    view = View(width, height, fov_y, 0.05, 1000.0)
    t = np.tan(np.radians(fov_y) / 2)
    a = width / height
    j, i = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d = np.stack([(2 * j / width - 1) * a * t, (1 - 2 * i / height) * t, -np.ones_like(j)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    # camera at origin looking down -z, pitched: floor y = -1.5, sphere centre (0,-0.7,-4) r=0.8
    tmin = np.full((height, width), np.inf)
    nrm = np.zeros((height, width, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        tf = np.where(d[..., 1] < -1e-6, -1.5 / d[..., 1], np.inf)
    tf = np.where(tf < 30.0, tf, np.inf)        # a floor that ends: background beyond it
    hit = tf < tmin
    tmin = np.where(hit, tf, tmin)
    nrm[hit] = [0, 1, 0]
    c = np.array([0.0, -0.7, -4.0])
    r = 0.8
    b = (d * c).sum(-1)
    disc = b * b - (c @ c - r * r)
    ts = np.where(disc > 0, b - np.sqrt(np.maximum(disc, 0)), np.inf)
    hit = (ts > 0) & (ts < tmin)
    tmin = np.where(hit, ts, tmin)
    p_s = d * np.where(np.isfinite(ts), ts, 0.0)[..., None]
    nrm[hit] = ((p_s - c) / r)[hit]
    mask = np.isfinite(tmin)
    pos = np.where(mask[..., None], d * np.where(mask, tmin, 0)[..., None], 0.0)
    depth = np.where(mask, -pos[..., 2], np.inf)
    rng = np.random.default_rng(seed)
    albedo = np.where(mask[..., None], rng.uniform(0.2, 0.9, (height, width, 3)), 0.0)
    nrm = np.where(mask[..., None], nrm, 0.0)
    gb = dict(position=pos, normal=nrm, albedo=albedo, depth=depth, mask=mask.astype(float))
    return {k: v.astype(np.float32) for k, v in gb.items()}, view


@pytest.fixture
def gbuffer_small():
    return synthetic_gbuffer()


# Property tests: a small, fixed, derandomised profile in CI; `HYPOTHESIS_PROFILE=long`
# for a longer search on demand.
try:
    from hypothesis import HealthCheck, settings

    settings.register_profile("ci", max_examples=25, deadline=None, derandomize=True,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.register_profile("long", max_examples=1000, deadline=None,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
except ImportError:  # pragma: no cover - hypothesis is in the test extra
    pass
