/* hbao.cl — horizon-based ambient occlusion (Bavoil and Sainz 2008), stage `ao.hbao`.
 *
 * Per pixel p (position P, unit normal n, depth d), V = -P/|P|: SLICES directions with
 * azimuths psi_k = 2 pi (k + xi)/SLICES about V (noise.h; uniform in azimuth about V,
 * projection.h), o_k = cos psi e1 + sin psi e2. Elevations are measured from the plane
 * perpendicular to V (not eye-space Z, which is only right on the optical axis): a tap's
 * sin h = (D . V)/|D|, D = Q - P (horizon.h's tap). The horizon starts at the tangent
 * elevation t = -g (g the normal's angle in the slice, horizon.h) plus angle_bias, and along
 * the direction's STEPS taps (uniform with jitter, up to R f/(d - R) pixels) it rises:
 *     where sin h_j > sin h_{j-1}:  occ += W(r_j) (sin h_j - sin h_{j-1})
 *     W(r) = 1 - r^2/R^2 (FALLOFF = 1) or 1 (FALLOFF = 0); taps with r > R are ignored
 *     AO = clamp(1 - occ / SLICES, 0, 1)
 * With W = 1 and no bias this is the unweighted (solid-angle) occlusion of a height field.
 * Background pixels get exactly 1.
 *
 * The estimator is hbao_estimator.h; the pixel set-up, the loop over directions (a
 * direction is a one-sided slice: SLICES of them) and the loop counts (SLICES, STEPS, or
 * runtime) are slice_kernel.h's. Define: FALLOFF (0/1). No OpenCL builtin is called on x86
 * CPU compilers. Work-items: SLICE_PIXELS_PER_ITEM = P neighbouring pixels of a row each
 * (8 on CPUs, 1 on GPUs; slice_kernel.h), global size (ceil(W/P), H); work-group: any 2-D
 * shape, bounds-checked. No local memory.
 *
 * Buffers and scalars: slice_kernel.h's SLICE_KERNEL_PARAMS (rot_c, rot_s of 2 pi/SLICES,
 * the step between directions), then cos_bias, sin_bias (of angle_bias).
 */
#include "common.h"
#include "projection.h"
#include "slice_kernel.h"
#include "hbao_estimator.h"

#ifndef FALLOFF
#define FALLOFF 1
#endif

__kernel void hbao(SLICE_KERNEL_PARAMS, float cos_bias, float sin_bias)
{
    SLICE_PIXEL_BEGIN(pix)
    const float inv_r2 = 1.0f / pix.radius2;

    vfloat occ = 0.0f;
    SLICE_UNROLL
    for (int k = 0; k < SLICE_COUNT; ++k) {
        SliceFrame fr;
        slice_frame(&fr, &slice_cp, &slice_sp, k, occ, rot_c, rot_s, &pix);
        hbao_direction_occlusion(&occ, normal, depth, SLICE_TAP_ARGS, &pix, &fr, STEP_COUNT, cos_bias,
                                 sin_bias, FALLOFF, inv_r2);
    }
    const vfloat a = 1.0f - occ / (float)SLICE_COUNT;
    SLICE_STORE(ao, 1, 0, pix.fg ? CLAO_CLAMP01(a) : 1.0f);
}
