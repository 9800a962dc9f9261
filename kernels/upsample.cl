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
 * Work-items: each upsamples UP_PIXELS_PER_ITEM = P neighbouring full pixels of one row,
 * written once, branch-free, on kernels/lanes.h's vfloat / vint: P = 8 on CPUs (float8
 * lanes, every read eight scalar loads, so the speed does not hang on the runtime
 * vectorising across work-items, which PoCL on LLVM 14 declines for AMD's znver3 target),
 * P = 1 on SIMT GPUs; the host picks P per device (clao/core/schedule.py's
 * pixels_per_item). Lanes past the right edge compute the edge pixel and are not stored.
 * No OpenCL builtin on x86 CPU compilers (floor, min and max spelt out).
 * Work-group: any 2-D shape over the full image (padded), bounds-checked.
 * Buffers (row-major, row 0 = top): src, depth_low float[h*w], normal_low float[h*w*3];
 * depth float[H*W], normal float[H*W*3]; out float[H*W].
 * Scalars: width, height (full), low_width, low_height, depth_sigma (relative, > 0).
 * Defines: NORMAL_POWER (integer >= 0), UP_PIXELS_PER_ITEM (1 or 8).
 */
#include "common.h"

#ifndef NORMAL_POWER
#define NORMAL_POWER 8
#endif
#ifndef UP_PIXELS_PER_ITEM
#define UP_PIXELS_PER_ITEM 1
#endif
#if UP_PIXELS_PER_ITEM != 8 && UP_PIXELS_PER_ITEM != 1
#error "upsample.cl upsamples UP_PIXELS_PER_ITEM = 1 or 8 pixels per work-item"
#endif
#define CLAO_LANES UP_PIXELS_PER_ITEM
#include "lanes.h"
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
    VROW_BEGIN(width, height)
    const vfloat d = VLOAD(depth, c);
    const vint fg = CLAO_FOREGROUND(d);
    const vfloat nx = VLOAD(normal, 3 * c), ny = VLOAD(normal, 3 * c + 1),
                 nz = VLOAD(normal, 3 * c + 2);
    const vfloat x = (VTO_FLOAT(j) + 0.5f) * ((float)low_width / (float)width) - 0.5f;
    const vfloat y = ((vfloat)((float)i) + 0.5f) * ((float)low_height / (float)height) - 0.5f;
    /* floor: x, y >= -0.5, so truncation towards 0, less 1 where it rounded up */
    const vint xt = VTO_INT(x), yt = VTO_INT(y);
    const vint x0 = VTO_FLOAT(xt) > x ? xt - 1 : xt, y0 = VTO_FLOAT(yt) > y ? yt - 1 : yt;
    const vfloat fx = x - VTO_FLOAT(x0), fy = y - VTO_FLOAT(y0);
    vfloat wsum = (vfloat)(0.0f), vsum = (vfloat)(0.0f), best = (vfloat)(INFINITY);
    vfloat fallback = (vfloat)(1.0f), lo = (vfloat)(INFINITY), hi = (vfloat)(-INFINITY);
#pragma unroll
    for (int t = 0; t < 4; ++t) {
        const vint tx = x0 + (t & 1), ty = y0 + (t >> 1);
        const vint in = (tx >= 0) & (ty >= 0) & (tx < low_width) & (ty < low_height);
        const vint k = in ? ty * low_width + tx : (vint)(0);
        const vfloat dl = VLOAD(depth_low, k), sk = VLOAD(src, k);
        const vint ok = in & CLAO_FOREGROUND(dl);
        const vfloat dd = CLAO_ABS(dl - d);
        const vint nearer = ok & (dd < best);            /* first in tap order on ties */
        best = nearer ? dd : best;
        fallback = nearer ? sk : fallback;
        const vfloat wb = ((t & 1) ? fx : 1.0f - fx) * ((t >> 1) ? fy : 1.0f - fy);
        const vfloat r = dd / (depth_sigma * (fg ? d : 1.0f));
        const vfloat wd = 1.0f / (1.0f + r * r);
        const vfloat cosn0 = VLOAD(normal_low, 3 * k) * nx + VLOAD(normal_low, 3 * k + 1) * ny
                           + VLOAD(normal_low, 3 * k + 2) * nz;
        const vfloat cosn = cosn0 > 0.0f ? cosn0 : 0.0f;
        vfloat wn = (vfloat)(1.0f);
#pragma unroll
        for (int p = 0; p < NORMAL_POWER; ++p) wn *= cosn;
        const vfloat w = ok ? wb * wd * wn : 0.0f;
        wsum += w;
        vsum += w * sk;
        const vint used = w > 0.0f;
        lo = used & (sk < lo) ? sk : lo;
        hi = used & (sk > hi) ? sk : hi;
    }
    const vfloat m0 = vsum / (wsum > 0.0f ? wsum : 1.0f);
    const vfloat m1 = m0 < lo ? lo : m0;
    const vfloat m = m1 > hi ? hi : m1;
    const vfloat o = fg ? (wsum >= MIN_WEIGHT ? m : fallback) : 1.0f;
    VSTORE_ROW(out, i * width + j0, 1, width - j0, o);  /* the row's pixels that exist */
}
