/* crease.cl — `ao.crease`: depth-only crease darkening by unsharp masking of the depth
 * buffer (Luft, Colditz and Deussen 2006). Per pixel p with depth d, the Gaussian-weighted
 * mean offset of the neighbours' depths, delta = sum w (d_n - d) / sum w, over the
 * (2·CREASE_HALF+1)² window. Neighbours are taken in pairs p+o, p-o, and a pair whose
 * either depth differs from d by more than `radius` (another surface, or background) is
 * left out whole: a one-sided cut would turn a steep open plane into a false crease, while
 * each kept pair sums to >= 0 on any plane. delta < 0 means the neighbourhood is nearer
 * than p: p lies in a crease. AO = clamp(1 - strength · max(0, -delta - eps·d) /
 * radius, 0, 1), with eps = CREASE_REL_EPS absorbing float32 rounding of the depths, so an
 * open plane (whose depth is convex in screen space: delta >= 0) is exactly 1.
 *
 * Work-group: any 2-D shape (clao launches 16x8); one work-item per pixel, bounds-checked.
 * Layout: depth float[H*W] row-major, row 0 at the top, +INFINITY at background;
 * weights float[(2·CREASE_HALF+1)²] row-major (dy, dx), from the host; ao float[H*W].
 * Compile-time: CREASE_HALF (window half-size, pixels), CREASE_REL_EPS (float).
 * The inner loop is builtin-free (PoCL vectorises it); common.h comes from clao.
 */
#include "common.h"

__kernel void crease(__global const float* depth, __constant float* weights,
                     __global float* ao, int width, int height, float radius, float strength)
{
    const int x = get_global_id(0);
    const int y = get_global_id(1);
    if (x >= width || y >= height) return;
    const int idx = y * width + x;
    const float d = depth[idx];
    if (is_background(d)) { ao[idx] = 1.0f; return; }
    const float r2 = radius * radius;
    float wsum = 0.0f, dsum = 0.0f;
    for (int dy = -CREASE_HALF; dy <= CREASE_HALF; ++dy) {
        const int ya = y + dy, yb = y - dy;
        if (ya < 0 || ya >= height || yb < 0 || yb >= height) continue;
        for (int dx = -CREASE_HALF; dx <= CREASE_HALF; ++dx) {
            const int xa = x + dx, xb = x - dx;
            if (xa < 0 || xa >= width || xb < 0 || xb >= width) continue;
            const float da = depth[ya * width + xa] - d;
            const float db = depth[yb * width + xb] - d;
            /* the pair p+o, p-o counts only if both lie on p's surface: false for
             * background (+inf, NaN, depth <= 0) and other surfaces on either side */
            const int keep = da * da <= r2 && db * db <= r2 && da + d > 0.0f && db + d > 0.0f;
            const float w = keep ? weights[(dy + CREASE_HALF) * (2 * CREASE_HALF + 1)
                                           + dx + CREASE_HALF] : 0.0f;
            wsum += w;
            dsum += keep ? w * da : 0.0f;
        }
    }
    const float delta = dsum / wsum;             /* wsum >= the centre's weight, 1 */
    const float crease = fmax(-delta - CREASE_REL_EPS * d, 0.0f);
    ao[idx] = clamp01(1.0f - strength * crease / radius);
}
