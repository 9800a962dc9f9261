/* ssao.cl — Crytek/Chapman normal-oriented hemisphere SSAO (stage `ao.ssao`).
 *
 * For each pixel p (view-space position P, unit normal n, depth d = -P.z) the kernel takes
 * SAMPLES points of a tangent-space hemisphere kernel k_s (z >= 0, made on the host), rotates
 * them with a per-pixel noise vector r = noise[i % NOISE_SIZE][j % NOISE_SIZE] through the
 * Gram-Schmidt frame T = normalize(r - n(r.n)), B = n x T, N = n (Frisvad/Duff basis when r
 * is (nearly) parallel to n or zero), and places S = P + radius (T k.x + B k.y + N k.z).
 * S is projected to pixel (floor of its continuous coordinates); off-screen samples and
 * samples landing on background never occlude. Otherwise, with d_scene the depth there,
 *     occluded  = d_scene <= -S.z - bias
 *     weight    = smoothstep(0, 1, radius / |d - d_scene|)      (1 where d == d_scene)
 *     AO        = clamp(1 - sum(occluded * weight) / SAMPLES, 0, 1)       (accessibility)
 * Background pixels (depth +inf, or not > 0) get AO exactly 1.
 *
 * DEPTH_TEST_PLANE = 1 (param `depth_test: plane`, clao's addition to the seed) replaces the
 * tap's depth by the depth, along S's own view ray, of the tap pixel's tangent plane
 * (its position Q and normal m): d_scene = (m.Q) / (m.r) with r = S / -S.z, where the plane
 * faces the ray (m.r < 0) and d_scene > 0; else the tap's depth. On planar surfaces this is
 * exact, so a surface no longer occludes itself where its depth changes fast across a
 * pixel (grazing angles, low resolution) — the seed's nearest-pixel test does.
 *
 * Compile-time defines: SAMPLES (>= 1), NOISE_SIZE (>= 1), DEPTH_TEST_PLANE (0 or 1),
 * SSAO_LANES (8), CLAO_EPS and SSAO_GS_EPS (clao/constants.py), CLAO_PADDED_GRID (0: the
 * global size is exactly width x height; 1: it is padded, and work-items outside return).
 *
 * How it stays fast on every CPU: SIMD runs across the samples of one pixel, in explicit
 * float8 arithmetic (SSAO_LANES samples per chunk), and the tap depths are eight scalar
 * loads. The depth tap is a random access, so vectorising across pixels (PoCL's work-group
 * vectoriser) needs a gather instruction per tap; gathers are fast on some x86 cores and
 * an order of magnitude slower on others (Skylake-SP with the Gather Data Sampling
 * microcode, for one), which made the old pixel-vectorised kernel no faster than a naive
 * one there. Scalar loads cost the same everywhere. The frame and the sample table are
 * per-pixel scalar work; no OpenCL builtin is called on x86 CPU compilers (common.h).
 * GPUs run the float8 code as eight scalar lanes per thread.
 * Work-group: any 2-D shape (launched as 16x8). No local memory.
 *
 * Buffers (row-major, row 0 = top of the image):
 *   position  float[H*W*3]  view-space position, packed float3 (x y z)
 *   normal    float[H*W*3]  view-space unit normal facing the camera, packed float3
 *   depth     float[H*W]    -z of position; +inf at background
 *   samples   float[3*CHUNKS*SSAO_LANES]  the kernel points as three rows (all x, all y,
 *             all z), each padded to CHUNKS*SSAO_LANES with zeros (constant memory;
 *             CHUNKS = ceil(SAMPLES/SSAO_LANES); padding lanes are masked off)
 *   noise     float[NOISE_SIZE^2*3]   rotation vectors (z = 0), row-major [i % NS][j % NS]
 *   ao        float[H*W]    output accessibility in [0, 1]
 * Scalars: width, height; at = aspect * tan(fov_y/2), t = tan(fov_y/2) (projection);
 *          radius (world units, > 0), bias (world units, >= 0).
 */
#include "common.h"

#ifndef SAMPLES
#define SAMPLES 32
#endif
#ifndef NOISE_SIZE
#define NOISE_SIZE 4
#endif
#ifndef DEPTH_TEST_PLANE
#define DEPTH_TEST_PLANE 0
#endif
#ifndef CLAO_PADDED_GRID
#define CLAO_PADDED_GRID 1
#endif
#ifndef SSAO_LANES
#define SSAO_LANES 8
#endif
#ifndef SSAO_GS_EPS
#define SSAO_GS_EPS 1e-6f
#endif
#if SSAO_LANES != 8
#error "ssao.cl is written for SSAO_LANES = 8 (float8 chunks)"
#endif

#define CHUNKS ((SAMPLES + 7) / 8)
#define PADDED (CHUNKS * 8)

#if CLAO_CPU_MATH
#define TO_INT8(x) __builtin_convertvector((x), int8)
#else
#define TO_INT8(x) convert_int8(x)
#endif

/* Eight scalar loads a[idx.s0..s7] (the taps are random: no gather instruction). */
#define LOAD8(a, idx) ((float8)((a)[(idx).s0], (a)[(idx).s1], (a)[(idx).s2], (a)[(idx).s3], \
                                (a)[(idx).s4], (a)[(idx).s5], (a)[(idx).s6], (a)[(idx).s7]))

__kernel void ssao(__global const float* restrict position,
                   __global const float* restrict normal,
                   __global const float* restrict depth,
                   __constant float* samples,
                   __global const float* restrict noise,
                   __global float* restrict ao,
                   int width, int height, float at, float t,
                   float radius, float bias)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
#if CLAO_PADDED_GRID
    if (j >= width || i >= height) return;
#endif
    const int idx = i * width + j;

    const float d = depth[idx];
    const int fg = CLAO_FOREGROUND(d);

    const float px = position[3 * idx], py = position[3 * idx + 1], pz = position[3 * idx + 2];
    float nx, ny, nz;
    CLAO_SAFE_NORMALIZE3(normal[3 * idx], normal[3 * idx + 1], normal[3 * idx + 2],
                         0.0f, 0.0f, 1.0f, nx, ny, nz);
    const int ni = ((i % NOISE_SIZE) * NOISE_SIZE + (j % NOISE_SIZE)) * 3;
    const float rx = noise[ni], ry = noise[ni + 1], rz = noise[ni + 2];

    /* Frame: Gram-Schmidt T = normalize(r - n(r.n)), B = n x T where it is well defined,
     * else the Frisvad/Duff basis of n; both computed and selected. */
    const float rn = rx * nx + ry * ny + rz * nz;
    const float gx = rx - nx * rn, gy = ry - ny * rn, gz = rz - nz * rn;
    const float g2 = gx * gx + gy * gy + gz * gz;
    const int gs = (g2 > SSAO_GS_EPS * (rx * rx + ry * ry + rz * rz)) & (g2 > CLAO_EPS);
    float tx, ty, tz, bx, by, bz;
    {
        const float gi = CLAO_RSQRT(gs ? g2 : 1.0f);
        const float ax = gx * gi, ay = gy * gi, az = gz * gi;
        float fx, fy, fz, ex, ey, ez;
        CLAO_ONB_FRISVAD3(nx, ny, nz, fx, fy, fz, ex, ey, ez);
        tx = gs ? ax : fx; ty = gs ? ay : fy; tz = gs ? az : fz;
        bx = gs ? ny * az - nz * ay : ex;
        by = gs ? nz * ax - nx * az : ey;
        bz = gs ? nx * ay - ny * ax : ez;
    }
    /* S = P + radius (T k.x + B k.y + N k.z), with radius folded into the frame. */
    const float rtx = radius * tx, rty = radius * ty, rtz = radius * tz;
    const float rbx = radius * bx, rby = radius * by, rbz = radius * bz;
    const float rnx = radius * nx, rny = radius * ny, rnz = radius * nz;
    const float fw = (float)width, fh = (float)height;
    const float hw = 0.5f * fw, hh = 0.5f * fh, xs = hw / at, ys = hh / t;
    const int8 lane = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
    __constant float8* ks = (__constant float8*)samples;

    float8 occlusion = (float8)(0.0f);
#pragma unroll
    for (int c = 0; c < CHUNKS; ++c) {
        const float8 kx = ks[c], ky = ks[CHUNKS + c], kz = ks[2 * CHUNKS + c];
        const float8 sx = px + (rtx * kx + rbx * ky + rnx * kz);
        const float8 sy = py + (rty * kx + rby * ky + rny * kz);
        const float8 sz = pz + (rtz * kx + rbz * ky + rnz * kz);
        /* CLAO_PROJECT (common.h) with one reciprocal: x = (sx/(w at) + 1) W/2, etc. */
        const float8 w = -sz;
        const float8 iw = 1.0f / w;
        const float8 x = sx * iw * xs + hw;
        const float8 y = hh - sy * iw * ys;
        /* behind the camera (w <= 0) or off-screen: no tap (index 0, result masked) */
        const int8 on = (w > 0.0f) & (x >= 0.0f) & (x < fw) & (y >= 0.0f) & (y < fh)
                      & (lane + 8 * c < SAMPLES);
        const int8 sj0 = TO_INT8(on ? x : 0.0f);        /* floor: x >= 0 */
        const int8 si0 = TO_INT8(on ? y : 0.0f);
        const int8 sj = sj0 < width - 1 ? sj0 : width - 1;
        const int8 si = si0 < height - 1 ? si0 : height - 1;
        const int8 tap = si * width + sj;
        const float8 dtap = LOAD8(depth, tap);
#if DEPTH_TEST_PLANE
        const int8 t3 = 3 * tap, t3y = t3 + 1, t3z = t3 + 2;
        const float8 qx = LOAD8(position, t3), qy = LOAD8(position, t3y),
                     qz = LOAD8(position, t3z);
        const float8 mx = LOAD8(normal, t3), my = LOAD8(normal, t3y), mz = LOAD8(normal, t3z);
        const float8 mr = (mx * sx + my * sy) * iw - mz;   /* m.r, r = S / -S.z */
        const float8 lam = (mx * qx + my * qy + mz * qz) / mr;
        const int8 plane = (mr < -1e-6f) & (lam > 0.0f) & (lam < INFINITY);
        const float8 ds0 = (dtap < INFINITY) & plane ? lam : dtap;
#else
        const float8 ds0 = dtap;
#endif
        const float8 ds = on ? ds0 : INFINITY;
        /* occluded: on screen, not background, d_scene <= -S.z - bias */
        const int8 occ = CLAO_FOREGROUND(ds) & (ds <= w - bias);
        const float8 dd0 = d - ds;
        const float8 dd = CLAO_ABS(dd0);
        const float8 u = radius / dd;                   /* +inf where dd == 0: weight 1 */
        const float8 uc = CLAO_CLAMP01(u);
        const float8 wgt = CLAO_SMOOTHSTEP_OF_CLAMPED(uc);
        occlusion += occ ? wgt : 0.0f;
    }
    const float total = ((occlusion.s0 + occlusion.s1) + (occlusion.s2 + occlusion.s3))
                      + ((occlusion.s4 + occlusion.s5) + (occlusion.s6 + occlusion.s7));
    const float a = 1.0f - total / (float)SAMPLES;
    ao[idx] = fg ? CLAO_CLAMP01(a) : 1.0f;
}
