"""Every packaged graph's outputs still match the golden files (tests/golden/), made on PoCL
from the commit before the structure redesign by `tests/golden/make_golden.py`; graphs listed
under golden.json's `regenerated` were remade later, at the commit named there, after a
deliberate change of their outputs (GTAO and VBAO normalised by the slices' unoccluded
measure, SSAO's gradient depth test).

Within 1e-5 absolute everywhere when this host is the one that made them (same CPU and PoCL
version: the same compiled code). On another CPU model PoCL compiles for another target
(vector width, FMA contraction), so float results move by ulps and a rare discrete choice
(a range check, a ray's hit) may flip: there ≥ 99.5 % of pixels within 1e-5 and a mean
absolute difference ≤ 1e-4 are asked."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import clao
from clao.device import all_devices, device_verdict
from clao.runtimes import cpu_identity

GOLDEN = Path(__file__).resolve().parent / "golden"
META = json.loads((GOLDEN / "golden.json").read_text())


def _pocl():
    for pi, di, platform, dev in all_devices():
        name = platform.name.lower()
        if "portable" in name or "pocl" in name:
            verdict = device_verdict(platform, dev)
            if not verdict.usable:
                pytest.skip(f"PoCL cannot build kernels here: {verdict.reason}")
            return f"{pi}:{di}", platform.version
    pytest.skip("no PoCL device present")


@pytest.mark.parametrize("graph", sorted(META["graphs"]))
def test_packaged_graph_matches_golden(graph):
    spec, _ = _pocl()
    result = clao.render(META["scene"], graph=graph, device=spec, size=tuple(META["size"]),
                         seed=META["seed"])
    golden = np.load(GOLDEN / f"{graph}.npz")
    assert sorted(result.outputs) == sorted(golden.files), graph
    same_host = (cpu_identity() == META["cpu"]
                 and result.report["device"]["driver"] == META["device"]["driver"])
    for name in golden.files:
        want, got = golden[name], np.asarray(result.outputs[name], np.float32)
        assert got.shape == want.shape, f"{graph}.{name}"
        finite = np.isfinite(want)
        assert np.array_equal(finite, np.isfinite(got)), f"{graph}.{name}: inf/nan moved"
        diff = np.abs(got[finite].astype(np.float64) - want[finite])
        worst = float(diff.max()) if diff.size else 0.0
        if same_host:
            assert worst <= 1e-5, f"{graph}.{name}: max |diff| {worst:.3g} > 1e-5"
        else:
            within = float(np.mean(diff <= 1e-5))
            assert within >= 0.995 and float(diff.mean()) <= 1e-4, (
                f"{graph}.{name}: {within:.2%} within 1e-5, mean |diff| {diff.mean():.3g} "
                f"(golden made on {META['cpu']}, this is {cpu_identity()})")
