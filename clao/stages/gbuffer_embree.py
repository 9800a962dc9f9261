"""`gbuffer.embree`: the G-buffer by Embree primary rays, one per pixel centre, on the host.

Ray generation, the query and the per-hit shading data run chunk by chunk on a thread per
core (embreex releases the GIL). Normals are interpolated from vertex normals for smooth
objects (the face normal otherwise), turned into view space and flipped to face the camera.
"""
from __future__ import annotations

import numpy as np

from . import register
from .base import Image, Port, RunContext, Stage, StageParams, View

GBUFFER_PORTS = {
    "position": Port("vec3", doc="view-space position, world units; 0 at background",
                     encoding="range"),
    "normal": Port("vec3", doc="view-space unit normal facing the camera; 0 at background",
                   encoding="normal"),
    "albedo": Port("vec3", doc="linear RGB; 0 at background"),
    "depth": Port("scalar", doc="-z of the view-space position; +inf at background",
                  encoding="range"),
    "mask": Port("scalar", doc="1 where geometry was hit, else 0"),
}


def view_directions(view: View, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Unit view-space directions through pixel centres (float64, (..., 3))."""
    t = view.tan_half
    x = (2.0 * (cols + 0.5) / view.width - 1.0) * view.aspect * t
    y = (1.0 - 2.0 * (rows + 0.5) / view.height) * t
    d = np.stack([x, y, -np.ones_like(x)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


class SceneGeometry:
    """Per-triangle data in the layout the G-buffer stages index by primitive id."""

    def __init__(self, scene):
        view_m = scene.camera.view_matrix
        rot = view_m[:3, :3]
        self.corner_normals_view = (scene.corner_normals().astype(np.float64) @ rot.T
                                    ).astype(np.float32)
        tris = scene.triangles().astype(np.float64)
        ng = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]) @ rot.T
        self.face_normals_view = ng.astype(np.float32)
        self.triangle_albedo = scene.albedos()[scene.triangle_object()] if len(tris) else \
            np.zeros((0, 3), np.float32)


def scene_geometry(scene) -> SceneGeometry:
    return scene.cached(("geometry", scene.camera.view_matrix.tobytes()),
                        lambda: SceneGeometry(scene))


def shade_hits(dirs_view: np.ndarray, t: np.ndarray, prim: np.ndarray, u: np.ndarray,
               v: np.ndarray, geo: SceneGeometry, near: float, far: float):
    """G-buffer values for rays with hit distance t (inf = miss) on primitive `prim`."""
    pos = dirs_view * t[:, None]
    depth = -pos[:, 2]
    hit = np.isfinite(t) & (prim >= 0) & (depth >= near) & (depth <= far)
    n = len(t)
    position = np.zeros((n, 3), np.float32)
    normal = np.zeros((n, 3), np.float32)
    albedo = np.zeros((n, 3), np.float32)
    depth_out = np.full(n, np.inf, np.float32)
    idx = np.nonzero(hit)[0]
    if len(idx):
        p = prim[idx]
        w1, w2 = u[idx, None], v[idx, None]
        cn = geo.corner_normals_view[p]
        shading = (1.0 - w1 - w2) * cn[:, 0] + w1 * cn[:, 1] + w2 * cn[:, 2]
        geometric = geo.face_normals_view[p]
        d = dirs_view[idx]
        # face the camera: orient by the geometric normal, then keep the shading normal
        # only where it still faces the camera (else the geometric one)
        flip = np.where((geometric * d).sum(1) > 0, -1.0, 1.0)[:, None]
        geometric = geometric * flip
        shading = shading * flip
        g_len = np.linalg.norm(geometric, axis=1, keepdims=True)
        s_len = np.linalg.norm(shading, axis=1, keepdims=True)
        geometric = np.divide(geometric, g_len, out=-d.astype(np.float32), where=g_len > 0)
        ok = (s_len[:, 0] > 1e-12) & ((shading * d).sum(1) < 0)
        shading = np.where(ok[:, None], shading / np.maximum(s_len, 1e-30), geometric)
        position[idx] = pos[idx]
        normal[idx] = shading
        albedo[idx] = geo.triangle_albedo[p]
        depth_out[idx] = depth[idx]
    return position, normal, albedo, depth_out, hit.astype(np.float32)


def embree_gbuffer(scene, view: View, progress: bool = False) -> dict[str, np.ndarray]:
    """The scene's G-buffer as numpy arrays (H x W [x 3] float32), by Embree."""
    from ..embree import chunked_map, embree_scene

    es = embree_scene(scene)
    geo = scene_geometry(scene)
    cam = scene.camera
    view_m = cam.view_matrix
    to_world = view_m[:3, :3].T
    origin = cam.position.astype(np.float32)
    W, H = view.width, view.height
    n = W * H
    near_offset = max(view.near, 0.0)

    def work(start, stop):
        k = np.arange(start, stop)
        rows, cols = np.divmod(k, W)
        d_view = view_directions(view, rows, cols)
        t0 = near_offset / -d_view[:, 2]         # start on the near plane
        d_world = (d_view @ to_world.T).astype(np.float32)
        org = (origin + d_world * t0[:, None]).astype(np.float32)
        if len(geo.face_normals_view):
            hits = es.run(org, d_world, query="INTERSECT", output=1)
            prim = hits["primID"]
            t = np.where(prim >= 0, hits["tfar"].astype(np.float64) + t0, np.inf)
            u, v = hits["u"], hits["v"]
        else:
            prim = np.full(len(k), -1, np.int32)
            t = np.full(len(k), np.inf)
            u = v = np.zeros(len(k), np.float32)
        return shade_hits(d_view, t, prim, u, v, geo, view.near, view.far)

    bar = None
    if progress and n >= 1 << 20:
        from tqdm import tqdm
        bar = tqdm(total=n, unit="ray", desc="Embree G-buffer", leave=False)
    try:
        parts = chunked_map(work, n, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    names = ("position", "normal", "albedo", "depth", "mask")
    out = {}
    for i, name in enumerate(names):
        arr = np.concatenate([p[i] for p in parts]) if parts else np.zeros((0,), np.float32)
        out[name] = arr.reshape((H, W, 3) if arr.ndim == 2 else (H, W))
    return out


@register
class EmbreeGBuffer(Stage):
    name = "gbuffer.embree"
    doc = "G-buffer by Embree primary rays on the host"
    inputs = {}
    outputs = GBUFFER_PORTS
    on_host = True

    class Params(StageParams):
        pass

    def run(self, ctx: RunContext, inputs, params):
        if ctx.scene is None:
            raise RuntimeError("gbuffer.embree needs a scene")
        gb = embree_gbuffer(ctx.scene, ctx.require_view(), progress=ctx.progress)
        return {k: Image.from_host(v) for k, v in gb.items()}
