"""Where the error comes from: sweep rows carry the error against the screen-space
reference (`ao.ssrt` converged on the same G-buffer) and that reference's own error
against the ray-traced truth; `render --reference` prints and writes them; the report
shows both per technique. And the ray-traced references of GTAO's falloff definition
(`falloff: true`) against an analytic case and across the two ray tracers."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import clao
from clao.cli import main
from clao.evidence.metrics import compare
from clao.evidence.reference import ReferenceCache, definition_label
from clao.graph.spec import graph_from_text
from clao.reference.gtao import falloff_coefficients

FAST = ["--size", "32x18", "--reference-samples", "16", "--runs", "1", "--workers", "0",
        "--no-progress"]


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_sweep_rows_split_the_error(tmp_path, capsys):
    out = tmp_path / "sw"
    rc = main(["sweep", "demo", "--graph", "gtao", "--grid", "gtao.quality=low,high", *FAST,
               "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    rows = json.loads((out / "sweep.json").read_text())["rows"]
    assert len(rows) == 2
    ref = ReferenceCache().get(rows[0]["reference_key"])
    assert ref.screen is not None and ref.screen.shape == (18, 32)
    assert ref.meta["screen"]["rays"] == 256 and ref.meta["screen"]["layers"] == 1
    res = {q: clao.render("demo", "gtao", size=(32, 18), outputs=["ao"],
                          overrides={"gtao.quality": q}).outputs["ao"] for q in ("low", "high")}
    own = compare(ref.screen, ref.ao, ref.mask)
    for r in rows:
        for m in ("mae", "rmse", "psnr", "ssim", "flip", "bias"):
            assert f"screen_ref_{m}" in r and f"{m}_vs_screen_ref" in r
        vs = compare(res[r["params"]["gtao.quality"]], ref.screen, ref.mask)
        assert r["mae_vs_screen_ref"] == pytest.approx(vs["mae"], rel=1e-9)
        assert r["screen_ref_mae"] == pytest.approx(own["mae"], rel=1e-9)
        assert r["reference_definition"] == definition_label(None) == "hard cut at the radius"
    assert main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "Where the error comes from" in page and "need not add up" in page


def test_render_reference_writes_error_sources(tmp_path, capsys):
    out = tmp_path / "r"
    rc = main(["render", "demo", "--graph", "ssao", "--size", "32x18", "--reference", "16",
               "--out", str(out), "--device", "cpu"])
    text = capsys.readouterr().out
    assert rc == 0 and "against the screen-space reference" in text
    doc = json.loads((out / "error_sources.json").read_text())
    assert set(doc) >= {"vs_reference", "vs_screen_ref", "screen_ref_vs_reference"}
    assert 0 <= doc["vs_screen_ref"]["mae"] < 1 and 0 <= doc["screen_ref_vs_reference"]["mae"] < 1


def test_falloff_definition_in_sweep(tmp_path, capsys):
    """GTAO with its falloff on is compared with the falloff reference, and the row says so."""
    out = tmp_path / "sw"
    rc = main(["sweep", "demo", "--graph", "gtao", "--grid", "gtao.falloff=true,false", *FAST,
               "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    rows = {r["params"]["gtao.falloff"]: r
            for r in json.loads((out / "sweep.json").read_text())["rows"]}
    assert rows[True]["reference_definition"] == "GTAO falloff over 0.615 of the radius"
    assert rows[False]["reference_definition"] == "hard cut at the radius"
    assert rows[True]["reference_key"] != rows[False]["reference_key"]
    on = ReferenceCache().get(rows[True]["reference_key"])
    off = ReferenceCache().get(rows[False]["reference_key"])
    m = on.mask > 0.5
    assert on.ao[m].mean() > off.ao[m].mean()       # the falloff only ever lightens


CEILING = """
camera: {position: [0, 0.15, 0], look_at: [0, 0.0, -0.6], fov_y: 50}
image: {width: 24, height: 16}
objects:
  - {primitive: plane, size: [200, 200]}
  - {primitive: plane, size: [200, 200], transform: {rotate: [180, 0, 0], translate: [0, 0.3, 0]}}
"""
FALLOFF_GRAPH = """
nodes:
  gbuffer: {stage: gbuffer.embree}
  gpu: {stage: ao.rtao, inputs: {position: gbuffer.position, normal: gbuffer.normal,
                                 depth: gbuffer.depth},
        params: {samples: 1024, max_distance: 0.5, falloff: %s, seed: 2}}
  host: {stage: ao.rtao_embree, inputs: {position: gbuffer.position, normal: gbuffer.normal,
                                         depth: gbuffer.depth},
         params: {samples: 1024, max_distance: 0.5, falloff: %s, seed: 2}}
outputs: {gpu: gpu.ao, host: host.ao, mask: gbuffer.mask}
"""


def _analytic(h, radius, falloff):
    """A = ∫ (1 - w(h/μ)) 2μ dμ over μ = cos θ, for a floor under a ceiling at height h:
    the cosine-weighted rays hit at t = h/μ; no hit counted beyond the radius."""
    mul, add = falloff_coefficients(radius, falloff)
    mu = (np.arange(200000) + 0.5) / 200000
    t = h / mu
    w = np.clip(t * mul + add, 0, 1) if falloff else np.ones_like(t)
    w = np.where(t <= radius, w, 0.0)
    return float(np.mean((1 - w) * 2 * mu))


@pytest.mark.parametrize("falloff", [False, True])
def test_falloff_matches_the_analytic_case(device, falloff):
    """Floor under a ceiling 0.3 above: the hard cut gives (h/R)^2 = 0.36; the falloff
    its integral. Both ray tracers, within 4 standard errors of 1024 rays (and of each
    other to float rounding: the same points)."""
    scene = clao.scene.scene_from_dict(__import__("yaml").safe_load(CEILING))
    f = "true" if falloff else "false"
    res = clao.render(scene, graph_from_text(FALLOFF_GRAPH % (f, f), "f.yaml"),
                      device=device, outputs=["gpu", "host", "mask"]).outputs
    floor = np.zeros(res["mask"].shape, bool)
    floor[-4:] = True                               # the bottom rows see the floor
    assert (res["mask"][floor] > 0.5).all()
    want = _analytic(0.3, 0.5, falloff)
    if not falloff:
        assert want == pytest.approx(0.36, abs=1e-4)
    for k in ("gpu", "host"):
        got = float(res[k][floor].mean())
        assert abs(got - want) < 4 * math.sqrt(want * (1 - want) / 1024), (k, got, want)
    assert np.abs(res["gpu"] - res["host"]).max() < 1e-4


def test_falloff_needs_a_finite_range():
    from clao.stages.rtao import RTAOParams
    with pytest.raises(ValueError, match="finite max_distance"):
        RTAOParams(falloff=True)
    assert RTAOParams(falloff=True, max_distance=1.0).falloff_coefficients() == \
        pytest.approx(falloff_coefficients(1.0, True))
