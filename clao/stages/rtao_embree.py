"""`ao.rtao_embree`: the same AO estimator as `ao.rtao`, on the host through Embree
occlusion queries — a second, independent reference for cross-checks and for machines
without a good OpenCL device.

Same directions (the twin of sampling.h, bit-exact points), the same origin offset, the same
reflection of directions below the geometric plane (`clao.reference.rtao`), same outputs.

Speed: Embree's query costs ~100 ns a ray, so anything numpy does per ray (a dozen array
passes over the hash, the mapping and the frame) costs more than the query itself. The
per-ray arithmetic is therefore one compiled pass (numba, `nogil`): it writes a block of
rays that fits in L2 into per-thread buffers, Embree answers them, the pass counts the
unoccluded ones, and the next block reuses the buffers. Pixel chunks run on a thread per
core, so one thread's ray generation overlaps the other's queries.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..reference.rtao import face_normals_toward
from ..reference.sampling import hash_u32
from . import register
from .base import Image, RunContext, Stage
from . import rtao as _rtao
from .rtao import RTAO, RTAOParams

PIXELS_PER_CHUNK = 2048       # a thread's unit of work (progress and load balance)
RAYS_PER_QUERY = 8192         # a block: 8192 x 32 B of rays and distances stay in L2

U = np.uint64
M32 = np.uint64(0xFFFFFFFF)

@numba.njit(inline="always")
def _reverse_bits32(x):
    x = ((x >> U(1)) & U(0x55555555)) | ((x & U(0x55555555)) << U(1))
    x = ((x >> U(2)) & U(0x33333333)) | ((x & U(0x33333333)) << U(2))
    x = ((x >> U(4)) & U(0x0F0F0F0F)) | ((x & U(0x0F0F0F0F)) << U(4))
    x = ((x >> U(8)) & U(0x00FF00FF)) | ((x & U(0x00FF00FF)) << U(8))
    return ((x >> U(16)) | (x << U(16))) & M32


@numba.njit(inline="always")
def _laine_karras(x, seed):
    x = (x + seed) & M32
    x ^= (x * U(0x6C50B47C)) & M32
    x ^= (x * U(0xB82F1E52)) & M32
    x ^= (x * U(0xC7AFE638)) & M32
    x ^= (x * U(0x8D22F6E6)) & M32
    return x


@numba.njit(inline="always")
def _hash_u32(x):
    x ^= x >> U(16)
    x = (x * U(0x7FEB352D)) & M32
    x ^= x >> U(15)
    x = (x * U(0x846CA68B)) & M32
    return x ^ (x >> U(16))


@numba.njit(inline="always")
def _hash_combine(seed, v):
    return _hash_u32(seed ^ ((v + U(0x9E3779B9) + ((seed << U(6)) & M32) + (seed >> U(2)))
                             & M32))


@numba.njit(inline="always")
def _superset_parity(x):
    """Bit k of the result: the XOR of the bits j of x whose 5-bit position j has every bit
    of k (the zeta transform over subsets). Sobol's dimension 1 matrix is the Pascal matrix
    mod 2, and by Lucas's theorem reverse_bits32(sobol_dim1(i)) is exactly this of i: five
    steps instead of sampling.h's 32."""
    x ^= (x & U(0xAAAAAAAA)) >> U(1)
    x ^= (x & U(0xCCCCCCCC)) >> U(2)
    x ^= (x & U(0xF0F0F0F0)) >> U(4)
    x ^= (x & U(0xFF00FF00)) >> U(8)
    x ^= (x & U(0xFFFF0000)) >> U(16)
    return x


@numba.njit(inline="always")
def _sobol_owen_2d(index, seed_i, seed_x, seed_y):
    """sampling.h `sobol_owen_2d` for one point: (u0, u1) float64, the twin's values.
    Reversals that cancel are left out: nested_uniform_scramble(reverse_bits(i), s) is
    reverse(LK(i, s)), and reverse(sobol_dim1(i)) is _superset_parity(i)."""
    i = _reverse_bits32(_laine_karras(_reverse_bits32(index), seed_i))
    x = _reverse_bits32(_laine_karras(i, seed_x))
    y = _reverse_bits32(_laine_karras(_superset_parity(i), seed_y))
    return (x >> U(8)) * (1.0 / 16777216.0), (y >> U(8)) * (1.0 / 16777216.0)


# sin and cos of phi = 2 pi u: Cody-Waite reduction by pi/2 (q <= 4, so q * PIO2_HI is
# exact) and Taylor polynomials on [-pi/4, pi/4] (truncation < 1e-16). Within an ulp or two
# of libm's float64 values, so the float32 directions equal those of np.cos / np.sin (see
# tests/test_rtao_embree.py); unlike libm calls the loop below vectorises.
PIO2_HI = 1.57079632673412561417e+00
PIO2_LO = 6.07710050650619224932e-11
SIN_C1, SIN_C2, SIN_C3, SIN_C4, SIN_C5, SIN_C6, SIN_C7 = (
    -1.0 / 6, 1.0 / 120, -1.0 / 5040, 1.0 / 362880, -1.0 / 39916800, 1.0 / 6227020800,
    -1.0 / 1307674368000)
COS_C1, COS_C2, COS_C3, COS_C4, COS_C5, COS_C6, COS_C7, COS_C8 = (
    -1.0 / 2, 1.0 / 24, -1.0 / 720, 1.0 / 40320, -1.0 / 3628800, 1.0 / 479001600,
    -1.0 / 87178291200, 1.0 / 20922789888000)


@numba.njit(inline="always")
def _cos_sin(phi):
    q = np.floor(phi * (2.0 / np.pi) + 0.5)
    x = (phi - q * PIO2_HI) - q * PIO2_LO
    z = x * x
    s = x * (1.0 + z * (SIN_C1 + z * (SIN_C2 + z * (SIN_C3 + z * (SIN_C4 + z * (
        SIN_C5 + z * (SIN_C6 + z * SIN_C7)))))))
    c = 1.0 + z * (COS_C1 + z * (COS_C2 + z * (COS_C3 + z * (COS_C4 + z * (
        COS_C5 + z * (COS_C6 + z * (COS_C7 + z * COS_C8)))))))
    # quadrant k: cos(phi) = (c, -s, -c, s)[k], sin(phi) = (s, c, -s, -c)[k]; blended with
    # exact 0/1 and ±1 factors rather than branches, so that the caller's loop vectorises
    k = np.int64(q)
    odd = np.float64(k & 1)
    even = 1.0 - odd
    cos_sign = 1.0 - 2.0 * np.float64(((k + 1) >> 1) & 1)
    sin_sign = 1.0 - 2.0 * np.float64((k >> 1) & 1)
    return (even * c + odd * s) * cos_sign, (even * s + odd * c) * sin_sign


@numba.njit(nogil=True, cache=True)
def ao_rays(k0, k1, samples, cosine, far, origin, frame, geo_normal, pixel, seed_hash,
            tmin, out_origin, out_dir, out_dist):
    """Rays k0..k1 of a chunk (ray k: pixel k // samples, sample k % samples) into the
    first k1 - k0 rows of the out_ buffers, as float32 Embree rays.

    `pixel` holds the image index of each pixel and `seed_hash` is hash_u32(seed): the
    scramble seeds are sampling.h's (`pixel_seeds`). Per ray, in the order of the numpy
    twin: the point (sampling.h), the hemisphere mapping,
    ω = l.x t + l.y b + l.z n in float64, the reflection below the geometric plane
    (reference.rtao.reflect_below), float32; then the origin steps tmin along ω (embreex
    counts hits at t = 0, bvh.h only t > 0) and the range shortens by as much.

    Written so that LLVM vectorises the inner loop over a pixel's samples: per-pixel values
    hoisted, selects instead of branches, and flat 1-D outputs with constant strides (2-D
    indexing goes through run-time strides, which the vectoriser cannot interleave)."""
    two_pi = 2.0 * np.pi
    for p in range(k0 // samples, (k1 - 1) // samples + 1):
        s_begin = max(k0 - p * samples, 0)
        s_end = min(k1 - p * samples, samples)
        pixel_seed = _hash_combine(seed_hash, U(pixel[p]))
        seed_i = _hash_combine(pixel_seed, U(0x5BD1E995))
        seed_x = _hash_combine(pixel_seed, U(1))
        seed_y = _hash_combine(pixel_seed, U(2))
        tx, ty, tz = frame[p, 0], frame[p, 1], frame[p, 2]
        bx, by, bz = frame[p, 3], frame[p, 4], frame[p, 5]
        nx, ny, nz = frame[p, 6], frame[p, 7], frame[p, 8]
        gx, gy, gz = geo_normal[p, 0], geo_normal[p, 1], geo_normal[p, 2]
        ox, oy, oz = origin[p, 0], origin[p, 1], origin[p, 2]
        step = tmin[p]
        dist = far - step
        r0 = p * samples - k0 + s_begin
        n = s_end - s_begin
        od = out_dir.reshape(-1)[3 * r0:3 * (r0 + n)]
        oo = out_origin.reshape(-1)[3 * r0:3 * (r0 + n)]
        ot = out_dist[r0:r0 + n]
        for j in range(n):
            u0, u1 = _sobol_owen_2d(U(s_begin + j), seed_i, seed_x, seed_y)
            lz_c = np.sqrt(max(1.0 - u0, 0.0))
            rad_c = np.sqrt(u0)
            lz_u = 1.0 - u0
            rad_u = np.sqrt(max(1.0 - lz_u * lz_u, 0.0))
            rad = rad_c if cosine else rad_u
            lz = lz_c if cosine else lz_u
            cos_phi, sin_phi = _cos_sin(two_pi * u1)
            lx = rad * cos_phi
            ly = rad * sin_phi
            wx = lx * tx + ly * bx + lz * nx
            wy = lx * ty + ly * by + lz * ny
            wz = lx * tz + ly * bz + lz * nz
            d = wx * gx + wy * gy + wz * gz
            two_d = 2.0 * d if d < 0.0 else 0.0
            dx = np.float32(wx - two_d * gx)
            dy = np.float32(wy - two_d * gy)
            dz = np.float32(wz - two_d * gz)
            od[3 * j + 0] = dx
            od[3 * j + 1] = dy
            od[3 * j + 2] = dz
            oo[3 * j + 0] = ox + dx * step
            oo[3 * j + 1] = oy + dy * step
            oo[3 * j + 2] = oz + dz * step
            ot[j] = dist


@numba.njit(nogil=True, cache=True)
def count_unoccluded(k0, samples, hits, visible):
    """visible[pixel] += 1 for each ray k0 + r whose query answered 'not occluded' (-1)."""
    p = k0 // samples
    sample = k0 - p * samples
    for r in range(hits.shape[0]):
        if hits[r] < 0:
            visible[p] += 1.0
        sample += 1
        if sample == samples:
            sample = 0
            p += 1


@numba.njit(nogil=True, cache=True)
def _to_world(p_view, n_view, rot32, cam, rot64, p_out, n_out, d_out):
    """View → world for G-buffer points (float32) and normals (float64, unit), and the
    camera rays toward the points (d = p − camera, float32), as rtao.cl's `rtao_origins`."""
    for i in range(p_view.shape[0]):
        x, y, z = p_view[i, 0], p_view[i, 1], p_view[i, 2]
        nx, ny, nz = np.float64(n_view[i, 0]), np.float64(n_view[i, 1]), \
            np.float64(n_view[i, 2])
        for a in range(3):
            p_out[i, a] = rot32[a, 0] * x + rot32[a, 1] * y + rot32[a, 2] * z + cam[a]
            n_out[i, a] = rot64[a, 0] * nx + rot64[a, 1] * ny + rot64[a, 2] * nz
            d_out[i, a] = p_out[i, a] - cam[a]
        length = np.sqrt(n_out[i, 0] ** 2 + n_out[i, 1] ** 2 + n_out[i, 2] ** 2)
        length = max(length, 1e-30)
        for a in range(3):
            n_out[i, a] /= length


@numba.njit(nogil=True, cache=True)
def _offset_origins(p_view, p, n, prim, tfar, tri_mag, tri_normal, cam_mag, offset,
                    org_out, ng_out, tmin_out, frame_out):
    """Origins p + n · scale · ORIGIN_OFFSET (scale: |p|, |p_view| + |camera|, the hit
    triangle's vertices), the hit triangle's geometric normal (0 where the camera ray found
    none before t = 2), the t > 0 step |origin| · 2^-22, and the frame (t, b, n) of
    `reference.common.onb_frisvad` in its order of operations."""
    for i in range(p.shape[0]):
        x, y, z = n[i, 0], n[i, 1], n[i, 2]
        sgn = 1.0 if z >= 0 else -1.0
        a = -1.0 / (sgn + z)
        c = x * y * a
        frame_out[i, 0] = 1.0 + sgn * x * x * a
        frame_out[i, 1] = sgn * c
        frame_out[i, 2] = -sgn * x
        frame_out[i, 3] = c
        frame_out[i, 4] = sgn + y * y * a
        frame_out[i, 5] = -y
        frame_out[i, 6] = x
        frame_out[i, 7] = y
        frame_out[i, 8] = z
        scale = max(max(abs(p[i, 0]), abs(p[i, 1]), abs(p[i, 2])),
                    max(abs(p_view[i, 0]), abs(p_view[i, 1]), abs(p_view[i, 2])) + cam_mag)
        t = prim[i]
        hit = t >= 0 and tfar[i] < 2.0
        if hit:
            scale = max(scale, tri_mag[t])
        off = scale * offset
        big = np.float32(0.0)
        for a in range(3):
            org_out[i, a] = p[i, a] + np.float32(n[i, a] * off)
            ng_out[i, a] = tri_normal[t, a] if hit else 0.0
            big = max(big, abs(org_out[i, a]))
        tmin_out[i] = big * np.float32(2.0 ** -22)


def triangle_tables(scene):
    """Per triangle: the largest vertex magnitude (float32) and the unit face normal
    turned to the camera (float64, `reference.rtao.face_normals_toward`), cached per view."""
    def build():
        tris = scene.triangles()
        mag = np.abs(tris).reshape(-1, 9).max(1) if len(tris) else np.zeros(0, np.float32)
        cam = np.linalg.inv(scene.camera.view_matrix)[:3, 3].astype(np.float32)
        t64 = tris.astype(np.float64)
        ng = face_normals_toward(t64[:, 0], t64[:, 1], t64[:, 2], cam.astype(np.float64))
        if not len(tris):           # a gather target for pixels no triangle covers
            mag, ng = np.zeros(1, np.float32), np.zeros((1, 3))
        return np.ascontiguousarray(mag, np.float32), np.ascontiguousarray(ng)
    return scene.cached(("rtao_triangles", scene.camera.view_matrix.tobytes()), build)


def ray_origins(p_view: np.ndarray, n_view: np.ndarray, scene):
    """World-space origins offset along the normal, world shading normals, geometric
    normals, t > 0 steps and shading frames, as rtao.cl's `rtao_origins`: the offset scales with |p|,
    |p_view| + |camera| and the vertices of the triangle a camera ray through p hits; that
    triangle's face normal, turned to the camera, is the geometric normal (0 where the ray
    finds none). Chunks on a thread per core, like the AO rays."""
    from ..embree import chunked_map, embree_scene

    inv = np.linalg.inv(scene.camera.view_matrix)
    rot64 = np.ascontiguousarray(inv[:3, :3])
    rot32 = rot64.astype(np.float32)
    cam = np.ascontiguousarray(inv[:3, 3], np.float32)
    p_view = np.ascontiguousarray(p_view, np.float32)
    n_view = np.ascontiguousarray(n_view, np.float32)
    count = len(p_view)
    p = np.empty((count, 3), np.float32)
    n = np.empty((count, 3), np.float64)
    org = np.empty((count, 3), np.float32)
    ng = np.zeros((count, 3), np.float64)
    tmin = np.empty(count, np.float32)
    frame = np.empty((count, 9), np.float64)
    tri_mag, tri_normal = triangle_tables(scene)
    es = embree_scene(scene) if scene.triangle_count else None
    cam_mag = np.float32(np.abs(cam).max())

    def work(start, stop):
        m = stop - start
        d = np.empty((m, 3), np.float32)
        _to_world(p_view[start:stop], n_view[start:stop], rot32, cam, rot64, p[start:stop],
                  n[start:stop], d)
        if es is not None:
            hits = es.run(np.ascontiguousarray(np.broadcast_to(cam, d.shape)), d,
                          query="INTERSECT", output=1)
            prim, tfar = hits["primID"], hits["tfar"]
        else:
            prim, tfar = np.full(m, -1, np.int32), np.full(m, np.inf, np.float32)
        _offset_origins(p_view[start:stop], p[start:stop], n[start:stop], prim, tfar, tri_mag,
                        tri_normal, cam_mag, np.float32(_rtao.ORIGIN_OFFSET),
                        org[start:stop], ng[start:stop], tmin[start:stop], frame[start:stop])

    chunked_map(work, count)
    return org, n, ng, tmin, frame


@dataclass
class AORays:
    """Per-pixel ray state of one `ao.rtao_embree` run (P = foreground pixels): ray k is
    sample k % samples of pixel k // samples; `generate` writes rays k0..k1."""
    flat: np.ndarray            # (P,) int64 indices of the foreground pixels in the H*W image
    origin: np.ndarray          # (P, 3) float32 world-space offset origins
    frame: np.ndarray           # (P, 9) float64 tangent, bitangent, shading normal
    geo_normal: np.ndarray      # (P, 3) float64 unit geometric normal (0: none)
    seed_hash: np.uint64        # hash_u32(seed): pixel_seeds is hash_combine(it, pixel)
    tmin: np.ndarray            # (P,) float32 step along the ray (t > 0 convention)
    samples: int
    far: np.float32
    cosine: bool

    @property
    def count(self) -> int:
        return len(self.flat) * self.samples

    def generate(self, k0, k1, out_origin, out_dir, out_dist, pixels=slice(None)):
        """Rays k0..k1 (counted from the first pixel of `pixels`) into the out_ buffers."""
        ao_rays(k0, k1, self.samples, self.cosine, self.far, self.origin[pixels],
                self.frame[pixels], self.geo_normal[pixels], self.flat[pixels],
                self.seed_hash, self.tmin[pixels], out_origin, out_dir, out_dist)


def ao_ray_setup(scene, position, normal, depth, *, samples=256, max_distance=math.inf,
                 weighting="cosine", seed=0) -> AORays:
    """The rays of `rtao_embree` for a view-space G-buffer (H x W [x 3])."""
    flat = np.flatnonzero(np.isfinite(depth.reshape(-1)) & (depth.reshape(-1) > 0))
    org, n, ng, tmin, frame = ray_origins(position.reshape(-1, 3)[flat],
                                          normal.reshape(-1, 3)[flat], scene)
    with np.errstate(over="ignore"):
        seed_hash = np.uint64(hash_u32(np.uint32(seed & 0xFFFFFFFF)))
    return AORays(flat, org, frame, ng, seed_hash, tmin, samples,
                  np.float32(max_distance if math.isfinite(max_distance) else np.inf),
                  weighting == "cosine")


def rtao_embree(scene, position, normal, depth, *, samples=256, max_distance=math.inf,
                weighting="cosine", seed=0, progress=False):
    """AO and its standard error (H x W float32) by Embree, for a view-space G-buffer."""
    from ..embree import chunked_map, embree_scene

    es = embree_scene(scene)
    h, w = depth.shape
    rays = ao_ray_setup(scene, position, normal, depth, samples=samples,
                        max_distance=max_distance, weighting=weighting, seed=seed)
    flat = rays.flat
    visible = np.zeros(len(flat), np.float64)

    def work(start, stop):
        # the chunk's pixels; rays k = pixel * samples + sample, in blocks that fit in L2
        pixels = slice(start, stop)
        vis = visible[pixels]
        total = (stop - start) * samples
        block = min(RAYS_PER_QUERY, total)
        ray_o = np.empty((block, 3), np.float32)
        ray_d = np.empty((block, 3), np.float32)
        dist = np.empty(block, np.float32)
        for k0 in range(0, total, block):
            k1 = min(k0 + block, total)
            m = k1 - k0
            rays.generate(k0, k1, ray_o, ray_d, dist, pixels)
            hits = es.run(ray_o[:m], ray_d[:m], query="OCCLUDED", dists=dist[:m])
            count_unoccluded(k0, samples, hits, vis)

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
