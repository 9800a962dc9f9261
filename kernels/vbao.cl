/* vbao.cl — visibility-bitmask AO (Therrien, Levesque and Gilet 2023), stage `ao.vbao`.
 *
 * GTAO's slices (gtao.cl: azimuths uniform about V, STEPS taps per side, squared
 * distribution, search extent radius f/(d - radius)), but each slice keeps a 32-bit mask of
 * occluded sectors instead of two horizons. A tap within `radius` of P is a slab: its front
 * point Q and its back point Q + thickness Q/|Q| (along its view ray) subtend the slice
 * angles theta_f, theta_b (from V, sign = side); the interval between them, clamped to the
 * normal's half-circle [g - pi/2, g + pi/2], is marked occluded. Thin objects therefore no
 * longer hide everything behind them.
 *
 * Sectors are not uniform in angle (the paper's 1 - popcount/32 is neither cosine- nor
 * solid-angle-weighted): their edges are at equal steps of the slice's cosine measure,
 *     u(theta) = (F(g - pi/2) + sign(theta) F(theta)) / A,   A = cos g + g sin g,
 * with GTAO's F (horizon.h), so u runs 0..1 over the half-circle and the sector of an angle
 * is round(32 u). A slice contributes |n_p| A (1 - popcount/32), the cosine-weighted
 * visible measure, and AO = clamp(mean over slices, 0, 1). As thickness grows the slabs
 * reach the half-circle's edge and VBAO becomes GTAO with a hard cut (to 1/64 of A an
 * edge). Background pixels get exactly 1.
 *
 * Compile-time defines: SLICES, STEPS (>= 1). No OpenCL builtin on x86 CPU compilers
 * (acos, sqrt from horizon.h / projection.h; popcount by bit tricks); compile-time trip
 * counts. Work-group: any 2-D shape (LOCAL_2D), bounds-checked. No local memory.
 *
 * Buffers (row-major, row 0 = top): position, normal float[H*W*3]; depth float[H*W];
 *   dirs float[64*64*2] (slice 0 of noise.h's table), jitter float[64*64]; ao float[H*W] out.
 * Scalars: width, height, at, t, radius (world units), rot_c, rot_s = cos, sin of pi/SLICES
 *   (the step between slices), inv_thickness = 1/thickness
 * (0 for an infinite thickness).
 */
#include "common.h"
#include "projection.h"
#include "noise.h"
#include "horizon.h"

#ifndef SLICES
#define SLICES 3
#endif
#ifndef STEPS
#define STEPS 3
#endif
#define VBAO_MIN_PX 1.3f
#define VBAO_SECTORS 32

/* Helpers are statement macros (projection.h says why). */
#define VB_POPCOUNT(out, v) {                                                              \
    uint pc_x = (v);                                                                       \
    pc_x = pc_x - ((pc_x >> 1) & 0x55555555u);                                             \
    pc_x = (pc_x & 0x33333333u) + ((pc_x >> 2) & 0x33333333u);                             \
    pc_x = (pc_x + (pc_x >> 4)) & 0x0F0F0F0Fu;                                             \
    out = (pc_x * 0x01010101u) >> 24; }

/* out = round(32 u) of the slice angle with cosine c on `side`, in [0, 32]; the angle is
 * first clamped to the normal's half-circle (cos theta >= -side sin g), beyond which u
 * would fall again. */
#define VB_SECTOR(out, c, side, cosg, sing, f_lo, inv_a) {                                 \
    const float vs_c0 = (c) > 1.0f ? 1.0f : (c);                                           \
    const float vs_edge = -(side) * (sing);                                                \
    const float vs_cc = vs_c0 > vs_edge ? vs_c0 : vs_edge;                                 \
    float vs_h;                                                                            \
    CLAO_ACOS(vs_h, vs_cc)                                                                 \
    vs_h *= (side);                                                                        \
    const float vs_s = (side) * CLAO_SQRT(CLAO_MAX(1.0f - vs_cc * vs_cc, 0.0f));           \
    const float vs_u = ((f_lo) + (side) * SLICE_ARC(vs_h, vs_cc, vs_s, cosg, sing))        \
                       * (inv_a);                                                          \
    out = (int)((float)VBAO_SECTORS * CLAO_CLAMP01(vs_u) + 0.5f); }

__kernel void vbao(__global const float* restrict position,
                   __global const float* restrict normal,
                   __global const float* restrict depth,
                   __global const float* restrict dirs,
                   __global const float* restrict jitter,
                   __global float* restrict ao,
                   int width, int height, float at, float t, float radius,
                   float rot_c, float rot_s,
                   float inv_thickness)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    SLICE_PIXEL_SETUP(position, normal, depth, jitter, width, height, t, radius)

    float vis = 0.0f;
    /* slice 0's direction from the noise table, the others by rotating it (rot_c, rot_s):
     * per-slice table loads let the SLP vectoriser pack slices together, which stops the
     * work-group vectoriser */
    float cp = dirs[2 * ni], sp = dirs[2 * ni + 1];
#if SLICES <= 16
#pragma unroll
#endif
    for (int s = 0; s < SLICES; ++s) {
        SLICE_FRAME(s, vis)
        float g;
        CLAO_ACOS(g, cosg)
        g = sing < 0.0f ? -g : g;
        const float area = cosg + g * sing;             /* A = F(g - pi/2) + F(g + pi/2) */
        /* F(g - pi/2): cos = sin g, sin = -cos g */
        const float f_lo = SLICE_ARC(g - CLAO_HALF_PI, sing, -cosg, cosg, sing);
        const float inv_a = area > 1e-12f ? 1.0f / area : 0.0f;
        uint mask = 0u;
#pragma unroll
        for (int side_i = 0; side_i < 2; ++side_i) {
            const float side = side_i ? -1.0f : 1.0f;
#pragma unroll
            for (int k = 0; k < STEPS; ++k) {
                const float off = CLAO_SEQ(TAP_OFFSET_PX(k, STEPS, jit, extent, 2, VBAO_MIN_PX),
                                           (float)(mask & 1u) + vis);
                float dx, dy, dz, d2;
                int ok;
                HORIZON_TAP(ok, dx, dy, dz, d2, normal, depth, width, height, at, t,
                            x0, y0, side * ux, side * uy, off, px, py, pz)
                const float inv = CLAO_RSQRT(ok ? d2 : 1.0f);
                const float cf = (dx * vx + dy * vy + dz * vz) * inv;
                /* back point D + thickness Q/|Q| (Q = P + D), scaled by 1/thickness so
                 * that thickness = inf is the view ray's direction */
                const float qx = px + dx, qy = py + dy, qz = pz + dz;
                const float q2 = qx * qx + qy * qy + qz * qz;
                const float iq = CLAO_RSQRT(q2 > 1e-30f ? q2 : 1.0f);
                const float bx = CLAO_SEQ(dx * inv_thickness + qx * iq, cf);
                const float by = dy * inv_thickness + qy * iq;
                const float bz = dz * inv_thickness + qz * iq;
                const float b2 = bx * bx + by * by + bz * bz;
                const float cb = (bx * vx + by * vy + bz * vz)
                                 * CLAO_RSQRT(b2 > 1e-30f ? b2 : 1.0f);
                int sf, sb;
                VB_SECTOR(sf, cf, side, cosg, sing, f_lo, inv_a)
                VB_SECTOR(sb, CLAO_SEQ(cb, (float)sf), side, cosg, sing, f_lo, inv_a)
                const int lo = sf < sb ? sf : sb, hi = sf < sb ? sb : sf;
                const int count = hi - lo;
                const uint bits = count >= VBAO_SECTORS ? 0xFFFFFFFFu
                                : (count <= 0 ? 0u : ((1u << count) - 1u) << lo);
                mask |= (ok & (d2 <= radius2)) ? bits : 0u;
            }
        }
        uint occupied;
        VB_POPCOUNT(occupied, mask)
        vis += npl * area * (1.0f - (float)occupied * (1.0f / VBAO_SECTORS));
    }
    const float a = vis / (float)SLICES;
    ao[idx] = fg ? CLAO_CLAMP01(a) : 1.0f;
}
