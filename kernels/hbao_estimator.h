/* hbao_estimator.h — HBAO's estimator for one direction (Bavoil, Sainz and Dimitrov 2008,
 * "Image-Space Horizon-Based Ambient Occlusion"). Twin: clao/reference/hbao.py. Needs
 * slice_kernel.h first.
 *
 * Along a direction the horizon starts at the tangent elevation t (plus the angle bias) and
 * rises tap by tap; each rise adds the paper's occlusion increment
 *     W(r_j) (sin h_j - sin h_{j-1}),   W(r) = 1 - r^2/R^2 (falloff) or 1,
 * the discrete form of its AO = 1 - 1/(2 pi) int (sin h(theta) - sin t(theta)) W(theta) dtheta.
 * Elevations are measured from the plane perpendicular to V, so a tap's sin h is the
 * horizon cosine (D . V)/|D| of horizon.h.
 */
#ifndef CLAO_HBAO_ESTIMATOR_H
#define CLAO_HBAO_ESTIMATOR_H

/* the first tap, pixels out: clao/constants.py, given as -D (this is the fallback) */
#ifndef HBAO_MIN_PX
#define HBAO_MIN_PX 1.0f
#endif

/* Adds one direction's occlusion, sum_j W(r_j) (sin h_j - sin h_{j-1}) over its rising
 * taps (uniform distribution with jitter, up to the search extent), to the running total
 * `occ`. cos_bias, sin_bias: of the angle bias; falloff 1 or 0; inv_r2 = 1/R^2. */
CLAO_INLINE void hbao_direction_occlusion(vfloat* occ, __global const float* restrict normal,
                                          __global const float* restrict depth,
                                          SLICE_TAP_PARAMS,
                                          const SlicePixel* p, const SliceFrame* f, int steps,
                                          float cos_bias, float sin_bias, int falloff,
                                          float inv_r2)
{
    /* tangent elevation -g plus the bias: sin(b - g), 1 where b - g passes pi/2 */
    const vfloat sb = sin_bias * f->cosg - cos_bias * f->sing;
    const vfloat cb = cos_bias * f->cosg + sin_bias * f->sing;
    vfloat prev = cb < 0.0f ? 1.0f : sb;
    STEP_UNROLL
    for (int s = 0; s < STEP_TRIPS(steps); ++s) {
        const vfloat off = VSEQ(tap_offset_px(s, STEP_TRIPS(steps), p->jit, p->extent, 1,
                                              HBAO_MIN_PX), prev + *occ);
        HorizonTap tap;
        slice_tap(&tap, normal, depth, SLICE_TAP_ARGS, p, f->ux, f->uy, off);
        const vfloat inv = VRSQRT(tap.ok ? tap.d2 : 1.0f);
        const vfloat sh = (tap.dx * p->vx + tap.dy * p->vy + tap.dz * p->vz) * inv;
        /* the attenuation's r^2: |D|^2, or XeGTAO's thin-occluder distance (slice_kernel.h) */
        const vfloat fd2 = slice_falloff_d2(&tap, p);
        const vint rises = tap.ok & (fd2 <= p->radius2) & (sh > prev);
        const vfloat w = falloff ? 1.0f - fd2 * inv_r2 : (vfloat)(1.0f);
        *occ += rises ? w * (sh - prev) : 0.0f;
        prev = rises ? sh : prev;
    }
}

#endif
