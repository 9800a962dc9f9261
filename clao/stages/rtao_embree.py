"""`ao.rtao_embree`: the same AO estimator as `ao.rtao`, on the host through Embree
occlusion queries — a second, independent reference for cross-checks and for machines
without a good OpenCL device.

Same directions (the twin of sampling.h, bit-exact points), the same origin offset, the same
reflection of directions below the geometric plane (docs/conventions.md; twin
`clao.reference.sampling.reflect_below_geometric`, as rtao.cl), same outputs.

Speed: Embree's query costs ~120 ns a ray, so anything numpy does per ray (a dozen array
passes over the hash, the mapping and the frame) costs more than the query itself. The
per-ray arithmetic is therefore one compiled, vectorised pass (numba, `nogil`, ~10-18 ns a
ray): it writes a block of rays that fits in L2 into per-thread buffers, Embree answers
them, a second pass counts the unoccluded ones, and the next block reuses the buffers.
Pixel chunks run on a thread per core, so one thread's ray generation overlaps the
other's queries. The per-pixel pre-pass (world space, the camera ray that finds the hit
triangle, frames, seeds) is compiled and threaded the same way. The camera ray is the costly
part of it (one closest-hit query a pixel, about two AO rays' worth: at 4 spp a quarter of
the stage): where the optional input `primitive` is connected (`gbuffer.embree` knows the
triangle each primary ray hit) its triangle is used instead and no camera ray is traced.
That is the triangle the G-buffer's position and normal come from; the pre-pass's ray
toward the float32 world point finds the same one except at a few edge pixels (6 of
0.9 M in Sponza at 1280x720), where it may pick the neighbour. G-buffers without the port
(imported ones, `gbuffer.raycast`) keep the pre-pass. Results equal the former
numpy version bit for bit where no direction is reflected. The compiled passes are in
`clao.jit.rtao_embree`, imported where they run, so importing this module imports no numba.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..reference.sampling import hash_u32
from . import register
from ..core.context import RunContext
from ..core.image import Image
from ..core.ports import Port
from ..core.stage import Stage
from ..errors import UserError
from . import rtao as _rtao
from .rtao import RTAO, RTAOParams

PIXELS_PER_CHUNK = 2048       # a thread's unit of work (progress and load balance)
RAYS_PER_QUERY = 8192         # a block: 8192 x 32 B of rays and distances stay in L2


def triangle_tables(scene):
    """Per triangle: the largest vertex magnitude (float32, of the vertices Embree holds)
    and the unit face normal, computed in float64 from the scene's own vertices (0 where
    degenerate), as `ao.rtao`'s face-normal buffer. Cached per scene; one zero row if the
    scene has no triangles (a gather target that no pixel uses)."""
    def build():
        count = max(scene.triangle_count, 1)
        mag = np.zeros(count, np.float32)
        normal = np.zeros((count, 3), np.float64)
        if scene.objects and scene.triangle_count:
            mag[:] = np.abs(scene.triangles()).reshape(-1, 9).max(1)
            tri = np.concatenate([o.vertices[o.faces] for o in scene.objects]).astype(np.float64)
            g = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            length = np.linalg.norm(g, axis=1, keepdims=True)
            ok = (length[:, 0] > 0) & np.isfinite(length[:, 0])
            normal[ok] = g[ok] / length[ok]
        return mag, normal
    return scene.cached("rtao_embree_triangles", build)


def primitive_ids(primitive: np.ndarray, pixels: np.ndarray, scene) -> np.ndarray:
    """The int32 triangle indices at `pixels` of a `primitive` image (H x W float32, as
    `gbuffer.embree` writes it: -1 where no triangle). Anything else (not an integer in
    -1 .. triangles − 1, a scene past float32's exact integers) is a user error: the
    compiled pass indexes the triangle tables with these, unchecked."""
    from .gbuffer_embree import PRIMITIVE_EXACT
    v = primitive.reshape(-1)[pixels]
    count = scene.triangle_count
    bad = ~((v >= -1) & (v < count) & (v == np.floor(v)))      # NaN fails too
    if count > PRIMITIVE_EXACT or bad.any():
        what = (f"{count} triangles, more than float32 holds exactly" if count >
                PRIMITIVE_EXACT else f"value {v[bad][0]!r} at pixel {int(pixels[bad][0])}, "
                f"not a triangle index of this scene's {count}")
        raise UserError(f"ao.rtao_embree: input 'primitive' does not hold triangle indices "
                        f"({what})", fix="connect primitive to gbuffer.embree's primitive "
                        "output, or leave it unconnected")
    return v.astype(np.int32)


def ray_origins(position: np.ndarray, normal: np.ndarray, pixels: np.ndarray, scene,
                primitive: np.ndarray | None = None):
    """For the G-buffer pixels `pixels` (indices into the H*W x 3 view-space `position`
    and `normal`): ray origins offset along the normal (3 x P), geometric normals (3 x P),
    t > 0 steps (P) and shading frames (9 x P), in world space, as rtao.cl's
    `rtao_origins`. The offset scales with |p|, |p_view| + |camera| and the vertices of
    the triangle that a camera ray through p hits before t = 2; that triangle's face
    normal, turned to the camera, is the geometric normal (the shading normal where the
    ray finds none). With `primitive` (H x W, `gbuffer.embree`'s triangle indices) no
    camera ray is traced: the pixel's triangle is read from it (-1: none).
    Chunks on a thread per core, like the AO rays."""
    from ..embree import CHUNK, chunked_map, embree_scene
    from ..jit.rtao_embree import offset_origins, to_world

    inv = np.linalg.inv(scene.camera.view_matrix)
    rot32 = np.ascontiguousarray(inv[:3, :3], np.float32)       # as rtao.cl's float rows
    rot64 = rot32.astype(np.float64)
    cam = np.ascontiguousarray(inv[:3, 3], np.float32)
    position = np.ascontiguousarray(position.reshape(-1, 3), np.float32)
    normal = np.ascontiguousarray(normal.reshape(-1, 3), np.float32)
    count = len(pixels)
    org = np.empty((3, count), np.float32)
    ng = np.empty((3, count), np.float64)
    tmin = np.empty(count, np.float32)
    frame = np.empty((9, count), np.float64)
    tri_mag, tri_normal = triangle_tables(scene)
    known = primitive_ids(primitive, pixels, scene) if primitive is not None else None
    es = embree_scene(scene) if scene.triangle_count and known is None else None
    cam_mag = np.float32(np.abs(cam).max())
    eye = np.empty((min(CHUNK, count), 3), np.float32)      # read-only, shared by threads
    eye[:] = cam

    def work(start, stop):
        m = stop - start
        px = pixels[start:stop]
        p = np.empty((m, 3), np.float32)
        n = np.empty((m, 3), np.float64)
        d = np.empty((m, 3), np.float32)
        to_world(position, normal, px, rot32, cam, rot64, p, n, d)
        if known is not None:
            prim = known[start:stop]
        elif es is not None:
            # prim ids only (no u, v, normals to write), within t < 2 by the range itself
            prim = es.run(eye[:m], d, query="INTERSECT", dists=np.float32(2.0))
        else:
            prim = np.full(m, -1, np.int32)
        offset_origins(position, px, p, n, prim, tri_mag, tri_normal, cam, cam_mag,
                        np.float32(_rtao.ORIGIN_OFFSET), org[:, start:stop],
                        ng[:, start:stop], tmin[start:stop], frame[:, start:stop])

    chunked_map(work, count, chunk=CHUNK)
    return org, ng, tmin, frame


@dataclass
class AORays:
    """Per-pixel ray state of one `ao.rtao_embree` run (P = foreground pixels), stored
    component-major (transposed), as the compiled pass reads it."""
    flat: np.ndarray            # (P,) int64 indices of the foreground pixels in the H*W image
    origin: np.ndarray          # (3, P) float32 world-space offset origins
    frame: np.ndarray           # (9, P) float64 tangent, bitangent, shading normal
    geo_normal: np.ndarray      # (3, P) float64 unit geometric normal (or shading normal)
    seeds: np.ndarray           # (3, P) uint64 scramble seeds of sobol_owen_2d
    tmin: np.ndarray            # (P,) float32 step along the ray (t > 0 convention)
    samples: int
    far: np.float32
    cosine: bool

    @property
    def count(self) -> int:
        return len(self.flat) * self.samples

    def blocks(self, start=0, stop=None, rays=RAYS_PER_QUERY):
        """(p0, p1, s0, s1) blocks of at most `rays` rays that cover pixels start..stop."""
        stop = len(self.flat) if stop is None else stop
        group = max(1, rays // self.samples)
        span = min(self.samples, rays)
        for p0 in range(start, stop, group):
            for s0 in range(0, self.samples, span):
                yield p0, min(p0 + group, stop), s0, min(s0 + span, self.samples)

    def generate(self, p0, p1, s0, s1, out_origin, out_dir, out_dist):
        """The block's rays into the first (p1 − p0)(s1 − s0) rows of the (N, 3), (N, 3),
        (N,) float32 C-contiguous buffers, in `ao_rays`' order."""
        from ..jit.rtao_embree import ao_rays
        ao_rays(p0, p1, s0, s1, self.cosine, self.far, self.origin, self.frame,
                self.geo_normal, self.seeds, self.tmin, out_origin.reshape(-1),
                out_dir.reshape(-1), out_dist)


def ao_ray_setup(scene, position, normal, depth, *, samples=256, max_distance=math.inf,
                 weighting="cosine", seed=0, primitive=None) -> AORays:
    """The rays of `rtao_embree` for a view-space G-buffer (H x W [x 3]; `primitive`
    optional, see `ray_origins`)."""
    from ..jit.rtao_embree import pixel_scramble_seeds
    flat = np.flatnonzero(np.isfinite(depth.reshape(-1)) & (depth.reshape(-1) > 0))
    org, ng, tmin, frame = ray_origins(position, normal, flat, scene, primitive)
    with np.errstate(over="ignore"):
        seed_hash = np.uint64(hash_u32(np.uint32(seed & 0xFFFFFFFF)))
    seeds = np.empty((3, len(flat)), np.uint64)
    pixel_scramble_seeds(flat, seed_hash, seeds)
    return AORays(flat, org, frame, ng, seeds, tmin, samples,
                  np.float32(max_distance if math.isfinite(max_distance) else np.inf),
                  weighting == "cosine")


def rtao_embree(scene, position, normal, depth, *, samples=256, max_distance=math.inf,
                weighting="cosine", seed=0, progress=False, falloff=None, primitive=None):
    """AO and its standard error (H x W float32) by Embree, for a view-space G-buffer
    (with `primitive`, `gbuffer.embree`'s triangle indices, no camera-ray pre-pass).

    `falloff`: None (the hard cut), or (mul, add) of GTAO's weight w(t) = clamp01(t mul +
    add): closest-hit queries, a hit at t counting 1 - w(t) unoccluded (rtao.cl FALLOFF)."""
    from ..embree import chunked_map, embree_scene
    from ..jit.rtao_embree import count_unoccluded, count_weighted, finish

    es = embree_scene(scene)
    h, w = depth.shape
    rays = ao_ray_setup(scene, position, normal, depth, samples=samples,
                        max_distance=max_distance, weighting=weighting, seed=seed,
                        primitive=primitive)
    flat = rays.flat
    visible = np.zeros(len(flat), np.float64)

    def work(start, stop):
        # the chunk's pixels, in blocks of rays that fit in L2, into per-thread buffers
        ray_o = np.empty((RAYS_PER_QUERY, 3), np.float32)
        ray_d = np.empty((RAYS_PER_QUERY, 3), np.float32)
        dist = np.empty(RAYS_PER_QUERY, np.float32)
        for p0, p1, s0, s1 in rays.blocks(start, stop):
            m = (p1 - p0) * (s1 - s0)
            rays.generate(p0, p1, s0, s1, ray_o, ray_d, dist)
            if falloff is None:
                hits = es.run(ray_o[:m], ray_d[:m], query="OCCLUDED", dists=dist[:m])
                count_unoccluded(p0, p1, s0, s1, hits, visible)
            else:
                res = es.run(ray_o[:m], ray_d[:m], query="INTERSECT", dists=dist[:m],
                             output=1)
                count_weighted(p0, p1, s0, s1, res["primID"], res["tfar"], rays.tmin,
                               float(falloff[0]), float(falloff[1]), visible)

    bar = None
    if progress and samples * len(flat) >= 1 << 24:
        from tqdm import tqdm
        bar = tqdm(total=len(flat), unit="px", desc="ao.rtao_embree", leave=False)
    try:
        chunked_map(work, len(flat), chunk=PIXELS_PER_CHUNK, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    ao = np.ones(w * h, np.float32)
    err = np.zeros(w * h, np.float32)
    finish(flat, visible, samples, ao, err)
    return ao.reshape(h, w), err.reshape(h, w)


@register
class RTAOEmbree(Stage):
    name = "ao.rtao_embree"
    doc = "ray-traced AO reference on the host (Embree occlusion queries)"
    inputs = {**RTAO.inputs,
              "primitive": Port("scalar", optional=True,
                                doc="gbuffer.embree's triangle index a pixel (-1: none): "
                                    "then no camera ray re-finds it")}
    outputs = RTAO.outputs
    Params = RTAOParams
    needs_scene = True
    on_host = True
    schedule_knobs = ()                # runs on the host: no kernel to schedule

    def run(self, ctx: RunContext, inputs, params: RTAOParams):
        ao, err = rtao_embree(ctx.scene, inputs["position"].host_array(ctx),
                              inputs["normal"].host_array(ctx), inputs["depth"].host_array(ctx),
                              samples=params.samples, max_distance=params.max_distance,
                              weighting=params.weighting, seed=ctx.seed_for(params),
                              progress=ctx.progress,
                              falloff=params.falloff_coefficients() if params.falloff
                              else None,
                              primitive=inputs["primitive"].host_array(ctx)
                              if "primitive" in inputs else None)
        return {"ao": Image.from_host(ao), "stderr": Image.from_host(err)}
