/* vbao_estimator.h — VBAO's estimator for one slice (Therrien, Levesque and Gilet 2023,
 * "Screen Space Indirect Lighting with Visibility Bitmask"): a 32-bit mask of occluded
 * sectors, each tap a slab of `thickness` behind its front point. Twin:
 * clao/reference/vbao.py. Needs slice_kernel.h first.
 *
 * Sectors are not uniform in angle (the paper's 1 - popcount/32 is neither cosine- nor
 * solid-angle-weighted): their edges are at equal steps of the slice's cosine measure,
 *     u(theta) = (F(g - pi/2) + sign(theta) F(theta)) / A,   A = cos g + g sin g,
 * with GTAO's F (horizon.h's slice_arc), so a slice's visible measure is
 * |n_p| A (1 - popcount/32).
 */
#ifndef CLAO_VBAO_ESTIMATOR_H
#define CLAO_VBAO_ESTIMATOR_H

/* the first tap, pixels out: clao/constants.py, given as -D (this is the fallback) */
#ifndef VBAO_MIN_PX
#define VBAO_MIN_PX 1.3f
#endif
#define VBAO_SECTORS 32         /* one bit of a uint per sector */

/* Number of set bits (the classic SWAR popcount: no builtin call on CPUs), per lane. */
CLAO_INLINE vuint vbao_popcount(vuint v)
{
    vuint x = v;
    x = x - ((x >> 1) & 0x55555555u);
    x = (x & 0x33333333u) + ((x >> 2) & 0x33333333u);
    x = (x + (x >> 4)) & 0x0F0F0F0Fu;
    return (x * 0x01010101u) >> 24;
}

/* round(32 u) of the slice angle with cosine c on `side`, in [0, 32]; the angle is first
 * clamped to the normal's half-circle (cos theta >= -side sin g), beyond which u would fall
 * again. f_lo = F(g - pi/2), inv_a = 1/A. */
CLAO_INLINE vint vbao_sector(vfloat c, float side, const SliceFrame* f, vfloat f_lo,
                             vfloat inv_a)
{
    const vfloat c0 = c > 1.0f ? 1.0f : c;
    const vfloat edge = -side * f->sing;
    const vfloat cc = c0 > edge ? c0 : edge;
    const vfloat h = clao_acos(cc) * side;
    const vfloat s = side * VSQRT(CLAO_MAX(1.0f - cc * cc, 0.0f));
    const vfloat u = (f_lo + side * slice_arc(h, cc, s, f->cosg, f->sing)) * inv_a;
    return VTO_INT((float)VBAO_SECTORS * CLAO_CLAMP01(u) + 0.5f);
}

/* The slice's cosine-weighted visible measure |n_p| A (1 - popcount/32): every tap within
 * the radius marks the sectors between its front point Q = P + D and its back point
 * D + thickness Q/|Q| (scaled by 1/thickness, so that thickness = inf is the view ray's
 * direction). `vis` (the running total) only chains the taps (CLAO_SEQ). The slice's
 * unoccluded measure |n_p| A is added to *vis_open (vbao.cl's NORMALIZE). */
CLAO_INLINE vfloat vbao_slice_visibility(__global const float* restrict normal,
                                        __global const float* restrict depth,
                                        SLICE_TAP_PARAMS,
                                        const SlicePixel* p, const SliceFrame* f, int steps,
                                        float inv_thickness, vfloat vis, vfloat* vis_open)
{
    const vfloat g0 = clao_acos(f->cosg);
    const vfloat g = f->sing < 0.0f ? -g0 : g0;
    const vfloat area = f->cosg + g * f->sing;         /* A = F(g - pi/2) + F(g + pi/2) */
    /* F(g - pi/2): cos = sin g, sin = -cos g */
    const vfloat f_lo = slice_arc(g - CLAO_HALF_PI, f->sing, -f->cosg, f->cosg, f->sing);
    const vfloat inv_a = area > 1e-12f ? 1.0f / area : 0.0f;
    vuint mask = 0u;
#pragma unroll
    for (int side_i = 0; side_i < 2; ++side_i) {
        const float side = side_i ? -1.0f : 1.0f;
        STEP_UNROLL
        for (int k = 0; k < STEP_TRIPS(steps); ++k) {
            const vfloat off = VSEQ(tap_offset_px(k, STEP_TRIPS(steps), p->jit, p->extent, 2,
                                                  VBAO_MIN_PX), VUTO_FLOAT(mask & 1u) + vis);
            HorizonTap tap;
            slice_tap(&tap, normal, depth, SLICE_TAP_ARGS, p, side * f->ux, side * f->uy, off);
            const vfloat inv = VRSQRT(tap.ok ? tap.d2 : 1.0f);
            const vfloat cf = (tap.dx * p->vx + tap.dy * p->vy + tap.dz * p->vz) * inv;
            const vfloat qx = p->px + tap.dx, qy = p->py + tap.dy, qz = p->pz + tap.dz;
            const vfloat q2 = qx * qx + qy * qy + qz * qz;
            const vfloat iq = VRSQRT(q2 > 1e-30f ? q2 : 1.0f);
            const vfloat bx = VSEQ(tap.dx * inv_thickness + qx * iq, cf);
            const vfloat by = tap.dy * inv_thickness + qy * iq;
            const vfloat bz = tap.dz * inv_thickness + qz * iq;
            const vfloat b2 = bx * bx + by * by + bz * bz;
            const vfloat cb = (bx * p->vx + by * p->vy + bz * p->vz)
                              * VRSQRT(b2 > 1e-30f ? b2 : 1.0f);
            const vint sf = vbao_sector(cf, side, f, f_lo, inv_a);
            const vint sb = vbao_sector(VSEQ(cb, VTO_FLOAT(sf)), side, f, f_lo, inv_a);
            const vint lo = sf < sb ? sf : sb, hi = sf < sb ? sb : sf;
            const vint count = hi - lo;
            /* uint lanes: 32-bit shifts per lane (OpenCL takes the count mod 32; the
             * selects cover count <= 0 and >= 32) */
            const vuint one = 1u;
            const vuint bits = count >= VBAO_SECTORS ? 0xFFFFFFFFu
                             : (count <= 0 ? 0u
                                : ((one << VAS_UINT(count)) - 1u) << VAS_UINT(lo));
            /* the radius cut on |D|, or XeGTAO's thin-occluder distance (slice_kernel.h) */
            mask |= (tap.ok & (slice_falloff_d2(&tap, p) <= p->radius2)) ? bits : 0u;
        }
    }
    *vis_open += f->npl * area;
    return f->npl * area * (1.0f - VUTO_FLOAT(vbao_popcount(mask)) * (1.0f / VBAO_SECTORS));
}

#endif
