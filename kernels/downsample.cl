/* downsample.cl — the G-buffer at half resolution by a depth-aware pick (stage
 * `gbuffer.downsample`; numpy twin: clao/reference/downsample.py).
 *
 * Half-resolution pixel (i, j) covers full-resolution pixels (2i + di, 2j + dj), di, dj in
 * {0, 1} (those inside the image; the half size is ceil(W/2) x ceil(H/2)). It takes every
 * channel from ONE of them, never an average, so no position, depth or normal is made up
 * across an edge:
 *   PICK 0 (checkerboard): the nearest foreground tap where (i + j) is even, the farthest
 *          where it is odd, so both sides of a depth edge survive in the half image;
 *   PICK 1 (nearest): the nearest foreground tap; PICK 2 (farthest): the farthest one;
 *   PICK 3 (auto): on one smooth surface tap (0, 0), so a plane stays a plane on a
 *          regular grid (an alternating pick zig-zags a grazing floor into self-occlusion);
 *          across an edge, as PICK 0. Smooth: every tap foreground, with a normal within
 *          SMOOTH_COS of tap (0, 0)'s, on tap (0, 0)'s tangent plane within edge_tolerance
 *          of its depth (|n0 . (p - p0)| <= edge_tolerance * d0): a depth test alone would
 *          call every 2x2 of a grazing floor an edge.
 * Taps are visited in the order (0,0), (0,1), (1,0), (1,1) and a later one replaces the
 * pick only when strictly nearer (farther). Where no tap is foreground, the half pixel is
 * background, a copy of tap (0, 0). Motion (pixels) is halved with the pixel grid.
 *
 * Work-group: any 2-D shape (launched 16x8) over the half image, bounds-checked.
 * Buffers (row-major, row 0 = top): full-resolution inputs position, normal, albedo
 * float[H*W*3], depth, mask float[H*W], motion float[H*W*2]; the same at half size out.
 * Scalars: width, height (full), half_width, half_height; has_albedo, has_motion (0: that
 * input is absent and its output is not written); edge_tolerance (relative, PICK 3).
 * Define: PICK (0 to 3 as above).
 */
#include "common.h"

#ifndef PICK
#define PICK 3
#endif
#define SMOOTH_COS 0.9f     /* SMOOTH_COS in clao/reference/downsample.py */

__kernel void downsample_gbuffer(__global const float* restrict position,
                                 __global const float* restrict normal,
                                 __global const float* restrict albedo,
                                 __global const float* restrict depth,
                                 __global const float* restrict mask,
                                 __global const float* restrict motion,
                                 __global float* restrict o_position,
                                 __global float* restrict o_normal,
                                 __global float* restrict o_albedo,
                                 __global float* restrict o_depth,
                                 __global float* restrict o_mask,
                                 __global float* restrict o_motion,
                                 int width, int height, int half_width, int half_height,
                                 int has_albedo, int has_motion, float edge_tolerance)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= half_width || i >= half_height) return;
#if PICK == 0 || PICK == 3
    const int nearest = ((i + j) & 1) == 0;
#elif PICK == 1
    const int nearest = 1;
#else
    const int nearest = 0;
#endif
    int pick = (2 * i) * width + 2 * j;
    float best = 0.0f;
    int found = 0;
#if PICK == 3
    {
        const float d0 = depth[pick];
        const float3 p0 = vload3(pick, position), n0 = vload3(pick, normal);
        int smooth = CLAO_FOREGROUND(d0);
        for (int t = 1; t < 4; ++t) {
            const int ii = 2 * i + (t >> 1), jj = 2 * j + (t & 1);
            if (ii >= height || jj >= width) continue;
            const int k = ii * width + jj;
            if (!CLAO_FOREGROUND(depth[k])) { smooth = 0; continue; }
            const float3 p = vload3(k, position), n = vload3(k, normal);
            const float off = n0.x * (p.x - p0.x) + n0.y * (p.y - p0.y) + n0.z * (p.z - p0.z);
            if (n0.x * n.x + n0.y * n.y + n0.z * n.z < SMOOTH_COS
                || CLAO_ABS(off) > edge_tolerance * d0) smooth = 0;
        }
        if (smooth) found = 2;                 /* one smooth surface: keep tap (0, 0) */
    }
#endif
    for (int t = 0; t < 4 && found < 2; ++t) {
        const int ii = 2 * i + (t >> 1), jj = 2 * j + (t & 1);
        if (ii >= height || jj >= width) continue;
        const int k = ii * width + jj;
        const float d = depth[k];
        if (!CLAO_FOREGROUND(d)) continue;
        if (!found || (nearest ? d < best : d > best)) {
            best = d;
            pick = k;
            found = 1;
        }
    }
    const int o = i * half_width + j;
    vstore3(vload3(pick, position), o, o_position);
    vstore3(vload3(pick, normal), o, o_normal);
    if (has_albedo) vstore3(vload3(pick, albedo), o, o_albedo);
    o_depth[o] = depth[pick];
    o_mask[o] = mask[pick];
    if (has_motion) {
        o_motion[2 * o] = 0.5f * motion[2 * pick];
        o_motion[2 * o + 1] = 0.5f * motion[2 * pick + 1];
    }
}
