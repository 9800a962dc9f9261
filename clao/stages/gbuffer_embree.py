"""`gbuffer.embree`: the G-buffer by Embree primary rays, one per pixel centre, on the host.

Ray generation, the query and the per-hit shading data run chunk by chunk on a thread per
core (embreex releases the GIL). Normals are interpolated from vertex normals for smooth
objects (the face normal otherwise), turned into view space and flipped to face the camera.
"""
from __future__ import annotations

import numba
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


@numba.njit(nogil=True, cache=True)
def primary_rays(r0, r1, xs, ys, rot, origin, near, d_view, org, d_world, t0):
    """Rays through the pixel centres of image rows r0..r1 (W = len(xs)), float32 as
    `view_directions`: the unit view-space direction, its world-space turn (view → world is
    rot's transpose), the start on the near plane (t0 = near / -d.z) and the origin there."""
    width = xs.shape[0]
    for row in range(r1 - r0):
        y = ys[r0 + row]
        for col in range(width):
            i = row * width + col
            x = xs[col]
            inv_len = np.float32(1.0) / np.sqrt(x * x + y * y + np.float32(1.0))
            dx, dy, dz = x * inv_len, y * inv_len, -inv_len
            d_view[i, 0], d_view[i, 1], d_view[i, 2] = dx, dy, dz
            t = near * (np.float32(1.0) / inv_len)
            t0[i] = t
            for a in range(3):
                # d · rot[:, a] as fused multiply-adds, each rounded once to float32 (a
                # float32 product is exact in float64): as the float32 matmul it replaces
                w = np.float32(np.float64(dx) * rot[0, a])
                w = np.float32(np.float64(dy) * rot[1, a] + w)
                w = np.float32(np.float64(dz) * rot[2, a] + w)
                d_world[i, a] = w
                org[i, a] = origin[a] + w * t


@numba.njit(nogil=True, cache=True)
def shade(d_view, t0, tfar, prim, hit_u, hit_v, normal0, normal_du, normal_dv, face_normal,
          albedo, near, far, position_out, normal_out, albedo_out, depth_out, mask_out):
    """The G-buffer values of one chunk of primary rays, in the order of `shade_hits`:
    where a ray hit within [near, far] (depth = t · −d.z), the interpolated shading normal
    n0 + u·(n1 − n0) + v·(n2 − n0), kept where it faces the camera and else the (camera
    facing) face normal, normalised; position d·t, the triangle's albedo, depth, mask 1.
    The outputs hold the background values already; misses leave them."""
    for i in range(prim.shape[0]):
        p = prim[i]
        if p < 0:
            continue
        t = tfar[i] + t0[i]
        dx, dy, dz = d_view[i, 0], d_view[i, 1], d_view[i, 2]
        depth = t * -dz
        if not (np.isfinite(t) and depth >= near and depth <= far):
            continue
        u, v = hit_u[i], hit_v[i]
        sx = normal0[p, 0] + normal_du[p, 0] * u + normal_dv[p, 0] * v
        sy = normal0[p, 1] + normal_du[p, 1] * u + normal_dv[p, 1] * v
        sz = normal0[p, 2] + normal_du[p, 2] * u + normal_dv[p, 2] * v
        s_dot = sx * dx + sy * dy + sz * dz
        s_len = np.sqrt(sx * sx + sy * sy + sz * sz)
        if not (s_len > np.float32(1e-12) and s_dot < 0):
            gx, gy, gz = face_normal[p, 0], face_normal[p, 1], face_normal[p, 2]
            g_len = np.sqrt(gx * gx + gy * gy + gz * gz)
            if g_len > 0:
                sx, sy, sz = gx / g_len, gy / g_len, gz / g_len
            else:
                sx, sy, sz = -dx, -dy, -dz
            s_len = np.float32(1.0)
        normal_out[i, 0], normal_out[i, 1], normal_out[i, 2] = sx / s_len, sy / s_len, sz / s_len
        position_out[i, 0], position_out[i, 1], position_out[i, 2] = dx * t, dy * t, dz * t
        albedo_out[i, 0] = albedo[p, 0]
        albedo_out[i, 1] = albedo[p, 1]
        albedo_out[i, 2] = albedo[p, 2]
        depth_out[i] = depth
        mask_out[i] = 1.0


def embree_gbuffer(scene, view: View, progress: bool = False) -> dict[str, np.ndarray]:
    """The scene's G-buffer as numpy arrays (H x W [x 3] float32), by Embree.

    Per chunk of rows, on a thread per core: one compiled pass makes the rays into the
    chunk's buffers, Embree intersects them, one compiled pass writes the outputs (numpy
    spent more on these per-ray steps than Embree on the query)."""
    from ..embree import CHUNK, chunked_map, embree_scene

    es = embree_scene(scene)
    geo = scene_geometry(scene)
    cam = scene.camera
    rot = np.ascontiguousarray(cam.view_matrix[:3, :3], np.float32)   # world → view
    origin = cam.position.astype(np.float32)
    W, H = view.width, view.height
    n = W * H
    near_offset = np.float32(max(view.near, 0.0))
    t = view.tan_half
    xs = ((2.0 * (np.arange(W) + 0.5) / W - 1.0) * view.aspect * t).astype(np.float32)
    ys = ((1.0 - 2.0 * (np.arange(H) + 0.5) / H) * t).astype(np.float32)
    out = {"position": np.zeros((n, 3), np.float32), "normal": np.zeros((n, 3), np.float32),
           "albedo": np.zeros((n, 3), np.float32), "depth": np.full(n, np.inf, np.float32),
           "mask": np.zeros(n, np.float32)}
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

    from ..progress import bar
    with bar(n, "Embree G-buffer", "ray", enabled=progress) as rays:
        if len(geo.face_normals_view):
            chunked_map(work, n, chunk=rows_per_chunk * W, progress=rays)
    return {k: v.reshape((H, W, 3) if v.ndim == 2 else (H, W)) for k, v in out.items()}


@register
class EmbreeGBuffer(Stage):
    name = "gbuffer.embree"
    doc = "G-buffer by Embree primary rays on the host"
    inputs = {}
    outputs = GBUFFER_PORTS
    needs_scene = True
    on_host = True

    class Params(StageParams):
        pass

    def run(self, ctx: RunContext, inputs, params):
        gb = embree_gbuffer(ctx.scene, ctx.require_view(), progress=ctx.progress)
        return {k: Image.from_host(v) for k, v in gb.items()}
