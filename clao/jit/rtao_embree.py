"""`ao.rtao_embree`'s compiled per-ray passes (numba): sampling.h's points (the twin's own
functions, `clao.reference.sampling`, compiled), the AO rays of a block, the count of
unoccluded ones, and the per-pixel pre-pass.

In a module of their own so that importing the stage (to list or validate it) does not
import numba; `clao.stages.rtao_embree` imports this where it runs.
"""
from __future__ import annotations

import numba
import numpy as np
from numba.extending import register_jitable

from ..reference import sampling as twin

# the loop over rays vectorises over a pixel's samples where there are enough of them
# (9 ns a ray on a 2 GHz AVX-512 core), else across pixels (18 ns: more loads a ray)
PIXEL_MAJOR_SAMPLES = 16

U = np.uint64


@numba.njit(inline="always")
def _sample_major(npix, nsamp):
    """Whether a block of npix pixels x nsamp samples is laid out sample-major."""
    return nsamp < PIXEL_MAJOR_SAMPLES and npix >= 8


# sampling.h's integer steps: the twin's own functions (`clao.reference.sampling`, written
# for numpy and numba alike), compiled where the passes below call them. numba's cache of
# this module is keyed on this file alone: after editing those functions, delete
# clao/jit/__pycache__ (tests/test_rtao_embree.py fails on stale compiled code).
for _step in (twin.reverse_bits32_64, twin.hash_u32_64, twin.hash_combine_64,
              twin.laine_karras_64, twin.superset_parity_64, twin.scramble_seeds_64,
              twin.sobol_owen_point_64):
    register_jitable(inline="always")(_step)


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


@numba.njit(inline="always")
def _ray(sample, cosine, far, ox, oy, oz, tx, ty, tz, bx, by, bz, nx, ny, nz, gx, gy, gz,
         seed_i, seed_x, seed_y, step):
    """Ray `sample` of a pixel (origin o, frame t, b, n, geometric normal g, scramble seeds,
    t > 0 step) as float32 (direction, origin, range).

    In the order of the numpy twin: the point (sampling.h), the hemisphere mapping,
    ω = l.x t + l.y b + l.z n in float64, the reflection below the geometric plane
    (reference.sampling.reflect_below_geometric: d = ω·n_g summed x, y, z; where d < 0,
    ω − (2d) n_g, as rtao.cl), float32; then the origin steps `step` along ω (embreex
    counts hits at t = 0, bvh.h only t > 0) and the range shortens by as much. Scalars in
    and out, selects rather than branches: the callers' loops vectorise."""
    u0, u1 = twin.sobol_owen_point_64(U(sample), seed_i, seed_x, seed_y)
    lz_c = np.sqrt(max(1.0 - u0, 0.0))
    rad_c = np.sqrt(u0)
    lz_u = 1.0 - u0
    rad_u = np.sqrt(max(1.0 - lz_u * lz_u, 0.0))
    rad = rad_c if cosine else rad_u
    lz = lz_c if cosine else lz_u
    cos_phi, sin_phi = _cos_sin(2.0 * np.pi * u1)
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
    return dx, dy, dz, ox + dx * step, oy + dy * step, oz + dz * step, far - step


@numba.njit(nogil=True, cache=True)
def ao_rays(p0, p1, s0, s1, cosine, far, origin, frame, geo_normal, seeds, tmin,
            out_origin, out_dir, out_dist):
    """Samples s0..s1 of pixels p0..p1 into the flat out_ buffers, as float32 Embree rays,
    sample-major (row (s − s0)·(p1 − p0) + (p − p0)) where the block has few samples a
    pixel (`_sample_major`), else pixel-major (row (p − p0)·(s1 − s0) + (s − s0)).

    Per-pixel inputs are transposed (`AORays`: origin 3 x P, frame 9 x P, geo_normal 3 x P,
    seeds 3 x P) and taken apart into 1-D rows here, so that the loop over pixels loads
    them contiguously and vectorises (interleaved loads of stride 9 do not, nor 2-D
    indexing with run-time strides, nor arrays handed to a function inside the loop, which
    costs reference-count calls). With many samples a pixel, the inner loop runs over
    samples instead, the pixel's values held in registers."""
    # rows of the block's pixels, indexed from 0 in the loops: an index LLVM can prove
    # non-negative needs no wrap-around select, so the array bounds are known
    ox, oy, oz = origin[0, p0:p1], origin[1, p0:p1], origin[2, p0:p1]
    tx, ty, tz = frame[0, p0:p1], frame[1, p0:p1], frame[2, p0:p1]
    bx, by, bz = frame[3, p0:p1], frame[4, p0:p1], frame[5, p0:p1]
    nx, ny, nz = frame[6, p0:p1], frame[7, p0:p1], frame[8, p0:p1]
    gx, gy, gz = geo_normal[0, p0:p1], geo_normal[1, p0:p1], geo_normal[2, p0:p1]
    sdi, sdx, sdy = seeds[0, p0:p1], seeds[1, p0:p1], seeds[2, p0:p1]
    steps = tmin[p0:p1]
    npix = p1 - p0
    if _sample_major(npix, s1 - s0):
        for s in range(s0, s1):
            row = (s - s0) * npix
            od = out_dir[3 * row:3 * (row + npix)]
            oo = out_origin[3 * row:3 * (row + npix)]
            ot = out_dist[row:row + npix]
            for q in range(npix):
                dx, dy, dz, qx, qy, qz, dist = _ray(
                    s, cosine, far, ox[q], oy[q], oz[q], tx[q], ty[q], tz[q], bx[q], by[q],
                    bz[q], nx[q], ny[q], nz[q], gx[q], gy[q], gz[q], sdi[q], sdx[q], sdy[q],
                    steps[q])
                od[3 * q], od[3 * q + 1], od[3 * q + 2] = dx, dy, dz
                oo[3 * q], oo[3 * q + 1], oo[3 * q + 2] = qx, qy, qz
                ot[q] = dist
    else:
        for q in range(npix):
            # per-pixel values as scalars: the sample loop keeps them in registers
            pox, poy, poz, ptx, pty, ptz = ox[q], oy[q], oz[q], tx[q], ty[q], tz[q]
            pbx, pby, pbz, pnx, pny, pnz = bx[q], by[q], bz[q], nx[q], ny[q], nz[q]
            pgx, pgy, pgz, psi, psx, psy = gx[q], gy[q], gz[q], sdi[q], sdx[q], sdy[q]
            step = steps[q]
            row = q * (s1 - s0)
            od = out_dir[3 * row:3 * (row + s1 - s0)]
            oo = out_origin[3 * row:3 * (row + s1 - s0)]
            ot = out_dist[row:row + s1 - s0]
            for j in range(s1 - s0):
                dx, dy, dz, qx, qy, qz, dist = _ray(
                    s0 + j, cosine, far, pox, poy, poz, ptx, pty, ptz, pbx, pby, pbz, pnx,
                    pny, pnz, pgx, pgy, pgz, psi, psx, psy, step)
                od[3 * j], od[3 * j + 1], od[3 * j + 2] = dx, dy, dz
                oo[3 * j], oo[3 * j + 1], oo[3 * j + 2] = qx, qy, qz
                ot[j] = dist


@numba.njit(nogil=True, cache=True)
def count_unoccluded(p0, p1, s0, s1, hits, visible):
    """visible[p] += 1 for each ray of the block (in `ao_rays`' order) that the query
    answered 'not occluded' (-1)."""
    npix, nsamp = p1 - p0, s1 - s0
    sample_major = _sample_major(npix, nsamp)
    for q in range(npix):
        count = 0.0
        for j in range(nsamp):
            r = j * npix + q if sample_major else q * nsamp + j
            if hits[r] < 0:
                count += 1.0
        visible[p0 + q] += count


@numba.njit(nogil=True, cache=True)
def count_weighted(p0, p1, s0, s1, prim, tfar, tmin, mul, add, visible):
    """With the falloff (`falloff: true`): visible[p] += 1 - w(t) for each ray of the block
    (in `ao_rays`' order), t the closest hit's distance from the surface (the origin's
    step tmin[p] plus Embree's tfar) and w(t) = clamp01(t mul + add); + 1 for a miss."""
    npix, nsamp = p1 - p0, s1 - s0
    sample_major = _sample_major(npix, nsamp)
    for q in range(npix):
        count = 0.0
        step = np.float64(tmin[p0 + q])
        for j in range(nsamp):
            r = j * npix + q if sample_major else q * nsamp + j
            if prim[r] < 0:
                count += 1.0
            else:
                wt = (step + tfar[r]) * mul + add
                count += 1.0 - (0.0 if wt <= 0.0 else (1.0 if wt >= 1.0 else wt))
        visible[p0 + q] += count


@numba.njit(nogil=True, cache=True)
def to_world(position, normal, pixels, rot32, cam, rot64, p_out, n_out, d_out):
    """View → world for the G-buffer points (float32) and normals (float64, unit) of image
    pixels `pixels` (position, normal: H*W x 3), and the camera rays toward the points
    (d = p − camera, float32), as rtao.cl's `rtao_origins`."""
    for i in range(pixels.shape[0]):
        c = pixels[i]
        x, y, z = position[c, 0], position[c, 1], position[c, 2]
        nx, ny, nz = np.float64(normal[c, 0]), np.float64(normal[c, 1]), \
            np.float64(normal[c, 2])
        for k in range(3):
            # rot·p as fused multiply-adds, each rounded once to float32 (a float32
            # product is exact in float64), then + camera: the float32 matmul this
            # replaces did the same
            acc = np.float32(np.float64(rot32[k, 0]) * x)
            acc = np.float32(np.float64(rot32[k, 1]) * y + acc)
            acc = np.float32(np.float64(rot32[k, 2]) * z + acc)
            p_out[i, k] = acc + cam[k]
            n_out[i, k] = rot64[k, 0] * nx + rot64[k, 1] * ny + rot64[k, 2] * nz
            d_out[i, k] = p_out[i, k] - cam[k]
        length = np.sqrt(n_out[i, 0] ** 2 + n_out[i, 1] ** 2 + n_out[i, 2] ** 2)
        length = max(length, 1e-30)
        for k in range(3):
            n_out[i, k] /= length


@numba.njit(nogil=True, cache=True)
def offset_origins(position, pixels, p, n, prim, tri_mag, tri_normal, cam, cam_mag, offset,
                    org_out, ng_out, tmin_out, frame_out):
    """Origins p + n · scale · ORIGIN_OFFSET (scale: |p|, |p_view| + |camera|, the hit
    triangle's vertices); the geometric normal: the hit triangle's unit face normal turned
    to the camera side of the origin (g·(camera − origin) < 0: −g), or the shading normal
    where the camera ray found no triangle before t = 2 (prim −1) or it is degenerate, as
    rtao.cl's `geometric_normal`; the t > 0 step |origin| · 2^-22; and the frame (t, b, n)
    of `reference.common.onb_frisvad` in its order of operations. Outputs are transposed
    (component-major: org_out 3 x P, ng_out 3 x P, frame_out 9 x P), as `ao_rays` reads them."""
    for i in range(p.shape[0]):
        x, y, z = n[i, 0], n[i, 1], n[i, 2]
        sgn = 1.0 if z >= 0 else -1.0
        a = -1.0 / (sgn + z)
        c = x * y * a
        frame_out[0, i] = 1.0 + sgn * x * x * a
        frame_out[1, i] = sgn * c
        frame_out[2, i] = -sgn * x
        frame_out[3, i] = c
        frame_out[4, i] = sgn + y * y * a
        frame_out[5, i] = -y
        frame_out[6, i] = x
        frame_out[7, i] = y
        frame_out[8, i] = z
        px = pixels[i]
        scale = max(max(abs(p[i, 0]), abs(p[i, 1]), abs(p[i, 2])),
                    max(abs(position[px, 0]), abs(position[px, 1]), abs(position[px, 2]))
                    + cam_mag)
        t = prim[i]
        if t >= 0:
            scale = max(scale, tri_mag[t])
        off = scale * offset
        big = np.float32(0.0)
        side = 0.0
        for k in range(3):
            o = p[i, k] + np.float32(n[i, k] * off)
            org_out[k, i] = o
            big = max(big, abs(o))
            if t >= 0:
                side += tri_normal[t, k] * (np.float64(cam[k]) - np.float64(o))
        tmin_out[i] = big * np.float32(2.0 ** -22)
        usable = t >= 0 and (tri_normal[t, 0] ** 2 + tri_normal[t, 1] ** 2
                             + tri_normal[t, 2] ** 2) > 0.5
        for k in range(3):
            if not usable:
                ng_out[k, i] = n[i, k]
            elif side < 0.0:
                ng_out[k, i] = -tri_normal[t, k]
            else:
                ng_out[k, i] = tri_normal[t, k]


@numba.njit(nogil=True, cache=True)
def finish(pixels, visible, samples, ao, err):
    """AO = visible / samples at the pixels (ao, err preset to the background's 1 and 0),
    and its binomial standard error sqrt(a(1 − a)/(N − 1)) (1 for a single sample)."""
    for i in range(pixels.shape[0]):
        a = min(max(visible[i] / samples, 0.0), 1.0)
        ao[pixels[i]] = a
        err[pixels[i]] = np.sqrt(a * (1 - a) / (samples - 1)) if samples > 1 else 1.0


@numba.njit(nogil=True, cache=True)
def pixel_scramble_seeds(pixel, seed_hash, out):
    """sampling.h's per-pixel seeds of sobol_owen_2d (index, x, y scrambles) for image
    pixels `pixel`, into out (3 x P); seed_hash is hash_u32(seed), so pixel_seed =
    hash_combine(it, pixel). 1-D rows in the loop, so that it vectorises."""
    seed_i, seed_x, seed_y = out[0], out[1], out[2]
    for i in range(pixel.shape[0]):
        seed_i[i], seed_x[i], seed_y[i] = twin.scramble_seeds_64(
            twin.hash_combine_64(seed_hash, U(pixel[i])))
