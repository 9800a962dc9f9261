/* bilateral.cl — one separable pass of a depth-aware Gaussian blur (stage `filter.bilateral`).
 *
 * Kernels `bilateral_x` (along rows: taps (i, j+k)) and `bilateral_y` (along columns: taps
 * (i+k, j)), k in [-RADIUS, RADIUS]. A tap is kept where it lies inside the image, is not
 * background, has a finite src value, and |depth(tap) - depth(c)| <= depth_threshold *
 * depth(c). With Gaussian weights w_|k| (host-computed, w_0 = 1), over the kept taps:
 *     out = base + sum w_k (src_k - base) / sum w_k,   base = src(c) if finite, else 0
 * which equals the renormalised weighted mean, and returns a uniform image bit-exactly.
 * The centre tap is always kept when src(c) is finite, so the sum of weights is never 0
 * then. Non-finite src taps (NaN, +-inf) are skipped, so they do not spread; a pixel whose
 * kept taps are all non-finite (only possible when src(c) is) outputs src(c) unchanged.
 * Background pixels (depth +inf, or not > 0) output src(c) unchanged (AO 1 stays 1).
 * Taps are summed in order k = -RADIUS..RADIUS; a dropped tap adds exactly +0 to both sums.
 *
 * Compile-time defines: RADIUS (pixels, >= 1; the host builds one program per radius);
 * CLAO_PADDED_GRID (0: the global size is exactly width x height, no bounds test; 1: it is
 * padded up to the work-group, and work-items outside the image return).
 *
 * Written for PoCL's CPU work-group vectoriser as well as GPUs: the tap loop has a
 * compile-time trip count and is unrolled, its body is branch-free (a tap outside the image
 * is a masked load, a dropped tap gets weight 0 by select, never by multiplying a NaN), and
 * no OpenCL builtin is called (PoCL's CPU builtins are out-of-line calls, which stop the
 * vectoriser); fabs/isfinite are spelt with comparisons, with the same NaN behaviour.
 * Every load is consecutive across neighbouring work-items (vector loads) or uniform
 * (the weights, read before the bounds test): no gather instruction, whose speed varies
 * by an order of magnitude between x86 cores.
 *
 * Work-group: any 2-D shape (launched as LOCAL_2D = 16x8); x = column j, y = row i.
 * No local memory: taps are neighbours in a row (x pass) or in the same columns as the work-group's neighbours (y pass),
 * which the caches serve.
 *
 * Buffers (row-major, row 0 = top):
 *   src      float[H*W]       input scalar image (e.g. AO)
 *   depth    float[H*W]       -z of the view-space position; +inf at background
 *   weights  float[RADIUS+1]  Gaussian weights w_0..w_RADIUS (constant memory)
 *   out      float[H*W]       output (must not alias src)
 * Scalars: width, height; depth_threshold (relative, >= 0).
 *
 * Work (Bilateral.work): streamed 12 B a pixel (src, depth read, out written); no taps:
 * the 2 RADIUS neighbours are consecutive across work-items (vector loads the cache
 * serves); FLOPs 10 a neighbour (|dz| 2, the threshold test 2, finiteness 2, the weight's
 * select 1, two sums 3) and 4 a pixel (the threshold product, the division, base).
 */
#include "common.h"

#ifndef RADIUS
#define RADIUS 4
#endif
#ifndef CLAO_PADDED_GRID
#define CLAO_PADDED_GRID 1
#endif

/* isfinite(x) without a builtin call: x - x is 0 for finite x, NaN for +-inf and NaN. */
inline int bl_finite(float x) { return (x - x) == 0.0f; }

inline void bilateral_pass(__global const float* restrict src,
                           __global const float* restrict depth,
                           __constant float* weights,
                           __global float* restrict out,
                           int width, int height, float depth_threshold,
                           const int along_x)
{
    /* The weights first, before any per-work-item test: unconditional loads of one
     * address, which the vectoriser hoists and broadcasts (a load under the bounds test
     * becomes a masked gather per tap, slow on some x86 cores). */
    float wk[RADIUS + 1];
#pragma unroll
    for (int k = 0; k <= RADIUS; ++k) wk[k] = weights[k];
    const int j = get_global_id(0);
    const int i = get_global_id(1);
#if CLAO_PADDED_GRID
    if (j >= width || i >= height) return;
#endif
    const int c = i * width + j;

    const float vc = src[c];
    const float dc = depth[c];
    const int fg = CLAO_FOREGROUND(dc);

    const int pos = along_x ? j : i;
    const int len = along_x ? width : height;
    const int stride = along_x ? 1 : width;
    const float tol = depth_threshold * dc;
    const float base = bl_finite(vc) ? vc : 0.0f;

    float sum = 0.0f, wsum = 0.0f;
#if RADIUS <= 32
#pragma unroll
#endif
    for (int k = -RADIUS; k <= RADIUS; ++k) {
        const int q = pos + k;
        const int in = (q >= 0) & (q < len);            /* tap inside the image */
        const int tap = c + k * stride;
        const float v = in ? src[tap] : NAN;            /* masked loads */
        const float d = in ? depth[tap] : INFINITY;
        const float dd = d - dc;                        /* |dd| <= tol, NaN -> false */
        const int keep = bl_finite(v) & CLAO_FOREGROUND(d) & (dd <= tol) & (-dd <= tol);
        const float w = keep ? wk[k < 0 ? -k : k] : 0.0f;
        sum += w * (keep ? v - base : 0.0f);
        wsum += w;
    }
    const float res = wsum > 0.0f ? base + sum / wsum : vc;
    out[c] = fg ? res : vc;
}

__kernel void bilateral_x(__global const float* restrict src,
                          __global const float* restrict depth,
                          __constant float* weights,
                          __global float* restrict out,
                          int width, int height, float depth_threshold)
{
    bilateral_pass(src, depth, weights, out, width, height, depth_threshold, 1);
}

__kernel void bilateral_y(__global const float* restrict src,
                          __global const float* restrict depth,
                          __constant float* weights,
                          __global float* restrict out,
                          int width, int height, float depth_threshold)
{
    bilateral_pass(src, depth, weights, out, width, height, depth_threshold, 0);
}
