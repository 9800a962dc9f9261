"""Scenes and helpers shared by the slice-method tests (test_gtao, test_vbao, test_hbao).

Scenes are the closed-form ones of test_rtao (floor, walls, slots: height fields seen from
above), rendered through clao with an AO node beside `ao.rtao`; `on_screen` keeps the floor
pixels whose whole search disc (the R f/(d - R) extent, plus the 1.3 px minimum offset) is
inside the image, where screen-space methods see every occluder the rays see.
"""
from __future__ import annotations

import numpy as np

import clao
from clao.graph.spec import graph_from_text
from clao.scene import scene_from_dict


def slot(w: float, h: float, cam, look, fov=50.0, length=1000.0):
    """Floor y = 0 and two zero-thickness walls of height h at x = 0 and x = w."""
    walls = [{"primitive": "plane", "size": [h, length],
              "transform": {"rotate": [0, 0, 90], "translate": [x, h / 2, 0]}} for x in (0, w)]
    return scene_from_dict({
        "camera": {"position": list(cam), "look_at": list(look), "fov_y": fov, "near": 0.01,
                   "far": 200},
        "objects": [{"primitive": "plane", "size": [80, 80]}, *walls]})


def slot_from_above(w=2.0, h=0.5):
    """A slot seen from above its middle, both walls' faces resolved."""
    return slot(w, h, [w / 2, 2.5, 2.0], [w / 2, 0.0, 0.0])


def wall(h=1.0):
    """One wall at x = 0 seen from x > 0 (test_rtao's wall scene)."""
    return slot(80.0, h, [3.0, 2.5, 0.3], [1.0, 0.0, 0.0], fov=60.0)


def open_floor():
    """A floor seen from 1.5 units above at 35 degrees below the horizon."""
    return scene_from_dict({
        "camera": {"position": [0.0, 1.5, 0.0], "look_at": [0.0, 0.0, -2.14], "fov_y": 60,
                   "near": 0.01, "far": 500},
        "objects": [{"primitive": "plane", "size": [400, 400]}]})


def render_nodes(scene, device, nodes: dict, size, seed=0):
    """Render G-buffer -> each {name: (stage, params)} AO node; outputs by node name plus
    world-space position `p`, normal `n`, `mask`, view-space `position`, `depth`."""
    body = "".join(
        f"  {name}:\n    stage: {stage}\n    inputs: {{position: gbuffer.position, normal: "
        f"gbuffer.normal, depth: gbuffer.depth}}\n    params: {{"
        + ", ".join(f"{k}: {v}" for k, v in params.items()) + "}\n"
        for name, (stage, params) in nodes.items())
    outs = ", ".join(f"{name}: {name}.ao" for name in nodes)
    text = (f"name: t\nnodes:\n  gbuffer: {{stage: gbuffer.embree}}\n{body}outputs: {{{outs}, "
            "position: gbuffer.position, normal: gbuffer.normal, mask: gbuffer.mask, "
            "depth: gbuffer.depth}\n")
    res = clao.render(scene, graph_from_text(text, "<slice test graph>"), device=device,
                      size=size, seed=seed)
    o = dict(res.outputs)
    inv = np.linalg.inv(scene.camera.view_matrix)
    o["p"] = o["position"].astype(np.float64) @ inv[:3, :3].T + inv[:3, 3]
    o["n"] = o["normal"].astype(np.float64) @ inv[:3, :3].T
    o["mask"] = o["mask"] > 0.5
    return o


def floor_pixels(o, tol=1e-3):
    return o["mask"] & (np.abs(o["p"][..., 1]) < tol) & (o["n"][..., 1] > 0.999)


def on_screen(o, radius, fov_y, min_px=1.3):
    """Pixels whose search disc lies inside the image."""
    d = o["depth"].astype(np.float64)
    h, w = d.shape
    f = h / (2 * np.tan(np.radians(fov_y) / 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        ext = np.where(d > radius, radius * f / (d - radius), np.inf) + min_px + 1
    jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    return (jj - ext >= 0) & (jj + ext < w) & (ii - ext >= 0) & (ii + ext < h)
