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
 * degree-7 Taylor polynomial, relative error < 2e-6).
 * Work-items: each blurs HB_PIXELS_PER_ITEM = P neighbouring pixels of one row, written once
 * on kernels/lanes.h's vfloat / vint: P = 8 on CPUs (float8 lanes, every read eight scalar
 * loads, so the speed does not hang on the runtime vectorising across work-items, which
 * PoCL on LLVM 14 declines for AMD's znver3 target), P = 1 on SIMT GPUs; the host picks P
 * per device (clao/core/schedule.py's pixels_per_item). Lanes past the right edge compute
 * the edge pixel and are not stored. Work-group: any 2-D shape, the grid padded and
 * bounds-checked. No local memory.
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
#ifndef HB_PIXELS_PER_ITEM
#define HB_PIXELS_PER_ITEM 1
#endif
#if HB_PIXELS_PER_ITEM != 8 && HB_PIXELS_PER_ITEM != 1
#error "hbao_blur.cl blurs HB_PIXELS_PER_ITEM = 1 or 8 pixels per work-item"
#endif
#define CLAO_LANES HB_PIXELS_PER_ITEM
#include "lanes.h"

/* out = 2^x for x <= 0, no builtin call; a statement macro (PoCL's vectoriser gives up on
 * helper functions that return values, see projection.h). */
#define HB_EXP2_NEG(out, x) {                                                              \
    const vfloat e2_c = (x) < -60.0f ? -60.0f : ((x) > 0.0f ? 0.0f : (x));                 \
    const vint e2_k0 = VTO_INT(e2_c);                /* towards 0: k0 >= c */              \
    const vint e2_k = (VTO_FLOAT(e2_k0) > e2_c) ? e2_k0 - 1 : e2_k0;  /* floor */          \
    const vfloat e2_f = (e2_c - VTO_FLOAT(e2_k)) * 0.693147181f;    /* in [0, ln 2) */     \
    vfloat e2_p = (vfloat)(1.0f / 5040.0f);                                                \
    e2_p = e2_p * e2_f + 1.0f / 720.0f;                                                    \
    e2_p = e2_p * e2_f + 1.0f / 120.0f;                                                    \
    e2_p = e2_p * e2_f + 1.0f / 24.0f;                                                     \
    e2_p = e2_p * e2_f + 1.0f / 6.0f;                                                      \
    e2_p = e2_p * e2_f + 0.5f;                                                             \
    e2_p = e2_p * e2_f + 1.0f;                                                             \
    e2_p = e2_p * e2_f + 1.0f;                                                             \
    out = e2_p * VAS_FLOAT((e2_k + 127) << 23); }

inline void hbao_blur_pass(__global const float* restrict src,
                           __global const float* restrict depth,
                           __constant float* spatial, __global float* restrict out,
                           int width, int height, float sharpness, const int along_x)
{
    VROW_BEGIN(width, height)
    const vfloat zc = VLOAD(depth, c);
    const vint fg = (zc < INFINITY) & (zc > 0.0f);
    const vfloat scale = fg ? sharpness / zc : 0.0f;
    const vint pos = along_x ? j : (vint)(i);
    const int len = along_x ? width : height;
    const int stride = along_x ? 1 : width;
    vfloat sum = (vfloat)(0.0f), wsum = (vfloat)(0.0f);
#pragma unroll
    for (int k = -RADIUS; k <= RADIUS; ++k) {
        const vint q = pos + k;
        const vint in = (q >= 0) & (q < len);
        const vint tap = in ? c + k * stride : c;        /* masked loads read the centre */
        const vfloat z0 = VLOAD(depth, tap), v0 = VLOAD(src, tap);
        const vfloat z = in ? z0 : (vfloat)(INFINITY);
        const vfloat v = in ? v0 : 0.0f;
        const vint ok = (z < INFINITY) & (z > 0.0f);
        const vfloat dz = (ok ? z - zc : 0.0f) * scale;
        vfloat ew;
        HB_EXP2_NEG(ew, -dz * dz)
        const vfloat w = ok ? spatial[k < 0 ? -k : k] * ew : 0.0f;
        sum += w * v;
        wsum += w;
    }
    /* a convex combination of AO values, but rounded (and FMA-contracted on GPUs) it can
     * land an ulp above 1: clamp, as the [0, 1] contract of AO demands */
    const vfloat blurred = sum / (fg ? wsum : 1.0f);
    const vfloat o = fg ? CLAO_CLAMP01(blurred) : VLOAD(src, c);
    VSTORE_ROW(out, i * width + j0, 1, width - j0, o);  /* the row's pixels that exist */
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
