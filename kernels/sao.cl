/* sao.cl — Scalable Ambient Obscurance (stage `ao.sao`): McGuire, Osman, Bukowski and
 * Hennessy 2011, "The Alchemy Screen-Space Ambient Obscurance Algorithm", with the
 * structure of McGuire, Mara and Luebke 2012, "Scalable Ambient Obscurance" (spiral taps,
 * depth MIP chain, positions and normals from depth).
 *
 * For pixel (i, j) with depth d (-z), C = d r(i, j) its view-space position (r the pixel's
 * view ray, z = -1) and n its unit normal (from the normal buffer, or reconstructed from
 * depth by depth_normals.h when NORMALS_FROM_DEPTH), SAMPLES taps lie on a spiral:
 *     alpha_k = (k + 1/2) / SAMPLES,  theta_k = 2 pi TURNS alpha_k + phi(i, j),
 *     tap pixel = (i, j) + trunc(alpha_k R_px (sin theta_k, cos theta_k))  (row, column),
 * with R_px = min(disk_scale / d, 1e6) the radius projected at C (disk_scale = radius H /
 * (2 t)) and phi the pixel's spin: one of SPIN_COUNT evenly spaced angles, picked by a hash of
 * (seed, pixel) (sampling.h). The tap's depth z is read from the depth MIP chain at level
 *     m = clamp(floor(log2(alpha_k R_px)) - LOG_MAX_OFFSET, 0, LEVELS - 1)
 * (texel (row >> m, column >> m), clamped to the level), and Q = z r(source) is its
 * position at the centre of the level-0 pixel that texel holds (depth_mip.cl's rotated
 * grid, unrolled: texel (a, b) of level m holds pixel (a 2^m + (b & 1) A_m + (a & 1) B_m,
 * b 2^m + (a & 1) A_m + (b & 1) B_m), A_m = 2^(m-1) + 2^(m-3) + ..., B_m = A_(m-1),
 * clamped to the image; clao/reference/depth_mip.py's pick_offsets). SAO's shader puts Q
 * at the tap pixel's own centre, up to 2^m - 1 pixels from where its depth was taken: on a
 * slanted surface that Q is off the surface by as many pixels' depth steps, towards or
 * away from C by the tap pixel's place in its 2^m block, and the surface occludes itself
 * in bands of period 2^m (streaks along floors, stripes on walls seen obliquely, as large
 * as bias = 0.01 lets through). With v = Q - C:
 *     AO = max(0, 1 - ao_scale * sum_k w_k max(0, v.n - bias d) / (v.v + epsilon))^CONTRAST
 * where ao_scale = 2 sigma / SAMPLES (the host folds sigma = intensity * radius in) and w_k
 * = [v.v < radius^2] (FALLOFF_SMOOTH = 0), or SAO's smooth falloff (1 - v.v / radius^2)^3
 * clamped at 0 (FALLOFF_SMOOTH = 1, the reference shader's (r^2 - v.v)^3 / r^6). McGuire
 * writes + bias z_C with z_C < 0; here d = -z_C > 0. Taps off the image or on background
 * are dropped (weight 0). Background pixels get AO exactly 1.
 *
 * Compile-time defines: SAMPLES (>= 1), LEVELS (MIP levels read, >= 1), LOG_MAX_OFFSET,
 * SPIN_COUNT (spins table entries, a power of two; the hash's top log2 bits pick one),
 * SPIN_BITS = log2(SPIN_COUNT), FALLOFF_SMOOTH (0/1), NORMALS_FROM_DEPTH (0/1), CONTRAST
 * (the exponent k, an integer >= 1: a product, no pow call).
 *
 * Written for PoCL's CPU work-group vectoriser as well as GPUs (as ssao.cl): the tap loop
 * has a compile-time trip count and is unrolled; each work-item runs straight-line code
 * (off-image, background and level choices are selected; the one conditional is the tap's
 * depth load); no OpenCL builtin is called on x86 CPU compilers (1/sqrt via depth_normals.h's
 * DN_RSQRT; trunc is the int conversion of a float bounded by the 1e6 cap; floor(log2) is
 * read from the float's exponent bits). PoCL first runs LLVM's SLP vectoriser on each
 * work-item's code, and any short vector it makes there stops the work-group vectoriser
 * (checked by tests/test_sao.py on PoCL). So nothing here invites it: the tap table is
 * (cos, alpha, sin) triples (neither consecutive taps' values nor a tap's cos and sin are
 * adjacent), per-pixel tables are rows, no & chain of compares or integer sum repeats per
 * tap (those are reductions SLP packs across the taps), no nested clamps, and the tap's
 * depth load sits under `if (on)` (an unconditional load at a computed index, one per tap,
 * is packed into a single gather across taps).
 * Work-group: any 2-D shape (launched as LOCAL_2D = 16x8); the global size is padded to it,
 * so the kernel bounds-checks (x = column j < width, y = row i < height). No local memory.
 *
 * Buffers (row-major, row 0 = top of the image):
 *   depth     float[H*W]      -z of the view-space position; +inf at background
 *   normal    float[H*W*3]    view-space unit normals, packed float3 (unread when
 *                             NORMALS_FROM_DEPTH; any buffer then)
 *   mip       float[...]      depth MIP chain, levels packed (filter.depth_mip); level 0 is
 *                             `depth`
 *   taps      float[SAMPLES*3]     per tap: cos 2 pi TURNS alpha_k, alpha_k, sin of the angle
 *   spins     float[SPIN_COUNT*2]  cos of each spin angle, then sin of each (constant)
 *   mip_info  int[5*LEVELS]        rows: element offset of each level in `mip`; its
 *                                  width; its height (level k: max(1, W >> k) x ...);
 *                                  A_k; B_k (the picked pixel's offsets, above)
 *   ao        float[H*W]      output accessibility in [0, 1]
 * Scalars: width, height, at = aspect tan(fov_y/2), t = tan(fov_y/2), shx, shy the principal
 * point's shift (common.h); radius (world units
 * > 0); disk_scale (pixels x world units); ao_scale; bias (per unit depth, >= 0); epsilon
 * (world units^2, > 0); seed_hash (hash_u32 of the node's seed).
 *
 * Work (SAO.work): streamed 8 B a pixel (depth read, ao written), and the normal's 12
 * unless NORMALS_FROM_DEPTH; taps SAMPLES a pixel, one depth read from the MIP level the
 * tap's radius picks (4 B); FLOPs 34 a tap (the spiral offset 6, the level 4, Q from the
 * tap's depth 6, v, v.v, v.n 12, the falloff and the sum 6; the source pixel's integer
 * arithmetic, ~12 operations, is not counted) and 40 a pixel (C, R_px, the
 * contrast power, the normal's normalisation), plus 36 with NORMALS_FROM_DEPTH (the
 * neighbours' positions, two cross products and their choice, depth_normals.h; its four
 * depth reads are coherent neighbours, not taps).
 */
#include "common.h"
#include "depth_normals.h"
#include "sampling.h"

#ifndef SAMPLES
#define SAMPLES 16
#endif
#ifndef LEVELS
#define LEVELS 6
#endif
#ifndef LOG_MAX_OFFSET
#define LOG_MAX_OFFSET 3
#endif
#ifndef SPIN_COUNT
#define SPIN_COUNT 64
#define SPIN_BITS 6
#endif
#ifndef FALLOFF_SMOOTH
#define FALLOFF_SMOOTH 0
#endif
#ifndef NORMALS_FROM_DEPTH
#define NORMALS_FROM_DEPTH 1
#endif
#ifndef CONTRAST
#define CONTRAST 1
#endif

__kernel void sao(__global const float* restrict depth,
                  __global const float* restrict normal,
                  __global const float* restrict mip,
                  __constant float* taps,
                  __constant float* spins,
                  __constant int* mip_info,
                  __global float* restrict ao,
                  int width, int height, float at, float t, float shx, float shy,
                  float radius, float disk_scale, float ao_scale,
                  float bias, float epsilon, uint seed_hash)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int idx = i * width + j;

    const float d0 = depth[idx];
    const int fg = dn_valid(d0);
    const float d = fg ? d0 : 1.0f;
    const float rx = dn_ray_x(j, width, at, shx), ry = dn_ray_y(i, height, t, shy);
    const float cx = rx * d, cy = ry * d;                 /* C; C.z = -d */

#if NORMALS_FROM_DEPTH
    float nx, ny, nz;
    depth_normal(depth, i, j, width, height, at, t, shx, shy, d, &nx, &ny, &nz);
#else
    float nx = normal[3 * idx], ny = normal[3 * idx + 1], nz = normal[3 * idx + 2];
    {   /* n = safe_normalize(n, +z) */
        const float l2 = nx * nx + ny * ny + nz * nz;
        const int ok = (l2 > CLAO_EPS) & (l2 < INFINITY);
        const float s = DN_RSQRT(ok ? l2 : 1.0f);
        nx = ok ? nx * s : 0.0f;
        ny = ok ? ny * s : 0.0f;
        nz = ok ? nz * s : 1.0f;
    }
#endif

    const uint h = hash_combine(seed_hash, (uint)idx);
    const int spin = (int)(h >> (32 - SPIN_BITS));
    /* cos and sin in two halves of the table: adjacent per-pixel gathers get merged into
     * a 2-wide load that PoCL's loop vectoriser cannot widen */
    const float sc = spins[spin], ss = spins[SPIN_COUNT + spin];
    /* R_px, the radius projected at C, pixels; capped so that every tap offset converts
     * to int (a nested clamp inside the tap loop would stop PoCL's vectoriser) */
    const float disk0 = disk_scale / d;
    const float disk = disk0 < 1e6f ? disk0 : 1e6f;
    const float r2 = radius * radius;
#if FALLOFF_SMOOTH
    const float inv_r2 = 1.0f / r2;
#endif
    const float bd = bias * d;

    /* r(column c) = c gx + hx, r(row i) = hy - i gy: dn_ray_x/y as multiply-adds */
    const float gx = 2.0f * at / (float)width, hx = at / (float)width - at + shx * at;
    const float gy = 2.0f * t / (float)height, hy = t - t / (float)height + shy * t;
    float sum = 0.0f;
#if SAMPLES <= 128
#pragma unroll
#endif
    for (int k = 0; k < SAMPLES; ++k) {
        /* (cos, alpha, sin) triples: see the header on the layout */
        const float c0 = taps[3 * k], s0 = taps[3 * k + 2];
        const float ssr = taps[3 * k + 1] * disk;       /* tap distance, pixels */
        const float ux = c0 * sc - s0 * ss;             /* cos(theta_k + phi): columns */
        const float uy = s0 * sc + c0 * ss;             /* sin(theta_k + phi): rows */
        const float ox = ssr * ux, oy = ssr * uy;       /* |.| <= 1e6: converts to int */
        const int tj0 = j + (int)ox, ti0 = i + (int)oy; /* trunc toward 0, as GLSL ivec2() */
        /* inside the image; a select, not an & of four compares (an & chain is a
         * reduction that LLVM's SLP pass vectorises across taps) */
        const int on = (uint)tj0 < (uint)width ? (uint)ti0 < (uint)height : 0;
        const int tj = on ? tj0 : 0, ti = on ? ti0 : 0;
        /* level = clamp(floor(log2(ssr)) - LOG_MAX_OFFSET, 0, LEVELS - 1): floor(log2) is
         * the exponent field for ssr >= 1 (below, the clamp gives 0 anyway); a sum of
         * comparisons would be an integer reduction that LLVM's SLP pass packs into short
         * vectors, which stop PoCL's work-group vectoriser */
        const int e0 = ((as_int(ssr) >> 23) & 0xff) - 127 - LOG_MAX_OFFSET;
        const int e1 = e0 > 0 ? e0 : 0;
        const int lvl = e1 < LEVELS - 1 ? e1 : LEVELS - 1;
        const int off = mip_info[lvl];                  /* rows of the table, as taps */
        const int lw = mip_info[LEVELS + lvl], lh = mip_info[2 * LEVELS + lvl];
        const int mj0 = tj >> lvl, mi0 = ti >> lvl;
        const int mj = mj0 < lw - 1 ? mj0 : lw - 1;
        const int mi = mi0 < lh - 1 ? mi0 : lh - 1;
        /* the level-0 pixel this texel holds (header): Q is rebuilt at its centre */
        const int pa = mip_info[3 * LEVELS + lvl], pb = mip_info[4 * LEVELS + lvl];
        const int si0 = (mi << lvl) + (mj & 1) * pa + (mi & 1) * pb;
        const int sj0 = (mj << lvl) + (mi & 1) * pa + (mj & 1) * pb;
        const int si = si0 < height - 1 ? si0 : height - 1;
        const int sj = sj0 < width - 1 ? sj0 : width - 1;
        /* a load under `if`: an unconditional one at a computed index, repeated for every
         * tap, is what the SLP pass packs into one gather across the taps */
        float z0 = INFINITY;
        if (on) z0 = mip[off + mi * lw + mj];
        const int valid = on & dn_valid(z0);
        const float z = valid ? z0 : d;
        /* r(source) by multiply-adds: dn_ray_x/y's divisions, per tap, cost more than the
         * rest */
        const float qx = ((float)sj * gx + hx) * z, qy = (hy - (float)si * gy) * z;
        const float vx = qx - cx, vy = qy - cy, vz = d - z;     /* v = Q - C, Q.z = -z */
        const float vv = vx * vx + vy * vy + vz * vz;
        const float vn0 = vx * nx + vy * ny + vz * nz - bd;
        const float vn = vn0 > 0.0f ? vn0 : 0.0f;
#if FALLOFF_SMOOTH
        const float g0 = 1.0f - vv * inv_r2;
        const float g = g0 > 0.0f ? g0 : 0.0f;
        const float w = g * g * g;
#else
        const float w = vv < r2 ? 1.0f : 0.0f;
#endif
        const float term = w * vn / (vv + epsilon);
        sum += valid ? term : 0.0f;
    }
    const float a0 = 1.0f - ao_scale * sum;
    const float a1 = a0 > 0.0f ? (a0 < 1.0f ? a0 : 1.0f) : 0.0f;
    float a = a1;
#pragma unroll
    for (int p = 1; p < CONTRAST; ++p) a *= a1;
    ao[idx] = fg ? a : 1.0f;
}
