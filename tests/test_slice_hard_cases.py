"""The hard-case scene suite (tests/hardcases.py) on the slice methods `ao.hbao`, `ao.gtao`
and `ao.vbao` (raw and through their packaged denoisers): finite, in [0, 1], background
exactly 1 on every case; an open plane's mean within 0.02 of 1 (their horizon quantisation
is not exact at every pixel, so this tolerance replaces SSAO's exact-1 check); scale invariance with every length
parameter scaled."""
from __future__ import annotations

import numpy as np
import pytest
from hardcases import CASES, build

import clao
from clao.graph.spec import graph_from_text

GRAPH = graph_from_text("""\
name: slice_hard_cases
nodes:
  gbuffer: {stage: gbuffer.embree}
  hbao:
    stage: ao.hbao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
  gtao:
    stage: ao.gtao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
  vbao:
    stage: ao.vbao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
  hbao_blur_x: {stage: filter.hbao_blur, inputs: {src: hbao.ao, depth: gbuffer.depth},
                params: {axis: x}}
  hbao_blur_y: {stage: filter.hbao_blur, inputs: {src: hbao_blur_x.out, depth: gbuffer.depth},
                params: {axis: y}}
  gtao_denoise: {stage: filter.xegtao_denoise, inputs: {src: gtao.ao, depth: gbuffer.depth}}
  vbao_denoise: {stage: filter.xegtao_denoise, inputs: {src: vbao.ao, depth: gbuffer.depth}}
outputs: {hbao: hbao.ao, gtao: gtao.ao, vbao: vbao.ao, hbao_blurred: hbao_blur_y.out,
          gtao_denoised: gtao_denoise.out, vbao_denoised: vbao_denoise.out,
          mask: gbuffer.mask}
""", "slice_hard_cases.yaml")
OUTPUTS = ("hbao", "gtao", "vbao", "hbao_blurred", "gtao_denoised", "vbao_denoised")


def render_case(scene, device, L=1.0):
    overrides = {"hbao.radius": 0.5 * L, "gtao.radius": 0.5 * L, "vbao.radius": 0.5 * L,
                 "vbao.thickness": 0.25 * L}
    return clao.render(scene, GRAPH, device=device, overrides=overrides).outputs


@pytest.mark.parametrize("case", sorted(CASES))
def test_case_finite_in_range_background_one(case, tmp_path, device):
    scene, L = build(case, tmp_path)
    out = render_case(scene, device, L)
    bg = out["mask"] == 0
    for name in OUTPUTS:
        ao = out[name]
        assert np.isfinite(ao).all(), f"{case} {name}: non-finite values"
        assert ao.min() >= 0.0 and ao.max() <= 1.0, f"{case} {name}: outside [0, 1]"
        assert (ao[bg] == 1.0).all(), f"{case} {name}: background is not exactly 1"


@pytest.mark.parametrize("case", ["grazing_0.01deg", "grazing_89.99deg"])
def test_open_plane_mean_near_one(case, tmp_path, device):
    scene, L = build(case, tmp_path)
    out = render_case(scene, device, L)
    m = out["mask"] > 0
    assert m.any()
    for name in OUTPUTS:
        assert abs(out[name][m].mean() - 1.0) <= 0.02, f"{case} {name}: {out[name][m].mean()}"


@pytest.mark.parametrize("case", ["tiny_1e-4", "huge_1e4"])
def test_scale_invariance(case, tmp_path, device):
    from hardcases import scaled
    from clao.scene import scene_from_dict
    unit = scaled(1.0)
    unit["image"] = {"width": 40, "height": 24}
    base = render_case(scene_from_dict(unit), device, 1.0)
    scene, L = build(case, tmp_path)
    out = render_case(scene, device, L)
    m = (out["mask"] > 0) & (base["mask"] > 0)
    for name in OUTPUTS:
        diff = np.abs(out[name][m].astype(np.float64) - base[name][m])
        assert np.mean(diff > 0.02) < 0.02 and diff.mean() < 0.005, f"{case} {name}"
