/* hbao_blur.cl — HBAO+'s cross-bilateral blur, one separable pass (stage `filter.hbao_blur`).
 *
 * Kernels `hbao_blur_x` (taps (i, j+k)) and `hbao_blur_y` (taps (i+k, j)), k in
 * [-RADIUS, RADIUS]. As GFSDK_SSAO's CrossBilateralWeight, with sigma = (RADIUS + 1)/2:
 *     w_k = exp2(-k^2 / (2 sigma^2)) * exp2(-dz^2),  dz = sharpness (z_k - z_c) / z_c
 *     out = sum w_k ao_k / sum w_k
 * (HBAO+ takes dz in view-space units times a sharpness scaled by the scene's units; clao
 * uses the depth difference relative to the centre, so the blur is scale-invariant.) The
 * spatial factors come from the host (`spatial`, k = 0..RADIUS). Taps outside the image or
 * on background are dropped; background pixels pass through unchanged.
 *
 * exp2 of the depth term is builtin-free (clamped to [-60, 0], 2^floor by bits, 2^frac by a
 * degree-7 Taylor polynomial, relative error < 2e-6), so PoCL vectorises the unrolled taps.
 * Work-group: any 2-D shape (LOCAL_2D), bounds-checked. No local memory.
 * Buffers (row-major): src float[H*W], depth float[H*W] (-z, +inf background),
 * spatial float[RADIUS+1] (constant), out float[H*W]. Scalars: width, height, sharpness.
 *
 * Work (HBAOBlur.work): streamed 12 B a pixel; no taps (the 2 RADIUS neighbours are
 * coherent, as bilateral.cl's); FLOPs 22 a neighbour (dz 3, dz^2 1, the exp2 polynomial
 * and its exponent bits 12, the weight 2, two sums 4) and 4 a pixel.
 */
#include "common.h"

#ifndef RADIUS
#define RADIUS 4
#endif

/* out = 2^x for x <= 0, no builtin call; a statement macro (PoCL's vectoriser gives up on
 * helper functions that return values, see projection.h). */
#define HB_EXP2_NEG(out, x) {                                                              \
    const float e2_c = (x) < -60.0f ? -60.0f : ((x) > 0.0f ? 0.0f : (x));                  \
    const int e2_k0 = (int)e2_c;                     /* towards 0: k0 >= c */              \
    const int e2_k = ((float)e2_k0 > e2_c) ? e2_k0 - 1 : e2_k0;     /* floor */            \
    const float e2_f = (e2_c - (float)e2_k) * 0.693147181f;         /* in [0, ln 2) */     \
    float e2_p = 1.0f / 5040.0f;                                                           \
    e2_p = e2_p * e2_f + 1.0f / 720.0f;                                                    \
    e2_p = e2_p * e2_f + 1.0f / 120.0f;                                                    \
    e2_p = e2_p * e2_f + 1.0f / 24.0f;                                                     \
    e2_p = e2_p * e2_f + 1.0f / 6.0f;                                                      \
    e2_p = e2_p * e2_f + 0.5f;                                                             \
    e2_p = e2_p * e2_f + 1.0f;                                                             \
    e2_p = e2_p * e2_f + 1.0f;                                                             \
    out = e2_p * as_float((e2_k + 127) << 23); }

inline void hbao_blur_pass(__global const float* restrict src,
                           __global const float* restrict depth,
                           __constant float* spatial, __global float* restrict out,
                           int width, int height, float sharpness, const int along_x)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    const float zc = depth[c];
    const int fg = (zc < INFINITY) & (zc > 0.0f);
    const float scale = fg ? sharpness / zc : 0.0f;
    const int pos = along_x ? j : i, len = along_x ? width : height;
    const int stride = along_x ? 1 : width;
    float sum = 0.0f, wsum = 0.0f;
#pragma unroll
    for (int k = -RADIUS; k <= RADIUS; ++k) {
        const int q = pos + k;
        const int in = (q >= 0) & (q < len);
        const int tap = c + k * stride;
        const float z = in ? depth[tap] : INFINITY;     /* masked loads, as bilateral.cl */
        const float v = in ? src[tap] : 0.0f;
        const int ok = (z < INFINITY) & (z > 0.0f);
        const float dz = (ok ? z - zc : 0.0f) * scale;
        float ew;
        HB_EXP2_NEG(ew, -dz * dz)
        const float w = ok ? spatial[k < 0 ? -k : k] * ew : 0.0f;
        sum += w * v;
        wsum += w;
    }
    /* a convex combination of AO values, but rounded (and FMA-contracted on GPUs) it can
     * land an ulp above 1: clamp, as the [0, 1] contract of AO demands */
    const float blurred = sum / (fg ? wsum : 1.0f);
    out[c] = fg ? CLAO_CLAMP01(blurred) : src[c];
}

__kernel void hbao_blur_x(__global const float* restrict src, __global const float* restrict depth,
                          __constant float* spatial, __global float* restrict out,
                          int width, int height, float sharpness)
{
    hbao_blur_pass(src, depth, spatial, out, width, height, sharpness, 1);
}

__kernel void hbao_blur_y(__global const float* restrict src, __global const float* restrict depth,
                          __constant float* spatial, __global float* restrict out,
                          int width, int height, float sharpness)
{
    hbao_blur_pass(src, depth, spatial, out, width, height, sharpness, 0);
}
