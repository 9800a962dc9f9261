/* upsample.cl — a half-resolution scalar (AO) back to full resolution, guided by depth and
 * normals (stage `filter.upsample`; numpy twin: clao/reference/upsample.py). A joint
 * bilateral upsample (Kopf et al. 2007, "Joint bilateral upsampling"; the depth-and-normal
 * weights of Sloan et al. / Shopf's "mixed resolution rendering").
 *
 * Full pixel (i, j) sits at low-resolution continuous coordinates x = (j + 0.5) / 2 - 0.5,
 * y = (i + 0.5) / 2 - 0.5 (low pixel centres at integers), i.e. at scale = low size / full
 * size per axis in general. Its four bilinear low taps get weight
 *     w = w_bilinear · w_depth · w_normal,
 *     w_depth  = 1 / (1 + (|d_low - d| / (depth_sigma · d))^2),
 *     w_normal = max(0, n_low · n)^NORMAL_POWER,
 * with taps outside the low image or at low background weight 0; out = Σ w src / Σ w, kept
 * within the range of the taps it averages (float rounding, contracted into FMAs on GPUs,
 * can otherwise put a mean of 1s at 1.0000001). Where
 * Σ w < MIN_WEIGHT (every tap across an edge), out = src of the foreground tap whose depth is
 * nearest d (first in tap order on ties), or 1 where there is none. Full background: out 1.
 *
 * Work-group: any 2-D shape (launched 16x8) over the full image, bounds-checked.
 * Buffers (row-major, row 0 = top): src, depth_low float[h*w], normal_low float[h*w*3];
 * depth float[H*W], normal float[H*W*3]; out float[H*W].
 * Scalars: width, height (full), low_width, low_height, depth_sigma (relative, > 0).
 * Define: NORMAL_POWER (integer >= 0).
 */
#include "common.h"

#ifndef NORMAL_POWER
#define NORMAL_POWER 8
#endif
#define MIN_WEIGHT 1e-4f      /* MIN_WEIGHT in clao/reference/upsample.py */

__kernel void upsample_bilateral(__global const float* restrict src,
                       __global const float* restrict depth_low,
                       __global const float* restrict normal_low,
                       __global const float* restrict depth,
                       __global const float* restrict normal,
                       __global float* restrict out,
                       int width, int height, int low_width, int low_height,
                       float depth_sigma)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    const float d = depth[c];
    if (!CLAO_FOREGROUND(d)) { out[c] = 1.0f; return; }
    const float3 n = vload3(c, normal);
    const float x = ((float)j + 0.5f) * ((float)low_width / (float)width) - 0.5f;
    const float y = ((float)i + 0.5f) * ((float)low_height / (float)height) - 0.5f;
    const float fx0 = floor(x), fy0 = floor(y);
    const float fx = x - fx0, fy = y - fy0;
    const int x0 = (int)fx0, y0 = (int)fy0;
    float wsum = 0.0f, vsum = 0.0f, best = INFINITY, fallback = 1.0f;
    float lo = INFINITY, hi = -INFINITY;
    for (int t = 0; t < 4; ++t) {
        const int tx = x0 + (t & 1), ty = y0 + (t >> 1);
        if (tx < 0 || ty < 0 || tx >= low_width || ty >= low_height) continue;
        const int k = ty * low_width + tx;
        const float dl = depth_low[k];
        if (!CLAO_FOREGROUND(dl)) continue;
        const float dd = CLAO_ABS(dl - d);
        if (dd < best) { best = dd; fallback = src[k]; }
        const float wb = ((t & 1) ? fx : 1.0f - fx) * ((t >> 1) ? fy : 1.0f - fy);
        const float r = dd / (depth_sigma * d);
        const float wd = 1.0f / (1.0f + r * r);
        const float3 nl = vload3(k, normal_low);
        float cosn = nl.x * n.x + nl.y * n.y + nl.z * n.z;
        cosn = cosn > 0.0f ? cosn : 0.0f;
        float wn = 1.0f;
        for (int p = 0; p < NORMAL_POWER; ++p) wn *= cosn;
        const float w = wb * wd * wn;
        wsum += w;
        vsum += w * src[k];
        if (w > 0.0f) { lo = fmin(lo, src[k]); hi = fmax(hi, src[k]); }
    }
    out[c] = wsum >= MIN_WEIGHT ? fmin(fmax(vsum / wsum, lo), hi) : fallback;
}
