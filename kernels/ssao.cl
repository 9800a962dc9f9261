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
 * Compile-time defines: SAMPLES (>= 1), NOISE_SIZE (>= 1), DEPTH_TEST_PLANE (0 or 1);
 * from clao/constants.py: CLAO_EPS, SSAO_GS_EPS, SSAO_PIXELS_PER_ITEM (8).
 *
 * Work-items: each one shades SSAO_PIXELS_PER_ITEM = 8 neighbouring pixels of one row,
 * (i, 8x .. 8x+7) for global id (x, i), in explicit float8 arithmetic; lanes past the right
 * edge work on the edge pixel and are not stored. The global size is (ceil(W/8), H) padded
 * up to the work-group (launched as 16x8), and every work-item bounds-checks. No local memory.
 *
 * Why explicit SIMD, and why this way: the depth tap is a random access. Vectorising one
 * pixel per work-item across a work-group (PoCL's work-group vectoriser) turns every tap
 * into a gather instruction, and x86 gathers are fast on some cores and an order of
 * magnitude slower on others (Skylake-SP with the Gather Data Sampling microcode, for one);
 * the old kernel was no faster than a naive one there. Here the taps are eight scalar loads
 * each, which cost the same on every CPU, and all arithmetic runs on float8 across the 8
 * pixels, so nothing depends on the compiler's choice of vectorisation. The sample table is
 * read as uniform scalars. No OpenCL builtin is called on x86 CPU compilers (common.h); GPUs
 * run each float8 as eight scalar lanes of one thread.
 *
 * Buffers (row-major, row 0 = top of the image):
 *   position  float[H*W*3]  view-space position, packed float3 (x y z)
 *   normal    float[H*W*3]  view-space unit normal facing the camera, packed float3
 *   depth     float[H*W]    -z of position; +inf at background
 *   samples   float[SAMPLES*3]        tangent-space kernel points, packed float3 (constant)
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
#ifndef SSAO_GS_EPS
#define SSAO_GS_EPS 1e-6f
#endif
#ifndef SSAO_PIXELS_PER_ITEM
#define SSAO_PIXELS_PER_ITEM 8
#endif
#if SSAO_PIXELS_PER_ITEM != 8
#error "ssao.cl is written for SSAO_PIXELS_PER_ITEM = 8 (float8 lanes)"
#endif

#if CLAO_CPU_MATH
#define TO_INT8(x) __builtin_convertvector((x), int8)
/* 1/sqrt per lane exactly as CLAO_RSQRT (no call into PoCL's library) */
#define RSQRT8(x) (1.0f / (float8)(__builtin_sqrtf((x).s0), __builtin_sqrtf((x).s1),        \
                                   __builtin_sqrtf((x).s2), __builtin_sqrtf((x).s3),        \
                                   __builtin_sqrtf((x).s4), __builtin_sqrtf((x).s5),        \
                                   __builtin_sqrtf((x).s6), __builtin_sqrtf((x).s7)))
#else
#define TO_INT8(x) convert_int8(x)
#define RSQRT8(x) rsqrt(x)
#endif

/* Eight scalar loads a[idx.s0..s7]: random taps without a gather instruction. */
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
    const int j0 = 8 * (int)get_global_id(0);
    const int i = get_global_id(1);
    if (j0 >= width || i >= height) return;
    const int8 lane = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
    const int8 jv = j0 + lane;
    const int8 valid = jv < width;
    const int8 jc = valid ? jv : width - 1;
    const int8 idx = i * width + jc;                    /* lanes past the edge: edge pixel */
    const int8 i3 = 3 * idx, i3y = i3 + 1, i3z = i3 + 2;

    const float8 d = LOAD8(depth, idx);
    const int8 fg = CLAO_FOREGROUND(d);
    const float8 px = LOAD8(position, i3), py = LOAD8(position, i3y), pz = LOAD8(position, i3z);
    float8 nx, ny, nz;
    CLAO_SAFE_NORMALIZE3_T(float8, int8, RSQRT8, LOAD8(normal, i3), LOAD8(normal, i3y),
                           LOAD8(normal, i3z), 0.0f, 0.0f, 1.0f, nx, ny, nz);
    const int8 ni = ((i % NOISE_SIZE) * NOISE_SIZE + (jc % NOISE_SIZE)) * 3;
    const float8 rx = LOAD8(noise, ni), ry = LOAD8(noise, ni + 1), rz = LOAD8(noise, ni + 2);

    /* Frame: Gram-Schmidt T = normalize(r - n(r.n)), B = n x T where it is well defined,
     * else the Frisvad/Duff basis of n; both computed and selected. */
    const float8 rn = rx * nx + ry * ny + rz * nz;
    const float8 gx = rx - nx * rn, gy = ry - ny * rn, gz = rz - nz * rn;
    const float8 g2 = gx * gx + gy * gy + gz * gz;
    const int8 gs = (g2 > SSAO_GS_EPS * (rx * rx + ry * ry + rz * rz)) & (g2 > CLAO_EPS);
    float8 tx, ty, tz, bx, by, bz;
    {
        const float8 gi = RSQRT8(gs ? g2 : 1.0f);
        const float8 ax = gx * gi, ay = gy * gi, az = gz * gi;
        float8 fx, fy, fz, ex, ey, ez;
        CLAO_ONB_FRISVAD3_T(float8, nx, ny, nz, fx, fy, fz, ex, ey, ez);
        tx = gs ? ax : fx; ty = gs ? ay : fy; tz = gs ? az : fz;
        bx = gs ? ny * az - nz * ay : ex;
        by = gs ? nz * ax - nx * az : ey;
        bz = gs ? nx * ay - ny * ax : ez;
    }
    /* S = P + radius (T k.x + B k.y + N k.z), with radius folded into the frame. */
    const float8 rtx = radius * tx, rty = radius * ty, rtz = radius * tz;
    const float8 rbx = radius * bx, rby = radius * by, rbz = radius * bz;
    const float8 rnx = radius * nx, rny = radius * ny, rnz = radius * nz;
    const float fw = (float)width, fh = (float)height;
    float hw, hh, xs, ys;
    CLAO_PROJECTION_CONSTANTS(fw, fh, at, t, hw, hh, xs, ys);

    float8 occlusion = (float8)(0.0f);
#pragma unroll
    for (int s = 0; s < SAMPLES; ++s) {
        const float kx = samples[3 * s], ky = samples[3 * s + 1], kz = samples[3 * s + 2];
        const float8 sx = px + (rtx * kx + rbx * ky + rnx * kz);
        const float8 sy = py + (rty * kx + rby * ky + rny * kz);
        const float8 sz = pz + (rtz * kx + rbz * ky + rnz * kz);
        /* behind the camera (w <= 0) or off-screen: no tap (index 0, result masked) */
        float8 x, y, w, iw;
        CLAO_PROJECT(sx, sy, sz, hw, hh, xs, ys, x, y, w, iw);
        const int8 on = (w > 0.0f) & (x >= 0.0f) & (x < fw) & (y >= 0.0f) & (y < fh);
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
        const float8 ds = on ? ds0 : INFINITY;          /* no tap: never occludes */
        const int8 occ = CLAO_FOREGROUND(ds) & (ds <= w - bias);
        const float8 dd0 = d - ds;
        const float8 dd = CLAO_ABS(dd0);
        const float8 u = radius / dd;                   /* +inf where dd == 0: weight 1 */
        const float8 uc = CLAO_CLAMP01(u);
        const float8 wgt = CLAO_SMOOTHSTEP_OF_CLAMPED(uc);
        occlusion += occ ? wgt : 0.0f;
    }
    const float8 a = 1.0f - occlusion / (float)SAMPLES;
    const float8 res = fg ? CLAO_CLAMP01(a) : 1.0f;
    const int o = i * width + j0;
    if (j0 + 8 <= width) {
        ao[o] = res.s0; ao[o + 1] = res.s1; ao[o + 2] = res.s2; ao[o + 3] = res.s3;
        ao[o + 4] = res.s4; ao[o + 5] = res.s5; ao[o + 6] = res.s6; ao[o + 7] = res.s7;
    } else {
        const int n = width - j0;
        ao[o] = res.s0;
        if (n > 1) ao[o + 1] = res.s1;
        if (n > 2) ao[o + 2] = res.s2;
        if (n > 3) ao[o + 3] = res.s3;
        if (n > 4) ao[o + 4] = res.s4;
        if (n > 5) ao[o + 5] = res.s5;
        if (n > 6) ao[o + 6] = res.s6;
    }
}
