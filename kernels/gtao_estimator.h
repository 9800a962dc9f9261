/* gtao_estimator.h — GTAO's estimator for one slice (Jimenez, Wu, Pesce and Jarabo 2016,
 * "Practical Realtime Strategies for Accurate Indirect Occlusion"; XeGTAO's sampling).
 * Twin: clao/reference/gtao.py. Needs slice_kernel.h first.
 *
 * Per side of a slice the horizon is the largest horizon cosine over the side's taps, each
 * blended towards the normal's half-circle edge by its distance falloff (gtao_horizon_cos);
 * the slice's visibility is the paper's inner integral a-hat between the two horizons
 * (gtao_slice_visibility), and its bent normal the cosine-weighted mean visible direction
 * (gtao_slice_bent). Multi-bounce is the paper's cubic fit from albedo (gtao_multibounce).
 */
#ifndef CLAO_GTAO_ESTIMATOR_H
#define CLAO_GTAO_ESTIMATOR_H

/* the first tap, pixels out: clao/constants.py, given as -D (this is the fallback) */
#ifndef GTAO_MIN_PX
#define GTAO_MIN_PX 1.3f
#endif

/* GTAO's horizon cosine along one side (side = +1 or -1) of a slice, screen direction
 * (ux, uy): starting from the normal's half-circle edge lo = -side sin g, the largest
 * cos theta of `steps` taps (XeGTAO's squared distribution), each blended towards lo by its
 * distance weight w (XeGTAO: lerp(lo, cos theta, w)); w = clamp01(|D| falloff_mul +
 * falloff_add) within `radius` of P and 0 beyond (falloff_mul = 0, falloff_add = 1: a hard
 * cut). */
CLAO_INLINE vfloat gtao_horizon_cos(__global const float* restrict normal,
                                   __global const float* restrict depth, SLICE_TAP_PARAMS,
                                   const SlicePixel* p,
                                   const SliceFrame* f, vfloat ux, vfloat uy, float side,
                                   int steps, float falloff_mul, float falloff_add)
{
    const vfloat lo = -side * f->sing;
    vfloat best = lo;
    STEP_UNROLL
    for (int k = 0; k < STEP_TRIPS(steps); ++k) {
        const vfloat off = VSEQ(tap_offset_px(k, STEP_TRIPS(steps), p->jit, p->extent, 2,
                                              GTAO_MIN_PX), best);
        HorizonTap tap;
        slice_tap(&tap, normal, depth, SLICE_TAP_ARGS, p, side * ux, side * uy, off);
        const vfloat inv = VRSQRT(tap.ok ? tap.d2 : 1.0f);
        const vfloat hc = (tap.dx * p->vx + tap.dy * p->vy + tap.dz * p->vz) * inv;
#if THIN_OCCLUDER
        /* XeGTAO's falloffBase: the distance with its view-axis part times thin_z */
        const vfloat fd2 = slice_falloff_d2(&tap, p);
        const vfloat w0 = VSQRT(fd2) * falloff_mul + falloff_add;
        const vfloat w = (tap.ok & (fd2 <= p->radius2)) ? CLAO_CLAMP01(w0) : 0.0f;
#else
        const vfloat w0 = tap.d2 * inv * falloff_mul + falloff_add;
        const vfloat w = (tap.ok & (tap.d2 <= p->radius2)) ? CLAO_CLAMP01(w0) : 0.0f;
#endif
        const vfloat shc = lo + (hc - lo) * w;
#if LAYERS == 2
        /* true thickness (Mara et al. 2016): the tap raises the horizon only where the
         * slice's current horizon ray meets its slab [Q, B] or passes in front of it, i.e.
         * B is at or below that horizon (cos of B <= best); where the ray passes behind B
         * the tap is a floating thin occluder with free space under it, not counted */
        const vfloat cbk = slice_back_cos(&tap, depth2, p, side * ux, side * uy, off);
        best = (shc > best) & (cbk <= best) ? shc : best;
#else
        best = shc > best ? shc : best;
#endif
    }
    return best;
}

/* The slice's visibility a-hat = F(h1) + F(h2) (horizon.h's slice_arc) for the horizon
 * cosines c1 (side -1) and c2 (side +1), times |n_p|: the paper's inner integral
 * int_{h1}^{h2} cos(t - g) |sin t| dt. Also gives sin h1, sin h2 for the bent normal. */
CLAO_INLINE vfloat gtao_slice_visibility(vfloat c1, vfloat c2, const SliceFrame* f,
                                         vfloat* s1, vfloat* s2)
{
    const vfloat h2 = clao_acos(c2);
    const vfloat h1 = -clao_acos(c1);
    *s2 = VSQRT(CLAO_MAX(1.0f - c2 * c2, 0.0f));
    *s1 = -VSQRT(CLAO_MAX(1.0f - c1 * c1, 0.0f));
    return f->npl * (slice_arc(h1, c1, *s1, f->cosg, f->sing)
                     + slice_arc(h2, c2, *s2, f->cosg, f->sing));
}

/* The slice's cosine-weighted visible direction times |n_p|, in view space, added to b. */
CLAO_INLINE void gtao_slice_bent(vfloat* bx, vfloat* by, vfloat* bz, vfloat c1, vfloat s1,
                                 vfloat c2, vfloat s2, const SlicePixel* p,
                                 const SliceFrame* f)
{
    const vfloat bn_v = f->npl * (slice_bent_v(c1, s1, f->cosg, f->sing)
                                  + slice_bent_v(c2, s2, f->cosg, f->sing));
    const vfloat bn_o = f->npl * (slice_bent_o(c1, s1, f->cosg, f->sing)
                                  + slice_bent_o(c2, s2, f->cosg, f->sing));
    *bx += bn_v * p->vx + bn_o * f->ox;
    *by += bn_v * p->vy + bn_o * f->oy;
    *bz += bn_v * p->vz + bn_o * f->oz;
}

/* Jimenez et al. 2016's multi-bounce fit from the albedo's luminance a:
 *   AO' = max(AO, ((AO x + y) AO + z) AO), x = 2.0404a - 0.3324, y = -4.7951a + 0.6417,
 *   z = 2.7552a + 0.6903. */
CLAO_INLINE vfloat gtao_multibounce(vfloat a, vfloat lum)
{
    const vfloat ca = 2.0404f * lum - 0.3324f, cb = -4.7951f * lum + 0.6417f;
    const vfloat cc = 2.7552f * lum + 0.6903f;
    const vfloat m = ((a * ca + cb) * a + cc) * a;
    return CLAO_CLAMP01(CLAO_MAX(a, m));
}

#endif
