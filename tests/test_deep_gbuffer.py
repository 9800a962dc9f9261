"""The second depth layer (`layers: 2`) of gbuffer.embree and gbuffer.raycast, and
gbuffer.load's `depth2` / `normal2` channels: a box of known depth seen head-on before a
wall, the separation rule, the two tracers against each other (the same closest hits: depth
within float rounding, 1e-5 relative, finiteness on 99.5 % of pixels; normals on 98 %, since
along a box edge either face may be hit first), the .npz round trip and its shape errors."""
from __future__ import annotations

import numpy as np
import pytest

import clao
from clao.errors import GraphError, UserError
from clao.graph.spec import graph_from_text

BOX = {"camera": {"position": [0.0, 0.0, 3.0], "look_at": [0.0, 0.0, 0.0], "fov_y": 40},
       "image": {"width": 48, "height": 32},
       "objects": [{"primitive": "box", "extents": [1.0, 1.0, 0.3]},
                   {"primitive": "plane", "size": [10, 10],
                    "transform": {"rotate": [90, 0, 0], "translate": [0, 0, -2.0]}}]}

GRAPH = """
nodes:
  gbuffer: {stage: %s, params: {layers: %d, layer_separation: %g}}
outputs: {depth: gbuffer.depth, depth2: gbuffer.depth2, normal2: gbuffer.normal2,
          position2: gbuffer.position2}
"""


def layered(stage="gbuffer.embree", sep=0.01, device="cpu", scene=BOX):
    g = graph_from_text(GRAPH % (stage, 2, sep), "g.yaml")
    return clao.render(clao.scene.scene_from_dict(scene), g, device=device,
                       outputs=["depth", "depth2", "normal2", "position2"]).outputs


@pytest.mark.parametrize("stage", ["gbuffer.embree", "gbuffer.raycast"])
def test_box_before_a_wall(stage, device):
    out = layered(stage, device=device)
    d, d2 = out["depth"], out["depth2"]
    c = (16, 24)                                   # the image centre: on the box's front
    assert d[c] == pytest.approx(2.85, abs=1e-4)
    assert d2[c] - d[c] == pytest.approx(0.3, abs=1e-4)    # its back face: true thickness
    np.testing.assert_allclose(out["normal2"][c], [0, 0, 1], atol=1e-5)   # faces the camera
    np.testing.assert_allclose(out["position2"][c][2], -d2[c], rtol=1e-6)
    fin = np.isfinite(d2)
    assert (d2[fin] >= d[fin] + 0.01 - 1e-5).all()
    assert not np.isfinite(d2[~np.isfinite(d)]).any()
    wall = np.isfinite(d) & (d > 4.5)              # pixels that see the wall: nothing behind
    assert wall.any() and not np.isfinite(d2[wall]).any()
    assert (out["normal2"][~fin] == 0).all() and (out["position2"][~fin] == 0).all()
    # a separation deeper than the box skips its back face and finds the wall
    far = layered(stage, sep=0.5, device=device)
    assert far["depth2"][c] == pytest.approx(5.0, abs=1e-3)


def test_raycast_matches_embree(device):
    a = layered("gbuffer.embree", device=device)
    b = layered("gbuffer.raycast", device=device)
    fa, fb = np.isfinite(a["depth2"]), np.isfinite(b["depth2"])
    assert np.mean(fa == fb) >= 0.995
    both = fa & fb
    np.testing.assert_allclose(b["depth2"][both], a["depth2"][both], rtol=1e-5)
    # where the ray meets the box along an edge, the two tracers may pick either face at
    # the same distance: the normal then differs on those few pixels only
    same = np.abs(b["normal2"][both] - a["normal2"][both]).max(-1) <= 1e-4
    assert same.mean() >= 0.98


def test_one_layer_makes_no_second_layer(device):
    g = graph_from_text(GRAPH % ("gbuffer.embree", 1, 0.01), "g.yaml")
    with pytest.raises(GraphError, match="did not produce its optional output 'depth2'"):
        clao.render(clao.scene.scene_from_dict(BOX), g, device=device, outputs=["depth2"])


def test_load_reads_depth2_and_normal2(tmp_path, device):
    out = layered(device=device)
    f = tmp_path / "deep.npz"
    normal = np.zeros(out["depth"].shape + (3,), np.float32)
    normal[..., 2] = 1
    np.savez(f, depth=out["depth"], normal=normal, depth2=out["depth2"],
             normal2=out["normal2"], fov_y=40.0)
    g = graph_from_text(f"""
nodes:
  gbuffer: {{stage: gbuffer.load, params: {{path: {f}}}}}
outputs: {{depth2: gbuffer.depth2, position2: gbuffer.position2, normal2: gbuffer.normal2}}
""", str(tmp_path / "g.yaml"))
    got = clao.render("demo", g, device=device, outputs=["depth2", "position2",
                                                         "normal2"]).outputs
    fin = np.isfinite(out["depth2"])
    assert np.array_equal(np.isfinite(got["depth2"]), fin)
    np.testing.assert_allclose(got["depth2"][fin], out["depth2"][fin], rtol=1e-6)
    np.testing.assert_allclose(got["position2"], out["position2"], atol=1e-5)
    np.testing.assert_allclose(got["normal2"], out["normal2"], atol=1e-6)
    # a depth2 of the wrong shape names the channel and the file
    np.savez(f, depth=out["depth"], depth2=out["depth2"][:-1], fov_y=40.0)
    with pytest.raises(UserError, match="depth2 has shape"):
        clao.render("demo", g, device=device, outputs=["depth2"])
    # a file without depth2: the second layer is simply not there
    np.savez(f, depth=out["depth"], fov_y=40.0)
    with pytest.raises(GraphError, match="did not produce"):
        clao.render("demo", g, device=device, outputs=["depth2"])
