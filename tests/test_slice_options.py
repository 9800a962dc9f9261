"""The slice methods' far-step and thickness options, on every OpenCL device: the depth MIP
for far taps (`mip_offset`, XeGTAO's DepthMIPSamplingOffset, and `filter.depth_mip`'s
`reduce: xegtao`), the thin-occluder distance (`thin_occluder`, XeGTAO's
ThinOccluderCompensation) of GTAO, HBAO and VBAO, and GTAO's second depth layer (`depth2`).

Twin tolerances are the techniques' own (test_gtao, test_hbao, test_vbao): a tap within
rounding of a pixel edge, of the radius cut or (new here) of a MIP level's boundary
(log2 of the offset in float32 against float64) may flip, moving one slice's horizon, so AO
by at most 2/slices; at most 1% of pixels (VBAO 2%) may differ by more than 1e-4. The
XeGTAO MIP is a weighted mean of four floats: 1e-6 relative.

Off, each option is today's kernel (tests/test_golden.py); a `mip_offset` so large that every
tap reads level 0 gives today's result bit for bit.

Against ray-traced truth (`ao.rtao`, cosine, max_distance = radius, 512 rays: se <= 0.022 a
pixel, ~0.001 over the image's mean): on a scene of thin poles and a thin rail above a
floor, GTAO's height-field assumption extrudes every occluder away from the camera; the
second layer (the back faces) must cut GTAO's mean absolute error by at least a fifth, and
the thin-occluder heuristic by at least a tenth (measured: 0.049 -> 0.029 and 0.032).
"""
from __future__ import annotations

import numpy as np
import pytest
from helpers import POLES, random_depth, random_gbuffer
from pydantic import ValidationError
from seeds import get_seed, seed_note

import clao
from clao.graph.spec import graph_from_text
from clao.reference.depth_mip import depth_mip_xegtao_reference
from clao.reference.gtao import gtao_reference
from clao.reference.hbao import hbao_reference
from clao.reference.vbao import vbao_reference
from clao.scene import scene_from_dict
from clao.stages.depth_mip import depth_mip
from clao.stages.gtao import GTAO, GTAOParams, gtao
from clao.stages.hbao import HBAO, HBAOParams, hbao
from clao.stages.vbao import VBAO, VBAOParams, vbao

TECHNIQUES = {
    "gtao": (gtao, GTAO, GTAOParams, gtao_reference, {}, 0.01),
    "hbao": (hbao, HBAO, HBAOParams, hbao_reference, {"angle_bias": 0.1}, 0.01),
    "vbao": (vbao, VBAO, VBAOParams, vbao_reference, {"thickness": 0.25}, 0.02),
}
OPTIONS = [{"thin_occluder": 1.0}, {"mip_offset": 1.0}, {"mip_offset": 0.5, "thin_occluder": 0.5},
           {"mip_offset": 2.0, "mip_levels": 3}]
GTAO_LAYER_OPTIONS = [{"depth2": True}, {"depth2": True, "mip_offset": 1.0, "thin_occluder": 0.5}]
RADIUS = 1.5          # far enough, on these images, for taps on levels 1 to 4



def check_twin(name, gb, view, options, note, radius=RADIUS):
    fn, cls, params_cls, reference, extra, frac = TECHNIQUES[name]
    opts = dict(options)
    kw = {"depth2": gb["depth2"]} if opts.pop("depth2", False) else {}
    count, steps = params_cls(**opts).slice_steps()
    dirs, jitter = cls.noise_tables(count, 11)
    args = (gb["position"], gb["normal"], gb["depth"], view)
    got = fn(*args, device=gb["device"], seed=11, radius=radius, **opts, **kw, **extra)
    mip = (depth_mip_xegtao_reference(gb["depth"], opts.get("mip_levels", 5), radius)
           if "mip_offset" in opts else None)
    ref = reference(*args, dirs, jitter, radius, steps=steps, mip=mip, **opts, **kw, **extra)
    diff = np.abs(got.astype(np.float64) - ref)
    assert (diff > 1e-4).mean() <= frac, \
        f"{name} {options}: {(diff > 1e-4).sum()} pixels differ > 1e-4 {note}"
    assert diff.max() <= 2.0 / count + 1e-6, f"{name} {options}: max {diff.max()} {note}"


def with_layer(gb, seed):
    """A random second layer 0.01 .. 0.6 behind the first, none on a fifth of the pixels."""
    rng = np.random.default_rng(seed + 1)
    d2 = gb["depth"] + rng.uniform(0.01, 0.6, gb["depth"].shape)
    d2[rng.random(d2.shape) < 0.2] = np.inf
    return {**gb, "depth2": d2.astype(np.float32)}


class TestXeGTAOMip:
    def test_against_twin(self, device):
        seed = get_seed()
        for h, w in ((40, 64), (23, 37)):
            d = random_depth(h, w, seed)
            got = depth_mip(d, levels=6, reduce="xegtao", radius=0.7, device=device)
            ref = depth_mip_xegtao_reference(d, 6, 0.7)
            assert len(got) == len(ref) == 6
            for k, (a, b) in enumerate(zip(got, ref)):
                fin = np.isfinite(b)
                assert np.array_equal(np.isfinite(a), fin), f"level {k} {seed_note(seed)}"
                np.testing.assert_allclose(a[fin], b[fin], rtol=1e-6,
                                           err_msg=f"level {k} {seed_note(seed)}")

    def test_within_the_block_and_far_biased(self, device):
        d = random_depth(40, 64, get_seed(), background=0.0)
        lv = depth_mip(d, levels=2, reduce="xegtao", radius=0.5, device=device)[1]
        block = np.stack([d[a::2, b::2] for a in (0, 1) for b in (0, 1)]).astype(np.float64)
        lo, hi = block.min(0), block.max(0)
        assert (lv >= lo - 1e-5).all() and (lv <= hi + 1e-5).all()
        # depths more than 0.75 radius nearer than the block's farthest weigh nothing
        spread = hi - lo > 0.375 + 1e-3
        assert spread.any()
        assert (lv[spread] > 0.5 * (lo + hi)[spread]).mean() > 0.9

    def test_background_left_out(self, device):
        d = np.full((4, 4), np.inf, np.float32)
        d[0, 0] = 2.0
        lv = depth_mip(d, levels=2, reduce="xegtao", device=device)[1]
        assert lv[0, 0] == 2.0 and np.isinf(lv[1, 1])


class TestAgainstTwin:
    @pytest.mark.parametrize("name", list(TECHNIQUES))
    def test_random(self, device, name):
        seed = get_seed()
        gb, view = random_gbuffer(64, 40, seed=seed)
        gb = {**with_layer(gb, seed), "device": device}
        for options in OPTIONS + (GTAO_LAYER_OPTIONS if name == "gtao" else []):
            check_twin(name, gb, view, options, seed_note(seed))

    def test_rendered_poles(self, device):
        out = render_poles(device, (96, 72), {}, rays=0)
        gb = {k: out[k] for k in ("position", "normal", "depth", "depth2")}
        gb["device"] = device
        view = out["view"]
        for name in TECHNIQUES:
            for options in OPTIONS + (GTAO_LAYER_OPTIONS if name == "gtao" else []):
                check_twin(name, gb, view, options, "(rendered poles)", radius=0.5)


class TestOffIsToday:
    @pytest.mark.parametrize("name", list(TECHNIQUES))
    def test_level_zero_everywhere_is_bit_for_bit(self, device, name):
        fn = TECHNIQUES[name][0]
        gb, view = random_gbuffer(64, 40, seed=5)
        args = (gb["position"], gb["normal"], gb["depth"], view)
        base = fn(*args, device=device, seed=3, radius=RADIUS)
        assert np.array_equal(fn(*args, device=device, seed=3, radius=RADIUS, mip_offset=16.0),
                              base)
        assert np.array_equal(fn(*args, device=device, seed=3, radius=RADIUS,
                                 thin_occluder=0.0), base)

    def test_thin_occluder_only_brightens_gtao(self, device):
        gb, view = random_gbuffer(64, 40, seed=6)
        args = (gb["position"], gb["normal"], gb["depth"], view)
        a = [gtao(*args, device=device, seed=3, radius=RADIUS, thin_occluder=c)
             for c in (0.0, 0.5, 2.0)]
        assert (a[1] >= a[0] - 1e-6).all() and (a[2] >= a[1] - 1e-6).all()
        assert a[2].mean() > a[0].mean() + 0.01

    def test_rejected(self):
        for bad in ({"mip_offset": -1.0}, {"thin_occluder": -0.5}, {"mip_levels": 1},
                    {"thin_occluder": float("nan")}):
            with pytest.raises(ValidationError):
                GTAOParams(**bad)


def render_poles(device, size, params, rays=512):
    """The pole scene with a two-layer G-buffer; GTAO without and with depth2 and with the
    thin-occluder heuristic (hard cut, as ao.rtao's max_distance), and ao.rtao."""
    p = ", ".join(f"{k}: {v}" for k, v in {"radius": 0.5, "falloff": "false",
                                            **params}.items())
    gin = "position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth"
    rt = (f"  rtao: {{stage: ao.rtao, inputs: {{{gin}}}, params: {{samples: {rays}, "
          "max_distance: 0.5}}\n") if rays else ""
    text = f"""
nodes:
  gbuffer: {{stage: gbuffer.embree, params: {{layers: 2}}}}
  plain: {{stage: ao.gtao, inputs: {{{gin}}}, params: {{{p}}}}}
  deep: {{stage: ao.gtao, inputs: {{{gin}, depth2: gbuffer.depth2}}, params: {{{p}}}}}
  thin: {{stage: ao.gtao, inputs: {{{gin}}}, params: {{{p}, thin_occluder: 1.0}}}}
{rt}outputs: {{plain: plain.ao, deep: deep.ao, thin: thin.ao, mask: gbuffer.mask,
          position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth,
          depth2: gbuffer.depth2{", rtao: rtao.ao" if rays else ""}}}
"""
    res = clao.render(scene_from_dict(POLES), graph_from_text(text, "<poles>"),
                      device=device, size=size, seed=0)
    out = dict(res.outputs)
    out["view"] = res.view
    return out


def test_depth2_and_thin_occluder_help_against_rtao(device):
    out = render_poles(device, (160, 120), {})
    m = out["mask"] > 0.5
    mae = {k: np.abs(out[k][m].astype(np.float64) - out["rtao"][m]).mean()
           for k in ("plain", "deep", "thin")}
    assert mae["deep"] <= 0.8 * mae["plain"], mae
    assert mae["thin"] <= 0.9 * mae["plain"], mae


def test_mip_node_feeds_the_slice_methods(device):
    """A filter.depth_mip node (reduce: xegtao, the radius) connected as `mip` gives what the
    node builds for itself (the same seed: a node's own derives from its name)."""
    gin = "position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth"
    text = f"""
nodes:
  gbuffer: {{stage: gbuffer.embree}}
  mip: {{stage: filter.depth_mip, inputs: {{depth: gbuffer.depth}},
         params: {{levels: 5, reduce: xegtao, radius: 0.5}}}}
  own: {{stage: ao.gtao, inputs: {{{gin}}}, params: {{mip_offset: 1.0, seed: 3}}}}
  given: {{stage: ao.gtao, inputs: {{{gin}, mip: mip.mip}},
          params: {{mip_offset: 1.0, seed: 3}}}}
  plain: {{stage: ao.gtao, inputs: {{{gin}}}}}
outputs: {{own: own.ao, given: given.ao, plain: plain.ao}}
"""
    out = clao.render(scene_from_dict(POLES), graph_from_text(text, "<mip>"), device=device,
                      size=(96, 72), seed=0).outputs
    assert np.array_equal(out["own"], out["given"])
    assert not np.array_equal(out["own"], out["plain"])
