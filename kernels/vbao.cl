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
 * visible measure, and AO = that sum over the slices' unoccluded sum of |n_p| A (NORMALIZE
 * 1: exactly 1 where no tap occludes, at any slice count; gtao.cl says why), or
 * clamp(mean over slices, 0, 1) (NORMALIZE 0). As thickness grows the slabs
 * reach the half-circle's edge and VBAO becomes GTAO with a hard cut (to 1/64 of A an
 * edge). Background pixels get exactly 1.
 *
 * The estimator is vbao_estimator.h; the pixel set-up, the slice loop and the loop counts
 * (SLICES, STEPS, or runtime) are slice_kernel.h's. No OpenCL builtin on x86 CPU compilers
 * (acos, sqrt from horizon.h / projection.h; popcount by bit tricks, per 32-bit lane of a
 * uint8 in the float8 form). Work-items: SLICE_PIXELS_PER_ITEM = P neighbouring pixels of a
 * row each (8 on CPUs, 1 on GPUs; slice_kernel.h), global size (ceil(W/P), H); work-group:
 * any 2-D shape, bounds-checked. No local memory.
 *
 * Buffers and scalars: slice_kernel.h's SLICE_KERNEL_PARAMS (rot_c, rot_s of pi/SLICES),
 * then inv_thickness = 1/thickness (0 for an infinite thickness).
 */
#include "common.h"
#include "projection.h"
#include "slice_kernel.h"
#include "vbao_estimator.h"

#ifndef NORMALIZE
#define NORMALIZE 1        /* 0: the plain mean over slices */
#endif

__kernel void vbao(SLICE_KERNEL_PARAMS, float inv_thickness)
{
    SLICE_PIXEL_BEGIN(pix)

    vfloat vis = 0.0f, vis_open = 0.0f;
    SLICE_UNROLL
    for (int s = 0; s < SLICE_COUNT; ++s) {
        SliceFrame fr;
        slice_frame(&fr, &slice_cp, &slice_sp, s, vis, rot_c, rot_s, &pix);
        vis += vbao_slice_visibility(normal, depth, SLICE_TAP_ARGS, &pix, &fr, STEP_COUNT,
                                     inv_thickness, vis, &vis_open);
    }
#if NORMALIZE
    const vfloat a = vis_open > 1e-20f ? vis / vis_open : 1.0f;
#else
    const vfloat a = vis / (float)SLICE_COUNT;
#endif
    SLICE_STORE(ao, 1, 0, pix.fg ? CLAO_CLAMP01(a) : 1.0f);
}
