"""`gbuffer.embree`: the G-buffer by Embree primary rays, one per pixel centre, on the host.

Ray generation, the query and the per-hit shading data run chunk by chunk on a thread per
core (embreex releases the GIL); the compiled passes are in `clao.jit.gbuffer_embree`,
imported where they run, so importing this module imports no numba. Normals are interpolated from vertex normals for smooth
objects (the face normal otherwise), turned into view space and flipped to face the camera.
With `layers: 2` a second ray per hit pixel, along the same line from `layer_separation`
behind the first hit's depth, gives a second layer (`position2`, `normal2`, `depth2`: a deep
G-buffer's nearest surface at least that far behind the first, Mara et al. 2016).
"""
from __future__ import annotations

import numpy as np

from . import register
from ..core.context import RunContext
from ..core.image import Image
from ..core.params import ROLE_LENGTH, StageParams, param
from ..core.ports import Port
from ..core.stage import Stage
from ..core.view import View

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

# the second layer of a deep G-buffer (`layers: 2`): the nearest surface at least
# `layer_separation` (in depth) behind the first, along the same pixel ray; +inf where none
LAYER2_PORTS = {
    "position2": Port("vec3", optional=True, encoding="range",
                      doc="second layer's view-space position; 0 where none (layers: 2)"),
    "normal2": Port("vec3", optional=True, encoding="normal",
                    doc="second layer's unit normal facing the camera; 0 where none "
                    "(layers: 2)"),
    "depth2": Port("scalar", optional=True, encoding="range",
                   doc="second layer's depth, >= depth + layer_separation; +inf where none "
                   "(layers: 2)"),
}

MOTION_PORT = Port("vec2", encoding="motion",
                   doc="pixels: where the surface point was in the previous frame minus "
                       "where it is now, x right, y down; 0 on a first frame and at background")
# the G-buffer of the stages that trace the scene: with motion from the previous camera
TRACED_GBUFFER_PORTS = {**GBUFFER_PORTS, "motion": MOTION_PORT}

# Which triangle each pixel's primary ray hit: `ao.rtao_embree` reads it to skip its
# camera-ray pre-pass (which re-finds that triangle for the face normal and the origin's
# offset scale). An integer in float32, so exact for scenes of up to 2^24 triangles; the
# stage leaves it off above that (and consumers fall back to the pre-pass).
PRIMITIVE_PORT = Port("scalar", optional=True, encoding="range",
                      doc="index of the triangle hit, in the scene's triangle order (float32, "
                          "exact up to 2^24 triangles); -1 at background")
PRIMITIVE_EXACT = 1 << 24


def motion_matrix(ctx) -> np.ndarray | None:
    """M = V_prev · V_cur⁻¹ of this frame (None on a first or single frame)."""
    from ..reference.motion import previous_from_current
    if ctx.previous_view_matrix is None:
        return None
    current = ctx.view_matrix if ctx.view_matrix is not None else ctx.scene.camera.view_matrix
    return previous_from_current(current, ctx.previous_view_matrix)



class LayerParams(StageParams):
    """The deep G-buffer parameters of the G-buffer stages that trace the scene."""
    layers: int = param(1, ge=1, le=2, description="1, or 2: also position2, normal2, depth2 "
                        "(the nearest surface at least layer_separation behind the first)")
    layer_separation: float = param(0.01, role=ROLE_LENGTH, gt=0, allow_inf_nan=False,
                                    description="least depth between the two layers, world "
                                    "units")


class SceneGeometry:
    """Per-triangle data in the layout the G-buffer stages index by primitive id."""

    def __init__(self, scene):
        view_m = scene.camera.view_matrix
        rot = view_m[:3, :3]
        cn = scene.corner_normals().astype(np.float64) @ rot.T
        tris = scene.triangles().astype(np.float64)
        ng = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]) @ rot.T
        # Every ray from the camera sees a triangle from the same side (sign of ng·v0 in
        # view space), so the normals are turned to face the camera once, per triangle.
        v0 = tris[:, 0] @ rot.T + view_m[:3, 3]
        flip = np.where((ng * v0).sum(1) > 0, -1.0, 1.0)
        cn *= flip[:, None, None]
        ng *= flip[:, None]
        # n(u, v) = n0 + u·(n1 − n0) + v·(n2 − n0), stored as contiguous (F, 3) arrays
        # because gathers of contiguous rows are several times faster than strided ones
        self.normal0 = np.ascontiguousarray(cn[:, 0], np.float32)
        self.normal_du = np.ascontiguousarray(cn[:, 1] - cn[:, 0], np.float32)
        self.normal_dv = np.ascontiguousarray(cn[:, 2] - cn[:, 0], np.float32)
        self.face_normals_view = ng.astype(np.float32)
        self.triangle_albedo = np.ascontiguousarray(scene.triangle_albedos(), np.float32)


def scene_geometry(scene) -> SceneGeometry:
    return scene.cached(("geometry", scene.camera.view_matrix.tobytes()),
                        lambda: SceneGeometry(scene))


def shade_hits(d_view: np.ndarray, t: np.ndarray, prim: np.ndarray, u: np.ndarray,
               v: np.ndarray, geo: SceneGeometry, near: float, far: float, out: dict,
               sl: slice) -> None:
    """Write G-buffer values for rays with hit distance t (inf = miss) into `out[...][sl]`.

    `out` holds flat (H*W[, 3]) float32 arrays already set to the background values.
    """
    depth = t * -d_view[:, 2]
    hit = (prim >= 0) & np.isfinite(t) & (depth >= near) & (depth <= far)
    if hit.all():                   # the common case: slices, no gathers and scatters
        idx, rows = slice(None), slice(sl.start, sl.stop)
    else:
        idx = np.flatnonzero(hit)
        if not len(idx):
            return
        rows = idx + sl.start
    p = prim[idx]
    d = d_view[idx]
    contiguous = isinstance(rows, slice)       # then write straight into the outputs
    # np.take buffers `out` in its default mode="raise"; ids from Embree are valid, so
    # mode="clip" writes in place (several times faster)
    shading = out["normal"][rows] if contiguous else np.empty((len(p), 3), np.float32)
    np.take(geo.normal0, p, axis=0, out=shading, mode="clip")
    term = np.take(geo.normal_du, p, axis=0, mode="clip")
    term *= u[idx, None]
    shading += term
    np.take(geo.normal_dv, p, axis=0, out=term, mode="clip")
    term *= v[idx, None]
    shading += term
    # the per-triangle normals already face the camera (SceneGeometry); keep the shading
    # normal only where it still does, else the geometric one
    s_dot = np.einsum("ij,ij->i", shading, d)
    s_len = np.sqrt(np.einsum("ij,ij->i", shading, shading))
    bad = ~((s_len > 1e-12) & (s_dot < 0))
    if bad.any():
        g = np.take(geo.face_normals_view, p[bad], axis=0)
        g_len = np.linalg.norm(g, axis=1, keepdims=True)
        shading[bad] = np.divide(g, g_len, out=-d[bad], where=g_len > 0)
        s_len[bad] = 1.0
    shading /= s_len[:, None]
    if contiguous:
        np.multiply(d, t[idx, None], out=out["position"][rows])
        np.take(geo.triangle_albedo, p, axis=0, out=out["albedo"][rows], mode="clip")
    else:
        out["normal"][rows] = shading
        out["position"][rows] = d * t[idx, None]
        out["albedo"][rows] = np.take(geo.triangle_albedo, p, axis=0)
    out["depth"][rows] = depth[idx]
    out["mask"][rows] = 1.0


def embree_gbuffer(scene, view: View, progress: bool = False, layers: int = 1,
                   separation: float = 0.01) -> dict[str, np.ndarray]:
    """The scene's G-buffer as numpy arrays (H x W [x 3] float32), by Embree.

    Per chunk of rows, on a thread per core: one compiled pass makes the rays into the
    chunk's buffers, Embree intersects them, one compiled pass writes the outputs (numpy
    spent more on these per-ray steps than Embree on the query). With `layers` 2 the
    chunk's rays are traced again from `separation` (depth) behind the first hits, and the
    same pass writes `position2`, `normal2`, `depth2` (background values where the first or
    the second ray found nothing). `primitive` is the first hit's triangle index (-1 at
    background), left out for scenes of more than 2^24 triangles."""
    from ..embree import CHUNK, chunked_map, embree_scene
    from ..jit.gbuffer_embree import primary_rays, shade

    es = embree_scene(scene)
    geo = scene_geometry(scene)
    cam = scene.camera
    rot = np.ascontiguousarray(cam.view_matrix[:3, :3], np.float32)   # world → view
    origin = cam.position.astype(np.float32)
    W, H = view.width, view.height
    n = W * H
    near_offset = np.float32(max(view.near, 0.0))
    t = view.tan_half
    # view.py's `view_rays`, per column and per row (the principal-point shift included)
    xs = ((2.0 * (np.arange(W) + 0.5) / W - 1.0 + view.shx) * view.aspect * t
          ).astype(np.float32)
    ys = ((1.0 - 2.0 * (np.arange(H) + 0.5) / H + view.shy) * t).astype(np.float32)
    out = {"position": np.zeros((n, 3), np.float32), "normal": np.zeros((n, 3), np.float32),
           "albedo": np.zeros((n, 3), np.float32), "depth": np.full(n, np.inf, np.float32),
           "mask": np.zeros(n, np.float32)}
    if scene.triangle_count <= PRIMITIVE_EXACT:
        out["primitive"] = np.full(n, -1.0, np.float32)
    if layers == 2:
        out.update({"position2": np.zeros((n, 3), np.float32),
                    "normal2": np.zeros((n, 3), np.float32),
                    "depth2": np.full(n, np.inf, np.float32)})
    rows_per_chunk = max(1, CHUNK // max(W, 1))
    near, far = np.float32(view.near), np.float32(view.far)

    def work(start, stop):
        r0, r1 = start // W, stop // W
        m = stop - start
        d_view = np.empty((m, 3), np.float32)
        org = np.empty((m, 3), np.float32)
        d_world = np.empty((m, 3), np.float32)
        t0 = np.empty(m, np.float32)
        primary_rays(r0, r1, xs, ys, rot, origin, near_offset, d_view, org, d_world, t0)
        hits = es.run(org, d_world, query="INTERSECT", output=1)
        sl = slice(start, stop)
        shade(d_view, t0, hits["tfar"], hits["primID"], hits["u"], hits["v"], geo.normal0,
              geo.normal_du, geo.normal_dv, geo.face_normals_view, geo.triangle_albedo,
              near, far, out["position"][sl], out["normal"][sl], out["albedo"][sl],
              out["depth"][sl], out["mask"][sl])
        if "primitive" in out:          # the hits `shade` kept (mask 1): within near..far
            np.copyto(out["primitive"][sl], hits["primID"], where=out["mask"][sl] > 0,
                      casting="unsafe")
        if layers == 2:
            _second_layer(es, geo, d_view, d_world, org, t0, out, sl, separation, near, far)

    from ..progress import bar
    with bar(n, "Embree G-buffer", "ray", enabled=progress) as rays:
        if len(geo.face_normals_view):
            chunked_map(work, n, chunk=rows_per_chunk * W, progress=rays)
    return {k: v.reshape((H, W, 3) if v.ndim == 2 else (H, W)) for k, v in out.items()}


def _second_layer(es, geo, d_view, d_world, org, t0, out, sl, separation, near, far):
    """One chunk's second layer: the rays again, from `separation` in depth behind the first
    hit (t = (depth + separation) / -d.z along the unit ray), shaded as the first layer."""
    from ..jit.gbuffer_embree import shade
    depth1 = out["depth"][sl]
    hit = np.isfinite(depth1)
    m = len(depth1)
    # (pixels without a first hit are traced too, from the camera, and their hits dropped)
    start = np.where(hit, (depth1 + np.float32(separation)) / -d_view[:, 2],
                     t0).astype(np.float32)
    org2 = (org + d_world * (start - t0)[:, None]).astype(np.float32)
    hits = es.run(org2, d_world, query="INTERSECT", output=1)
    prim = np.where(hit, hits["primID"], -1).astype(np.int32)
    tfar = np.asarray(hits["tfar"], np.float32)
    albedo2, mask2 = np.zeros((m, 3), np.float32), np.zeros(m, np.float32)
    shade(d_view, start, tfar, prim, hits["u"], hits["v"], geo.normal0, geo.normal_du,
          geo.normal_dv, geo.face_normals_view, geo.triangle_albedo, near, far,
          out["position2"][sl], out["normal2"][sl], albedo2, out["depth2"][sl], mask2)


@register
class EmbreeGBuffer(Stage):
    name = "gbuffer.embree"
    doc = "G-buffer by Embree primary rays on the host"
    inputs = {}
    outputs = {**TRACED_GBUFFER_PORTS, **LAYER2_PORTS, "primitive": PRIMITIVE_PORT}
    needs_scene = True
    on_host = True
    schedule_knobs = ()                # runs on the host: no kernel to schedule

    class Params(LayerParams):
        pass

    def run(self, ctx: RunContext, inputs, params):
        from ..reference.motion import motion_vectors
        view = ctx.require_view()
        gb = embree_gbuffer(ctx.scene, view, progress=ctx.progress,
                            layers=params.layers, separation=params.layer_separation)
        m = motion_matrix(ctx)
        gb["motion"] = (np.zeros(gb["depth"].shape + (2,), np.float32) if m is None else
                        motion_vectors(gb["position"], gb["depth"], view, m).astype(np.float32))
        return {k: Image.from_host(v) for k, v in gb.items()}
