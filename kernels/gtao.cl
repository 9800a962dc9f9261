/* gtao.cl — ground-truth ambient occlusion (Jimenez et al. 2016), stage `ao.gtao`.
 *
 * Per pixel p (view-space position P, unit normal n, depth d) with V = -P/|P|:
 * SLICES slices with azimuths psi_s = pi (s + xi)/SLICES about V (slice 0 from noise.h's
 * table, the others rotated by pi/SLICES; uniform in azimuth about V in the basis of
 * projection.h, so off-axis pixels are not biased), o_s = cos psi e1 + sin psi e2.
 * Along each slice's screen direction, STEPS taps per side (horizon.h, XeGTAO's squared
 * distribution plus 1.3 px, up to the extent radius f/(d - radius) pixels: the search reaches
 * occluders nearer the camera than P) give the horizons h1 <= 0 <= h2 from V, starting at
 * the normal's half-circle edges (so h1 >= g - pi/2, h2 <= g + pi/2). Taps farther than
 * `radius` from P never occlude; FALLOFF blends nearer ones towards the edge as XeGTAO does
 * (falloff_mul, falloff_add; 0 and 1 for a hard cut). Then
 *     a_hat = F(h1) + F(h2),  F(h) = 1/4 [-cos(2h - g) + cos g + 2 h sin g]
 *     AO = clamp((1/SLICES) sum_s |n_p| a_hat, 0, 1)
 * MULTIBOUNCE = 1 applies Jimenez's cubic fit with the albedo's luminance a:
 *     AO' = max(AO, ((AO x + y) AO + z) AO), x = 2.0404a - 0.3324, y = -4.7951a + 0.6417,
 *     z = 2.7552a + 0.6903.
 * Background pixels (depth +inf or not > 0) get exactly 1.
 * BENT_NORMAL = 1 also writes the bent normal (Jimenez 2016; XeGTAO's COMPUTE_BENT_NORMALS):
 * per slice the cosine-weighted mean direction of the visible arc [h1, h2],
 *     |n_p| int_{h1}^{h2} (cos t V + sin t o) cos(t - g) |sin t| dt
 * in closed form (horizon.h's SLICE_BENT_V/O), summed over slices and normalised; n where the
 * sum is ~0, 0 at background. On an open plane it is n. With BENT_NORMAL = 0 the ao code is
 * unchanged.
 *
 * Compile-time defines: SLICES, STEPS (>= 1), FALLOFF (0/1, documents the hard cut),
 * MULTIBOUNCE (0/1), BENT_NORMAL (0/1). The loops have compile-time trip counts; no OpenCL
 * builtin is called on x86 CPU compilers (acos and sqrt via horizon.h / projection.h), so
 * PoCL vectorises across work-items. Work-group: any 2-D shape (LOCAL_2D = 16x8); the
 * global size is padded, so the kernel bounds-checks (x = column j < width, y = row
 * i < height). No local memory.
 *
 * Buffers (row-major, row 0 = top):
 *   position float[H*W*3], normal float[H*W*3] (packed float3, view space), depth float[H*W]
 *   albedo   float[H*W*3] (read only with MULTIBOUNCE; any buffer otherwise)
 *   dirs     float[64*64*2] (slice 0 of noise.h's table), jitter float[64*64] (noise.h)
 *   ao       float[H*W] out
 *   bent     float[H*W*3] out (packed float3, view space; written only with BENT_NORMAL)
 * Scalars: width, height, at = aspect tan(fov/2), t = tan(fov/2), radius (world units),
 *   rot_c, rot_s = cos, sin of pi/SLICES (the step between slices),
 *   falloff_mul, falloff_add.
 */
#include "common.h"
#include "projection.h"
#include "noise.h"
#include "horizon.h"

#ifndef CLAMP_ABOVE
#define CLAMP_ABOVE 1      /* 0: AO above 1 kept (one slice's estimate), for accumulation */
#endif
#ifndef SLICES
#define SLICES 3
#endif
#ifndef STEPS
#define STEPS 3
#endif
#ifndef FALLOFF
#define FALLOFF 1
#endif
#ifndef MULTIBOUNCE
#define MULTIBOUNCE 0
#endif
#ifndef BENT_NORMAL
#define BENT_NORMAL 0
#endif
#define GTAO_MIN_PX 1.3f

__kernel void gtao(__global const float* restrict position,
                   __global const float* restrict normal,
                   __global const float* restrict depth,
                   __global const float* restrict albedo,
                   __global const float* restrict dirs,
                   __global const float* restrict jitter,
                   __global float* restrict ao,
                   __global float* restrict bent,
                   int width, int height, float at, float t, float radius,
                   float rot_c, float rot_s,
                   float falloff_mul, float falloff_add)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    SLICE_PIXEL_SETUP(position, normal, depth, jitter, width, height, t, radius)

    float vis = 0.0f;
#if BENT_NORMAL
    float bx = 0.0f, by = 0.0f, bz = 0.0f;
#endif
    /* slice 0's direction from the noise table, the others by rotating it (rot_c, rot_s):
     * per-slice table loads let the SLP vectoriser pack slices together, which stops the
     * work-group vectoriser */
    float cp = dirs[2 * ni], sp = dirs[2 * ni + 1];
#if SLICES <= 16
#pragma unroll
#endif
    for (int s = 0; s < SLICES; ++s) {
        SLICE_FRAME(s, vis)
        float c2, c1;
        HORIZON_SEARCH(c2, normal, depth, width, height, at, t, x0, y0, ux, uy,
                       1.0f, extent, jit, STEPS, 2, GTAO_MIN_PX, px, py, pz, vx, vy, vz, sing,
                       radius2, falloff_mul, falloff_add)
        HORIZON_SEARCH(c1, normal, depth, width, height, at, t, x0, y0,
                       CLAO_SEQ(ux, c2), uy, -1.0f, extent, jit, STEPS, 2, GTAO_MIN_PX,
                       px, py, pz, vx, vy, vz, sing,
                       radius2, falloff_mul, falloff_add)
        float h2, h1;
        CLAO_ACOS(h2, c2)
        CLAO_ACOS(h1, c1)
        h1 = -h1;
        const float s2 = CLAO_SQRT(CLAO_MAX(1.0f - c2 * c2, 0.0f));
        const float s1 = -CLAO_SQRT(CLAO_MAX(1.0f - c1 * c1, 0.0f));
        vis += npl * (SLICE_ARC(h1, c1, s1, cosg, sing) + SLICE_ARC(h2, c2, s2, cosg, sing));
#if BENT_NORMAL
        {   /* the slice's cosine-weighted visible direction (horizon.h), times |n_p| */
            const float bn_v = npl * (SLICE_BENT_V(c1, s1, cosg, sing)
                                      + SLICE_BENT_V(c2, s2, cosg, sing));
            const float bn_o = npl * (SLICE_BENT_O(c1, s1, cosg, sing)
                                      + SLICE_BENT_O(c2, s2, cosg, sing));
            bx += bn_v * vx + bn_o * ox;
            by += bn_v * vy + bn_o * oy;
            bz += bn_v * vz + bn_o * oz;
        }
#endif
    }
    const float a0 = vis * (1.0f / (float)SLICES);
    const float a1 = a0 > 0.0f ? a0 : 0.0f;
    float a = (a1 < 1.0f || !CLAMP_ABOVE) ? a1 : 1.0f;   /* CLAMP_ABOVE 0: unbiased per frame */
#if MULTIBOUNCE
    {
        const float lum = 0.2126f * albedo[3 * idx] + 0.7152f * albedo[3 * idx + 1]
                        + 0.0722f * albedo[3 * idx + 2];
        const float ca = 2.0404f * lum - 0.3324f, cb = -4.7951f * lum + 0.6417f;
        const float cc = 2.7552f * lum + 0.6903f;
        const float m = ((a * ca + cb) * a + cc) * a;
        a = CLAO_CLAMP01(CLAO_MAX(a, m));
    }
#endif
    ao[idx] = fg ? a : 1.0f;
#if BENT_NORMAL
    {
        const float bn_l2 = bx * bx + by * by + bz * bz;
        const int bn_ok = bn_l2 > 1e-20f;
        const float bn_inv = CLAO_RSQRT(bn_ok ? bn_l2 : 1.0f);
        bent[3 * idx] = fg ? (bn_ok ? bx * bn_inv : nx) : 0.0f;
        bent[3 * idx + 1] = fg ? (bn_ok ? by * bn_inv : ny) : 0.0f;
        bent[3 * idx + 2] = fg ? (bn_ok ? bz * bn_inv : nz) : 0.0f;
    }
#endif
}
