"""`filter.depth_mip` with `reduce: min`, the hierarchical-Z chain `ao.ssrt` marches over:
kernel against its numpy twin on random depths (exact: a minimum of floats, so bit for bit)
and on a real G-buffer, and the property a Hi-Z march relies on (no depth in a texel's
footprint is nearer than the texel; the odd last rows and columns are covered)."""
from __future__ import annotations

import numpy as np
import pytest
from seeds import get_seed, seed_note

import clao
from clao.reference.depth_mip import depth_mip_min_reference
from clao.stages import mip_shapes
from clao.stages.depth_mip import depth_mip
from helpers import PLANE_SCENE, random_depth


@pytest.mark.parametrize("shape", [(37, 53), (64, 64), (1, 17), (23, 2), (90, 160)])
def test_min_chain_matches_twin(device, shape):
    seed = get_seed() + shape[0]
    d = random_depth(*shape, seed=seed)
    got = depth_mip(d, levels=16, reduce="min", device=device)
    want = depth_mip_min_reference(d, 16)
    assert [g.shape for g in got] == mip_shapes(*shape)
    for k, (g, w) in enumerate(zip(got, want)):
        np.testing.assert_array_equal(g, w.astype(np.float32),
                                      err_msg=f"level {k} {seed_note(seed)}")


def test_min_chain_bounds_every_footprint(device):
    """Level k's texel (i, j) is the minimum of level 0 over rows [i 2^k, (i+1) 2^k) and
    columns [j 2^k, (j+1) 2^k), the last row / column of texels reaching the image's edge."""
    seed = get_seed()
    d = random_depth(45, 71, seed=seed)
    chain = depth_mip(d, levels=6, reduce="min", device=device)
    for k, lvl in enumerate(chain):
        h, w = lvl.shape
        for i in range(h):
            r1 = d.shape[0] if i == h - 1 else (i + 1) << k
            for j in range(w):
                c1 = d.shape[1] if j == w - 1 else (j + 1) << k
                assert lvl[i, j] == d[i << k:r1, j << k:c1].min(), \
                    f"level {k} texel {(i, j)} {seed_note(seed)}"


def test_min_chain_on_real_gbuffer(device):
    text = """
nodes:
  gbuffer: {stage: gbuffer.embree}
  hiz: {stage: filter.depth_mip, inputs: {depth: gbuffer.depth}, params: {levels: 5, reduce: min}}
outputs: {mip: hiz.mip, depth: gbuffer.depth}
"""
    from clao.graph.spec import graph_from_text
    res = clao.render(clao.scene.scene_from_dict(PLANE_SCENE), graph_from_text(text, "g.yaml"),
                      device=device, outputs=["mip", "depth"])
    d = res.outputs["depth"]
    assert np.isinf(d).any() and np.isfinite(d).any()
    for g, w in zip(res.outputs["mip"], depth_mip_min_reference(d, 5)):
        np.testing.assert_array_equal(g, w.astype(np.float32))


def test_pick_stays_the_default(device):
    d = random_depth(20, 30, seed=get_seed())
    a = depth_mip(d, levels=4, device=device)
    b = depth_mip(d, levels=4, reduce="pick", device=device)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError):
        depth_mip(d, levels=4, reduce="mean", device=device)
