/* hbao.cl — horizon-based ambient occlusion (Bavoil and Sainz 2008), stage `ao.hbao`.
 *
 * Per pixel p (position P, unit normal n, depth d), V = -P/|P|: DIRECTIONS directions with
 * azimuths psi_k = 2 pi (k + xi)/DIRECTIONS about V (noise.h; uniform in azimuth about V,
 * projection.h), o_k = cos psi e1 + sin psi e2. Elevations are measured from the plane
 * perpendicular to V (not eye-space Z, which is only right on the optical axis): a tap's
 * sin h = (D . V)/|D|, D = Q - P (horizon.h's tap). The horizon starts at the tangent
 * elevation t = -g (g the normal's angle in the slice, horizon.h) plus angle_bias, and along
 * the direction's STEPS taps (uniform with jitter, up to R f/(d - R) pixels) it rises:
 *     where sin h_j > sin h_{j-1}:  occ += W(r_j) (sin h_j - sin h_{j-1})
 *     W(r) = 1 - r^2/R^2 (FALLOFF = 1) or 1 (FALLOFF = 0); taps with r > R are ignored
 *     AO = clamp(1 - occ / DIRECTIONS, 0, 1)
 * With W = 1 and no bias this is the unweighted (solid-angle) occlusion of a height field.
 * Background pixels get exactly 1.
 *
 * Compile-time defines: DIRECTIONS, STEPS (>= 1), FALLOFF (0/1). Loops have compile-time
 * trip counts; no OpenCL builtin is called on x86 CPU compilers (PoCL vectorises).
 * Work-group: any 2-D shape (LOCAL_2D = 16x8), bounds-checked. No local memory.
 *
 * Buffers (row-major, row 0 = top): position, normal float[H*W*3] (packed float3, view
 *   space); depth float[H*W]; dirs float[64*64*2] (direction 0 of noise.h's table),
 *   jitter float[64*64];
 *   ao float[H*W] out.
 * Scalars: width, height, at, t (projection), radius (world units), rot_c, rot_s = cos, sin
 *   of 2 pi/DIRECTIONS (the step between directions), cos_bias, sin_bias
 *   (of angle_bias).
 */
#include "common.h"
#include "projection.h"
#include "noise.h"
#include "horizon.h"

#ifndef DIRECTIONS
#define DIRECTIONS 8
#endif
#ifndef STEPS
#define STEPS 4
#endif
#ifndef FALLOFF
#define FALLOFF 1
#endif
#define HBAO_MIN_PX 1.0f

__kernel void hbao(__global const float* restrict position,
                   __global const float* restrict normal,
                   __global const float* restrict depth,
                   __global const float* restrict dirs,
                   __global const float* restrict jitter,
                   __global float* restrict ao,
                   int width, int height, float at, float t, float radius,
                   float rot_c, float rot_s,
                   float cos_bias, float sin_bias)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    SLICE_PIXEL_SETUP(position, normal, depth, jitter, width, height, t, radius)
    const float inv_r2 = 1.0f / radius2;

    float occ = 0.0f;
    /* slice 0's direction from the noise table, the others by rotating it (rot_c, rot_s):
     * per-slice table loads let the SLP vectoriser pack slices together, which stops the
     * work-group vectoriser */
    float cp = dirs[2 * ni], sp = dirs[2 * ni + 1];
#if DIRECTIONS <= 16
#pragma unroll
#endif
    for (int k = 0; k < DIRECTIONS; ++k) {
        SLICE_FRAME(k, occ)
        /* tangent elevation -g plus the bias: sin(b - g), 1 where b - g passes pi/2 */
        const float sb = sin_bias * cosg - cos_bias * sing;
        const float cb = cos_bias * cosg + sin_bias * sing;
        float prev = cb < 0.0f ? 1.0f : sb;
#pragma unroll
        for (int s = 0; s < STEPS; ++s) {
            const float off = CLAO_SEQ(TAP_OFFSET_PX(s, STEPS, jit, extent, 1, HBAO_MIN_PX),
                                       prev + occ);
            float dx, dy, dz, d2;
            int ok;
            HORIZON_TAP(ok, dx, dy, dz, d2, normal, depth, width, height, at, t,
                        x0, y0, ux, uy, off, px, py, pz)
            const float inv = CLAO_RSQRT(ok ? d2 : 1.0f);
            const float sh = (dx * vx + dy * vy + dz * vz) * inv;
            const int rises = ok & (d2 <= radius2) & (sh > prev);
#if FALLOFF
            const float w = 1.0f - d2 * inv_r2;
#else
            const float w = 1.0f;
#endif
            occ += rises ? w * (sh - prev) : 0.0f;
            prev = rises ? sh : prev;
        }
    }
    const float a = 1.0f - occ / (float)DIRECTIONS;
    ao[idx] = fg ? CLAO_CLAMP01(a) : 1.0f;
}
