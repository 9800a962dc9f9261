/* temporal.cl — temporal accumulation of AO with reprojection (stage `filter.temporal`;
 * numpy twin: clao/reference/temporal.py).
 *
 * Per foreground pixel c = (i, j) of this frame, with p its view-space position, n its
 * normal and m its motion vector (pixels, previous minus current, x right, y down):
 *  1. Reprojection: the pixel's point sat at continuous pixel (j + 0.5 + m.x, i + 0.5 + m.y)
 *     of the previous frame; its 2x2 bilinear footprint gives four history taps.
 *  2. Rejection (disocclusion), per tap, as NRD's and Karis' TAA do: the tap must lie in the
 *     image, be foreground in the previous frame, have a previous depth within
 *     depth_tolerance (relative) of the expected depth -(M p).z, M = V_prev V_cur^-1, and a
 *     previous normal with dot(n_prev, R n) >= normal_threshold (R = M's rotation). Kept
 *     taps' bilinear weights are renormalised; if they sum below 1e-3 the history is
 *     dropped (a disocclusion).
 *  3. Clamp: with CLAMP_RADIUS > 0 the history AO is clamped to [min, max] of this frame's
 *     AO over the (2 CLAMP_RADIUS + 1)^2 neighbourhood's foreground pixels (Karis 2014,
 *     "High-quality temporal supersampling", neighbourhood clamping).
 *  4. Blend: n = min(n_hist + 1, max_frames) with n_hist the kept taps' weighted history
 *     length; out = h + (src - h) / n — the running mean 1/(n+1) of the new frame while the
 *     history is short, an exponential average of weight 1/max_frames after.
 * Without history (has_history 0, a rejected pixel): out = src, n = 1. Background: out =
 * src, n = 0. `out` is clamped to [0, 1]; the state keeps the unclamped blend, so that an
 * estimate allowed above 1 (GTAO's clamp_above: false, one slice a frame) averages without
 * the bias a per-frame clamp would add. The kernel also writes the next frame's state: the
 * blend, n, depth and normal.
 *
 * Work-group: any 2-D shape (launched 16x8), bounds-checked; x = column j, y = row i.
 * Buffers (row-major, row 0 = top; H x W this frame's size, the history the same):
 *   src, depth float[H*W]; position, normal float[H*W*3]; motion float[H*W*2]
 *   h_ao, h_len, h_depth float[H*W], h_normal float[H*W*3]   previous frame's state
 *   out, out_len float[H*W]                                   outputs
 *   s_ao, s_len, s_depth float[H*W], s_normal float[H*W*3]    next frame's state
 * Scalars: width, height, has_history, max_frames, depth_tolerance, normal_threshold;
 * m0, m1, m2 the rows of M (xyz rotation, w translation).
 * Define: CLAMP_RADIUS (0: no clamp).
 */
#include "common.h"

#ifndef CLAMP_RADIUS
#define CLAMP_RADIUS 1
#endif

#define MIN_WEIGHT 1e-3f   /* MIN_WEIGHT in clao/reference/temporal.py */

__kernel void temporal_accumulate(__global const float* restrict src,
                                  __global const float* restrict position,
                                  __global const float* restrict normal,
                                  __global const float* restrict depth,
                                  __global const float* restrict motion,
                                  __global const float* restrict h_ao,
                                  __global const float* restrict h_len,
                                  __global const float* restrict h_depth,
                                  __global const float* restrict h_normal,
                                  __global float* restrict out,
                                  __global float* restrict out_len,
                                  __global float* restrict s_ao,
                                  __global float* restrict s_len,
                                  __global float* restrict s_depth,
                                  __global float* restrict s_normal,
                                  int width, int height, int has_history, float max_frames,
                                  float depth_tolerance, float normal_threshold,
                                  float4 m0, float4 m1, float4 m2)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    const float a = src[c];
    const float d = depth[c];
    const float3 n = vload3(c, normal);
    if (!CLAO_FOREGROUND(d)) {
        out[c] = a; out_len[c] = 0.0f;
        s_ao[c] = a; s_len[c] = 0.0f; s_depth[c] = d;
        vstore3(n, c, s_normal);
        return;
    }
    float result = a, len = 1.0f;
    if (has_history) {
        const float3 p = vload3(c, position);
        const float expected = -(m2.x * p.x + m2.y * p.y + m2.z * p.z + m2.w);
        const float3 rn = (float3)(m0.x * n.x + m0.y * n.y + m0.z * n.z,
                                   m1.x * n.x + m1.y * n.y + m1.z * n.z,
                                   m2.x * n.x + m2.y * n.y + m2.z * n.z);
        /* the footprint of (j + 0.5 + m.x, i + 0.5 + m.y) among pixel centres (k + 0.5) */
        const float x = (float)j + motion[2 * c];
        const float y = (float)i + motion[2 * c + 1];
        const float fx0 = floor(x), fy0 = floor(y);
        const float fx = x - fx0, fy = y - fy0;
        const int x0 = (int)fx0, y0 = (int)fy0;
        float wsum = 0.0f, hsum = 0.0f, lsum = 0.0f;
        for (int t = 0; t < 4; ++t) {
            const int tx = x0 + (t & 1), ty = y0 + (t >> 1);
            const float w = ((t & 1) ? fx : 1.0f - fx) * ((t >> 1) ? fy : 1.0f - fy);
            if (w <= 0.0f || tx < 0 || ty < 0 || tx >= width || ty >= height) continue;
            const int h = ty * width + tx;
            const float hd = h_depth[h];
            if (!CLAO_FOREGROUND(hd) || !(expected > 0.0f)) continue;
            if (CLAO_ABS(hd - expected) > depth_tolerance * expected) continue;
            const float3 hn = vload3(h, h_normal);
            if (hn.x * rn.x + hn.y * rn.y + hn.z * rn.z < normal_threshold) continue;
            wsum += w;
            hsum += w * h_ao[h];
            lsum += w * h_len[h];
        }
        if (wsum >= MIN_WEIGHT) {
            float hist = hsum / wsum;
            const float nh = lsum / wsum;
#if CLAMP_RADIUS > 0
            float lo = a, hi = a;
            for (int di = -CLAMP_RADIUS; di <= CLAMP_RADIUS; ++di)
                for (int dj = -CLAMP_RADIUS; dj <= CLAMP_RADIUS; ++dj) {
                    const int ii = i + di, jj = j + dj;
                    if (ii < 0 || jj < 0 || ii >= height || jj >= width) continue;
                    const int k = ii * width + jj;
                    if (!CLAO_FOREGROUND(depth[k])) continue;
                    const float v = src[k];
                    lo = v < lo ? v : lo;
                    hi = v > hi ? v : hi;
                }
            hist = hist < lo ? lo : (hist > hi ? hi : hist);
#endif
            len = nh + 1.0f < max_frames ? nh + 1.0f : max_frames;
            result = hist + (a - hist) / len;
        }
    }
    out[c] = CLAO_CLAMP01(result); out_len[c] = len;
    s_ao[c] = result; s_len[c] = len; s_depth[c] = d;
    vstore3(n, c, s_normal);
}
