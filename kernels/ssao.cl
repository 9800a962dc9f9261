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
 * Compile-time defines: SAMPLES (>= 1), NOISE_SIZE (>= 1), DEPTH_TEST_PLANE (0 or 1).
 *
 * Written for PoCL's CPU work-group vectoriser as well as GPUs: the sample loop has a
 * compile-time trip count and is unrolled, and each work-item runs straight-line code (the
 * frame's two cases, the off-screen / background / range tests and the background pixel
 * are all computed and selected; the depth tap is a masked load at a clamped index). No
 * OpenCL builtin is called on x86 CPU compilers (PoCL's CPU builtins are out-of-line calls
 * that stop the vectoriser): 1/sqrt is clang's __builtin_sqrtf and a division there, rsqrt
 * elsewhere (GPUs); min, fabs, clamp, dot, cross and vload3 are spelt out.
 * Work-group: any 2-D shape (launched as LOCAL_2D = 16x8); the global size is padded to it,
 * so every kernel bounds-checks (x = column j < width, y = row i < height). No local memory.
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
/* Gram-Schmidt is used while |r - n(r.n)|^2 > SSAO_GS_EPS * |r|^2 (the reference matches). */
#define SSAO_GS_EPS 1e-6f

/* 1/sqrt(x): exact sqrt and a division on x86 CPU OpenCL (a builtin-free instruction there),
 * the rsqrt builtin elsewhere. */
#if defined(__clang__) && (defined(__x86_64__) || defined(__i386__))
#define SS_RSQRT(x) (1.0f / __builtin_sqrtf(x))
#else
#define SS_RSQRT(x) rsqrt(x)
#endif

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
    if (j >= width || i >= height) return;
    const int idx = i * width + j;

    const float d = depth[idx];
    const int fg = (d < INFINITY) & (d > 0.0f);         /* !is_background(d) */

    const float px = position[3 * idx], py = position[3 * idx + 1], pz = position[3 * idx + 2];
    float nx = normal[3 * idx], ny = normal[3 * idx + 1], nz = normal[3 * idx + 2];
    {   /* n = safe_normalize(n, +z) */
        const float l2 = nx * nx + ny * ny + nz * nz;
        const int ok = (l2 > CLAO_EPS) & (l2 < INFINITY);
        const float s = SS_RSQRT(ok ? l2 : 1.0f);
        nx = ok ? nx * s : 0.0f;
        ny = ok ? ny * s : 0.0f;
        nz = ok ? nz * s : 1.0f;
    }
    const int ni = ((i % NOISE_SIZE) * NOISE_SIZE + (j % NOISE_SIZE)) * 3;
    const float rx = noise[ni], ry = noise[ni + 1], rz = noise[ni + 2];

    /* Frame: Gram-Schmidt T = normalize(r - n(r.n)), B = n x T where it is well defined,
     * else onb_frisvad(n) (common.h), both computed and selected. */
    const float rn = rx * nx + ry * ny + rz * nz;
    const float gx = rx - nx * rn, gy = ry - ny * rn, gz = rz - nz * rn;
    const float g2 = gx * gx + gy * gy + gz * gz;
    const int gs = (g2 > SSAO_GS_EPS * (rx * rx + ry * ry + rz * rz)) & (g2 > CLAO_EPS);
    float tx, ty, tz, bx, by, bz;
    {
        const float gi = SS_RSQRT(gs ? g2 : 1.0f);
        const float ax = gx * gi, ay = gy * gi, az = gz * gi;
        const float sg = nz >= 0.0f ? 1.0f : -1.0f;
        const float a = -1.0f / (sg + nz);
        const float c = nx * ny * a;
        tx = gs ? ax : 1.0f + sg * nx * nx * a;
        ty = gs ? ay : sg * c;
        tz = gs ? az : -sg * nx;
        bx = gs ? ny * az - nz * ay : c;
        by = gs ? nz * ax - nx * az : sg + ny * ny * a;
        bz = gs ? nx * ay - ny * ax : -ny;
    }
    /* S = P + radius (T k.x + B k.y + N k.z), with radius folded into the frame. */
    const float rtx = radius * tx, rty = radius * ty, rtz = radius * tz;
    const float rbx = radius * bx, rby = radius * by, rbz = radius * bz;
    const float rnx = radius * nx, rny = radius * ny, rnz = radius * nz;
    const float fw = (float)width, fh = (float)height;

    float occlusion = 0.0f;
#if SAMPLES <= 64
#pragma unroll
#endif
    for (int s = 0; s < SAMPLES; ++s) {
        const float kx = samples[3 * s], ky = samples[3 * s + 1], kz = samples[3 * s + 2];
        const float sx = px + (rtx * kx + rbx * ky + rnx * kz);
        const float sy = py + (rty * kx + rby * ky + rny * kz);
        const float sz = pz + (rtz * kx + rbz * ky + rnz * kz);
        /* project_to_pixel (common.h); behind the camera (w <= 0) is off-screen */
        const float w = -sz;
        const float x = (sx / (w * at) + 1.0f) * 0.5f * fw;
        const float y = (1.0f - sy / (w * t)) * 0.5f * fh;
        const int on = (w > 0.0f) & (x >= 0.0f) & (x < fw) & (y >= 0.0f) & (y < fh);
        const int sj0 = (int)(on ? x : 0.0f);           /* floor: x >= 0 */
        const int si0 = (int)(on ? y : 0.0f);
        const int sj = sj0 < width - 1 ? sj0 : width - 1;
        const int si = si0 < height - 1 ? si0 : height - 1;
        const int tap = si * width + sj;
#if DEPTH_TEST_PLANE
        const float dtap = on ? depth[tap] : INFINITY;   /* masked loads */
        const float qx = position[3 * tap], qy = position[3 * tap + 1], qz = position[3 * tap + 2];
        const float mx = normal[3 * tap], my = normal[3 * tap + 1], mz = normal[3 * tap + 2];
        const float iw = 1.0f / w;                      /* r = S / -S.z, r.z = -1 */
        const float mr = (mx * sx + my * sy) * iw - mz;
        const float lam = (mx * qx + my * qy + mz * qz) / mr;
        const int plane = (mr < -1e-6f) & (lam > 0.0f) & (lam < INFINITY);
        const float ds = (dtap < INFINITY) & plane ? lam : dtap;
#else
        const float ds = on ? depth[tap] : INFINITY;    /* masked load */
#endif
        /* occluded: on screen, not background, d_scene <= -S.z - bias */
        const int occ = (ds < INFINITY) & (ds > 0.0f) & (ds <= w - bias);
        const float dd0 = d - ds;
        const float dd = dd0 < 0.0f ? -dd0 : dd0;
        const float u0 = radius / dd;                   /* > 0 where dd > 0 */
        const float u = u0 < 1.0f ? u0 : 1.0f;
        const float wgt = dd > 0.0f ? u * u * (3.0f - 2.0f * u) : 1.0f;
        occlusion += occ ? wgt : 0.0f;
    }
    const float a = 1.0f - occlusion / (float)SAMPLES;
    ao[idx] = fg ? (a > 0.0f ? (a < 1.0f ? a : 1.0f) : 0.0f) : 1.0f;
}
