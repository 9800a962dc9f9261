/* bilateral.cl — one separable pass of a depth-aware Gaussian blur (stage `filter.bilateral`).
 *
 * Kernels `bilateral_x` (along rows: taps (i, j+k)) and `bilateral_y` (along columns: taps
 * (i+k, j)), k in [-radius, radius]. A tap is kept where it lies inside the image, is not
 * background, has a finite src value, and |depth(tap) - depth(c)| <= depth_threshold *
 * depth(c). With Gaussian weights w_|k| (host-computed, w_0 = 1), over the kept taps:
 *     out = base + sum w_k (src_k - base) / sum w_k,   base = src(c) if finite, else 0
 * which equals the renormalised weighted mean, and returns a uniform image bit-exactly.
 * The centre tap is always kept when src(c) is finite, so the sum of weights is never 0
 * then. Non-finite src taps (NaN, +-inf) are skipped, so they do not spread; a pixel whose
 * kept taps are all non-finite (only possible when src(c) is) outputs src(c) unchanged.
 * Background pixels (depth +inf, or not > 0) output src(c) unchanged (AO 1 stays 1).
 *
 * Work-group: any 2-D shape (launched as LOCAL_2D = 16x8); the global size is padded, so the
 * kernels bounds-check (x = column j < width, y = row i < height). No local memory: taps are
 * neighbours in a row (x pass) or in the same columns as the work-group's neighbours (y pass),
 * which the caches serve.
 *
 * Buffers (row-major, row 0 = top):
 *   src      float[H*W]       input scalar image (e.g. AO)
 *   depth    float[H*W]       -z of the view-space position; +inf at background
 *   weights  float[radius+1]  Gaussian weights w_0..w_radius (constant memory)
 *   out      float[H*W]       output (must not alias src)
 * Scalars: width, height; radius (pixels, >= 0); depth_threshold (relative, >= 0).
 */
#include "common.h"

inline void bilateral_pass(__global const float* restrict src,
                           __global const float* restrict depth,
                           __constant float* weights,
                           __global float* restrict out,
                           int width, int height, int radius, float depth_threshold,
                           const int along_x)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;

    const float vc = src[c];
    const float dc = depth[c];
    if (is_background(dc)) { out[c] = vc; return; }

    const int pos = along_x ? j : i;
    const int len = along_x ? width : height;
    const int stride = along_x ? 1 : width;
    const int k0 = max(-radius, -pos);
    const int k1 = min(radius, len - 1 - pos);
    const float tol = depth_threshold * dc;
    const float base = isfinite(vc) ? vc : 0.0f;

    float sum = 0.0f, wsum = 0.0f;
    for (int k = k0; k <= k1; ++k) {
        const int tap = c + k * stride;
        const float v = src[tap];
        const float d = depth[tap];
        if (!isfinite(v) || is_background(d) || !(fabs(d - dc) <= tol)) continue;
        const float w = weights[abs(k)];
        sum += w * (v - base);
        wsum += w;
    }
    out[c] = wsum > 0.0f ? base + sum / wsum : vc;
}

__kernel void bilateral_x(__global const float* restrict src,
                          __global const float* restrict depth,
                          __constant float* weights,
                          __global float* restrict out,
                          int width, int height, int radius, float depth_threshold)
{
    bilateral_pass(src, depth, weights, out, width, height, radius, depth_threshold, 1);
}

__kernel void bilateral_y(__global const float* restrict src,
                          __global const float* restrict depth,
                          __constant float* weights,
                          __global float* restrict out,
                          int width, int height, int radius, float depth_threshold)
{
    bilateral_pass(src, depth, weights, out, width, height, radius, depth_threshold, 0);
}
