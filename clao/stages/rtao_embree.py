"""`ao.rtao_embree`: the same AO estimator as `ao.rtao`, on the host through Embree
occlusion queries — a second, independent reference for cross-checks and for machines
without a good OpenCL device.

Same directions (the numpy twin of sampling.h, bit-exact points), same origin offset, same
outputs. Pixel chunks run on a thread per core (embreex releases the GIL).
"""
from __future__ import annotations

import math

import numpy as np

from ..reference.sampling import (hemisphere_cosine, hemisphere_uniform, onb_frisvad,
                                  pixel_seeds, sobol_owen_2d)
from . import register
from .base import Image, RunContext, Stage
from . import rtao as _rtao
from .rtao import RTAO, RTAOParams

PIXELS_PER_CHUNK = 4096
RAYS_PER_QUERY = 1 << 16


def ray_origins(p_view: np.ndarray, n_view: np.ndarray, scene):
    """World-space origins offset along the normal, and world normals, as rtao.cl's
    `rtao_origins`: the offset scales with |p|, |p_view| + |camera| and the vertices of the
    triangle a camera ray through p hits."""
    from ..embree import embree_scene

    inv = np.linalg.inv(scene.camera.view_matrix)
    rot = inv[:3, :3].astype(np.float32)
    cam = inv[:3, 3].astype(np.float32)
    p = p_view.astype(np.float32) @ rot.T + cam
    n = n_view.astype(np.float64) @ rot.T.astype(np.float64)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    scale = np.maximum(np.abs(p).max(1), np.abs(p_view).max(1) + np.abs(cam).max())
    if len(p) and scene.triangle_count:
        d = (p - cam).astype(np.float32)
        hits = embree_scene(scene).run(np.ascontiguousarray(np.broadcast_to(cam, d.shape)), d,
                                       query="INTERSECT", output=1)
        prim = hits["primID"]
        ok = (prim >= 0) & (hits["tfar"] < 2.0)
        tri_mag = np.abs(scene.triangles()[prim[ok]]).reshape(-1, 9).max(1)
        scale[ok] = np.maximum(scale[ok], tri_mag)
    org = p + (n * (scale * _rtao.ORIGIN_OFFSET)[:, None]).astype(np.float32)
    return org.astype(np.float32), n


def rtao_embree(scene, position, normal, depth, *, samples=256, max_distance=math.inf,
                weighting="cosine", seed=0, progress=False):
    """AO and its standard error (H x W float32) by Embree, for a view-space G-buffer."""
    from ..embree import chunked_map, embree_scene

    es = embree_scene(scene)
    h, w = depth.shape
    flat = np.flatnonzero(np.isfinite(depth.reshape(-1)) & (depth.reshape(-1) > 0))
    org, n = ray_origins(position.reshape(-1, 3)[flat], normal.reshape(-1, 3)[flat], scene)
    t, b = onb_frisvad(n)
    seeds = pixel_seeds(w * h, seed)[flat]
    mapping = hemisphere_cosine if weighting == "cosine" else hemisphere_uniform
    far = np.float32(max_distance if math.isfinite(max_distance) else np.inf)
    visible = np.zeros(len(flat), np.float64)
    tmin = (np.abs(org).max(1) * 2.0 ** -22).astype(np.float32) if len(org) else \
        np.zeros(0, np.float32)

    def work(start, stop):
        count = np.zeros(stop - start, np.float64)
        group = max(1, RAYS_PER_QUERY // (stop - start))
        o = org[start:stop]
        for s0 in range(0, samples, group):
            idx = np.arange(s0, min(s0 + group, samples), dtype=np.uint32)[:, None]
            u = sobol_owen_2d(idx, seeds[None, start:stop])          # (G, P, 2)
            loc = mapping(u)
            d = (loc[..., 0:1] * t[start:stop] + loc[..., 1:2] * b[start:stop]
                 + loc[..., 2:3] * n[start:stop]).astype(np.float32).reshape(-1, 3)
            oo = np.broadcast_to(o, (len(idx),) + o.shape).reshape(-1, 3)
            # embreex counts hits at t = 0, bvh.h only t > 0: a ray starting exactly in
            # another surface's plane (a crease) would be blocked here only; step a few
            # ulps along the ray first so both references share the t > 0 convention
            step = np.repeat(tmin[start:stop][None, :], len(idx), 0).reshape(-1)
            oo = oo + d * step[:, None]
            hit = es.run(np.ascontiguousarray(oo, np.float32), np.ascontiguousarray(d),
                         query="OCCLUDED", dists=(far - step).astype(np.float32))
            count += (hit.reshape(len(idx), -1) < 0).sum(0)
        visible[start:stop] = count

    bar = None
    if progress and samples * len(flat) >= 1 << 24:
        from tqdm import tqdm
        bar = tqdm(total=len(flat), unit="px", desc="ao.rtao_embree", leave=False)
    try:
        chunked_map(work, len(flat), chunk=PIXELS_PER_CHUNK, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    a = np.clip(visible / samples, 0.0, 1.0)
    ao = np.ones(w * h, np.float32)
    err = np.zeros(w * h, np.float32)
    ao[flat] = a
    err[flat] = np.sqrt(a * (1 - a) / (samples - 1)) if samples > 1 else 1.0
    return ao.reshape(h, w), err.reshape(h, w)


@register
class RTAOEmbree(Stage):
    name = "ao.rtao_embree"
    doc = "ray-traced AO reference on the host (Embree occlusion queries)"
    inputs = RTAO.inputs
    outputs = RTAO.outputs
    Params = RTAOParams
    needs_scene = True
    on_host = True

    def run(self, ctx: RunContext, inputs, params: RTAOParams):
        ao, err = rtao_embree(ctx.scene, inputs["position"].host_array(ctx),
                              inputs["normal"].host_array(ctx), inputs["depth"].host_array(ctx),
                              samples=params.samples, max_distance=params.max_distance,
                              weighting=params.weighting, seed=ctx.seed_for(params),
                              progress=ctx.progress)
        return {"ao": Image.from_host(ao), "stderr": Image.from_host(err)}
