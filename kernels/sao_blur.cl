/* sao_blur.cl — one pass of SAO's separable depth-aware blur (stage `filter.sao_blur`), as
 * McGuire's reference implementation ships it (SAO_blur.pix: R = 4, SCALE = 2,
 * EDGE_SHARPNESS = 1).
 *
 * Kernels `sao_blur_x` (taps (i, j + k SCALE)) and `sao_blur_y` (taps (i + k SCALE, j)),
 * k in [-RADIUS, RADIUS]. With g_|k| the host's normalised Gaussian (SAO's table), the
 * centre weighs g_0 and tap k != 0
 *     w_k = (offset + g_|k|) * max(0, 1 - |d_k - d_c| / depth_tolerance)
 * (SAO's range weight max(0, 1 - 2000 EDGE_SHARPNESS |key_k - key_c|) with key = z / 300
 * is this with depth_tolerance = 300 / 2000 = 0.15 world units). Taps outside the image,
 * on background or with a non-finite value are dropped (w = 0);
 *     out = src_c + sum_k w_k (src_k - src_c) / (g_0 + sum_k w_k)
 * which is SAO's weighted mean without its +1e-4 in the denominator (the centre's g_0 > 0
 * keeps it from 0), so a uniform image stays uniform bit for bit. Background pixels
 * (depth +inf, or not > 0; SAO's "sky" test) and non-finite centres pass src through.
 *
 * Compile-time defines: RADIUS (>= 1), SCALE (tap stride, pixels, >= 1).
 *
 * Written for PoCL's CPU work-group vectoriser as well as GPUs: the tap loop has a
 * compile-time trip count and is unrolled, its body branch-free (masked loads, weights
 * selected), and no OpenCL builtin is called (fabs and isfinite spelt out).
 * Work-group: any 2-D shape (launched as LOCAL_2D = 16x8); the global size is padded, so
 * the kernels bounds-check (x = column j < width, y = row i < height). No local memory.
 *
 * Buffers (row-major, row 0 = top): src float[H*W] (e.g. AO); depth float[H*W] (-z, +inf
 * at background); weights float[RADIUS+1] (g_0..g_RADIUS, constant); out float[H*W] (must
 * not alias src). Scalars: width, height, depth_tolerance (world units, > 0), offset (>= 0).
 *
 * Work (SAOBlur.work): streamed 12 B a pixel; no taps (the 2 RADIUS neighbours, SCALE
 * pixels apart, are coherent across work-items); FLOPs 11 a neighbour, 4 a pixel.
 */
#ifndef RADIUS
#define RADIUS 4
#endif
#ifndef SCALE
#define SCALE 2
#endif

inline int sb_finite(float x) { return (x - x) == 0.0f; }

inline void sao_blur_pass(__global const float* restrict src,
                          __global const float* restrict depth,
                          __constant float* weights,
                          __global float* restrict out,
                          int width, int height, float depth_tolerance, float offset,
                          const int along_x)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    const float vc = src[c];
    const float dc = depth[c];
    const int fg = (dc < INFINITY) & (dc > 0.0f) & sb_finite(vc);
    const int pos = along_x ? j : i;
    const int len = along_x ? width : height;
    const int stride = along_x ? 1 : width;
    const float inv_tol = 1.0f / depth_tolerance;

    float sum = 0.0f, wsum = weights[0];
#pragma unroll
    for (int k = -RADIUS; k <= RADIUS; ++k) {
        if (k == 0) continue;                           /* compile-time after unrolling */
        const int q = pos + k * SCALE;
        const int in = (q >= 0) & (q < len);
        const int tap = in ? c + k * SCALE * stride : c;     /* masked loads */
        const float v = src[tap];
        const float d = depth[tap];
        const float dd0 = d - dc;
        const float dd = dd0 < 0.0f ? -dd0 : dd0;
        const float r0 = 1.0f - dd * inv_tol;
        const int keep = in & sb_finite(v) & (d < INFINITY) & (d > 0.0f) & (r0 > 0.0f);
        const float w = keep ? (offset + weights[k < 0 ? -k : k]) * r0 : 0.0f;
        sum += w * (keep ? v - vc : 0.0f);
        wsum += w;
    }
    out[c] = fg ? vc + sum / wsum : vc;
}

__kernel void sao_blur_x(__global const float* restrict src,
                         __global const float* restrict depth,
                         __constant float* weights,
                         __global float* restrict out,
                         int width, int height, float depth_tolerance, float offset)
{
    sao_blur_pass(src, depth, weights, out, width, height, depth_tolerance, offset, 1);
}

__kernel void sao_blur_y(__global const float* restrict src,
                         __global const float* restrict depth,
                         __constant float* weights,
                         __global float* restrict out,
                         int width, int height, float depth_tolerance, float offset)
{
    sao_blur_pass(src, depth, weights, out, width, height, depth_tolerance, offset, 0);
}
