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
 *   dirs float[64*64*SLICES*2], jitter float[64*64] (noise.h); ao float[H*W] out.
 * Scalars: width, height, at, t, radius (world units), inv_thickness = 1/thickness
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

inline uint vb_popcount(uint x) {
    x = x - ((x >> 1) & 0x55555555u);
    x = (x & 0x33333333u) + ((x >> 2) & 0x33333333u);
    x = (x + (x >> 4)) & 0x0F0F0F0Fu;
    return (x * 0x01010101u) >> 24;
}

/* Sector index round(32 u) of the slice angle with cosine c on `side`, in [0, 32]; the
 * angle is first clamped to the normal's half-circle (cos theta >= -side sin g), beyond
 * which u would fall again. */
inline int vb_sector(float c, float side, float cosg, float sing, float f_lo, float inv_a) {
    const float c0 = c > 1.0f ? 1.0f : c;
    const float edge = -side * sing;
    const float cc = c0 > edge ? c0 : edge;
    const float h = side * clao_acos(cc);
    const float s = side * CLAO_SQRT(CLAO_MAX(1.0f - cc * cc, 0.0f));
    const float u = (f_lo + side * slice_arc(h, cc, s, cosg, sing)) * inv_a;
    const float x = (float)VBAO_SECTORS * CLAO_CLAMP01(u) + 0.5f;
    return (int)x;
}

__kernel void vbao(__global const float* restrict position,
                   __global const float* restrict normal,
                   __global const float* restrict depth,
                   __global const float* restrict dirs,
                   __global const float* restrict jitter,
                   __global float* restrict ao,
                   int width, int height, float at, float t, float radius,
                   float inv_thickness)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int idx = i * width + j;
    const float d = depth[idx];
    const int fg = (d < INFINITY) & (d > 0.0f);

    const float px = position[3 * idx], py = position[3 * idx + 1], pz = position[3 * idx + 2];
    float nx = normal[3 * idx], ny = normal[3 * idx + 1], nz = normal[3 * idx + 2];
    {   /* n = safe_normalize(n, +z) */
        const float l2 = nx * nx + ny * ny + nz * nz;
        const int ok = (l2 > CLAO_EPS) & (l2 < INFINITY);
        const float s = CLAO_RSQRT(ok ? l2 : 1.0f);
        nx = ok ? nx * s : 0.0f;
        ny = ok ? ny * s : 0.0f;
        nz = ok ? nz * s : 1.0f;
    }
    float vx, vy, vz, e1x, e1y, e1z, e2x, e2y, e2z;
    view_vector(px, py, pz, &vx, &vy, &vz);
    view_basis(vx, vy, vz, &e1x, &e1y, &e1z, &e2x, &e2y, &e2z);
    const float f_px = 0.5f * (float)height / t;
    const float extent = search_extent_px(radius, fg ? d : 1.0f, f_px,
                                          (float)(width + height));
    const float x0 = (float)j + 0.5f, y0 = (float)i + 0.5f;
    const int ni = noise_index(i, j);
    const float jit = jitter[ni];
    const float radius2 = radius * radius;
    const float nv = nx * vx + ny * vy + nz * vz;

    float vis = 0.0f;
#if SLICES <= 16
#pragma unroll
#endif
    for (int s = 0; s < SLICES; ++s) {
        const float cp = dirs[2 * (ni * SLICES + s)], sp = dirs[2 * (ni * SLICES + s) + 1];
        const float ox = cp * e1x + sp * e2x, oy = cp * e1y + sp * e2y, oz = cp * e1z + sp * e2z;
        float ux, uy;
        slice_screen_direction(ox, oy, oz, vx, vy, vz, &ux, &uy);
        float npl, cosg, sing;
        slice_normal(nv, nx * ox + ny * oy + nz * oz, &npl, &cosg, &sing);
        const float g = sing < 0.0f ? -clao_acos(cosg) : clao_acos(cosg);
        const float area = cosg + g * sing;             /* A = F(g - pi/2) + F(g + pi/2) */
        /* F(g - pi/2): cos = sin g, sin = -cos g */
        const float f_lo = slice_arc(g - CLAO_HALF_PI, sing, -cosg, cosg, sing);
        const float inv_a = area > 1e-12f ? 1.0f / area : 0.0f;
        uint mask = 0u;
        for (int side_i = 0; side_i < 2; ++side_i) {
            const float side = side_i ? -1.0f : 1.0f;
            for (int k = 0; k < STEPS; ++k) {
                const float off = tap_offset_px(k, STEPS, jit, extent, 2, VBAO_MIN_PX);
                float dx, dy, dz, d2;
                const int ok = horizon_tap(position, normal, depth, width, height, at, t,
                                           x0, y0, side * ux, side * uy, off, px, py, pz,
                                           &dx, &dy, &dz, &d2);
                const float inv = CLAO_RSQRT(ok ? d2 : 1.0f);
                const float cf = (dx * vx + dy * vy + dz * vz) * inv;
                /* back point D + thickness Q/|Q| (Q = P + D), scaled by 1/thickness so
                 * that thickness = inf is the view ray's direction */
                const float qx = px + dx, qy = py + dy, qz = pz + dz;
                const float q2 = qx * qx + qy * qy + qz * qz;
                const float iq = CLAO_RSQRT(q2 > 1e-30f ? q2 : 1.0f);
                const float bx = dx * inv_thickness + qx * iq;
                const float by = dy * inv_thickness + qy * iq;
                const float bz = dz * inv_thickness + qz * iq;
                const float b2 = bx * bx + by * by + bz * bz;
                const float cb = (bx * vx + by * vy + bz * vz) * CLAO_RSQRT(b2 > 1e-30f ? b2 : 1.0f);
                const int sf = vb_sector(cf, side, cosg, sing, f_lo, inv_a);
                const int sb = vb_sector(cb, side, cosg, sing, f_lo, inv_a);
                const int lo = sf < sb ? sf : sb, hi = sf < sb ? sb : sf;
                const int count = hi - lo;
                const uint bits = count >= VBAO_SECTORS ? 0xFFFFFFFFu
                                : (count <= 0 ? 0u : ((1u << count) - 1u) << lo);
                mask |= (ok & (d2 <= radius2)) ? bits : 0u;
            }
        }
        vis += npl * area * (1.0f - (float)vb_popcount(mask) * (1.0f / VBAO_SECTORS));
    }
    const float a = vis / (float)SLICES;
    ao[idx] = fg ? CLAO_CLAMP01(a) : 1.0f;
}
