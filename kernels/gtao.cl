/* gtao.cl — ground-truth ambient occlusion (Jimenez et al. 2016), stage `ao.gtao`.
 *
 * Per pixel p (view-space position P, unit normal n, depth d) with V = -P/|P|:
 * SLICES slices with azimuths psi_s = pi (s + xi)/SLICES about V (slice 0 from noise.h's
 * table, the others rotated by pi/SLICES; uniform in azimuth about V in the basis of
 * projection.h, so off-axis pixels are not biased), o_s = cos psi e1 + sin psi e2.
 * Along each slice's screen direction, STEPS taps per side (horizon.h, XeGTAO's squared
 * distribution plus 1.3 px, up to the extent radius f/(d - radius) pixels: the search reaches
 * occluders nearer the camera than P) give the horizons h1 <= 0 <= h2 from V, starting at
 * the normal's half-circle edges (so h1 >= g - pi/2, h2 <= g + pi/2). Taps farther than
 * `radius` from P never occlude; FALLOFF blends nearer ones towards the edge as XeGTAO does
 * (falloff_mul, falloff_add; 0 and 1 for a hard cut). Then
 *     a_hat = F(h1) + F(h2),  F(h) = 1/4 [-cos(2h - g) + cos g + 2 h sin g]
 *     AO = clamp((1/SLICES) sum_s |n_p| a_hat, 0, 1)                       (NORMALIZE 0)
 *     AO = sum_s |n_p| a_hat / sum_s |n_p| A,  A = cos g + g sin g           (NORMALIZE 1)
 * |n_p| A is the slice's a_hat with nothing in the way, and its mean over azimuth is 1
 * (horizon.h's slice_open_arc), so both estimate the same integral; but one slice's |n_p| A
 * runs from n.V to about pi/2 on a surface seen obliquely, and the plain mean, clamped at 1,
 * reads an open floor as occluded at 1-2 slices (camera 1 above it, 320x180: mean 0.82,
 * minimum 0.014 at 1 slice; 0.973 at 2). The ratio (the same slices' unoccluded measure as the
 * divisor: a ratio estimator, consistent as the slices grow) is exactly 1 wherever no tap
 * occludes and never exceeds 1. NORMALIZE 0 keeps the plain mean, which is unbiased
 * unclamped (CLAMP_ABOVE 0), for an accumulation over frames.
 * MULTIBOUNCE = 1 applies Jimenez's cubic fit with the albedo's luminance a:
 *     AO' = max(AO, ((AO x + y) AO + z) AO), x = 2.0404a - 0.3324, y = -4.7951a + 0.6417,
 *     z = 2.7552a + 0.6903.
 * Background pixels (depth +inf or not > 0) get exactly 1.
 * BENT_NORMAL = 1 also writes the bent normal (Jimenez 2016; XeGTAO's COMPUTE_BENT_NORMALS):
 * per slice the cosine-weighted mean direction of the visible arc [h1, h2],
 *     |n_p| int_{h1}^{h2} (cos t V + sin t o) cos(t - g) |sin t| dt
 * in closed form (horizon.h's SLICE_BENT_V/O), summed over slices and normalised; n where the
 * sum is ~0, 0 at background. On an open plane it is n. With BENT_NORMAL = 0 the ao code is
 * unchanged.
 *
 * LAYERS = 2 (depth2 connected) reads the second depth layer as each tap's true thickness
 * (gtao_estimator.h); DEPTH_MIP = 1 takes far taps from a depth MIP and THIN_OCCLUDER = 1
 * XeGTAO's thin-occluder distance (slice_kernel.h).
 *
 * The estimator is gtao_estimator.h; the pixel set-up, the slice loop and the loop counts
 * (SLICES, STEPS, or runtime) are slice_kernel.h's. Defines: FALLOFF (0/1, documents the
 * hard cut), NORMALIZE (0/1), MULTIBOUNCE (0/1), BENT_NORMAL (0/1). No OpenCL builtin is
 * called on x86 CPU compilers (acos and sqrt via horizon.h / projection.h). Work-items:
 * SLICE_PIXELS_PER_ITEM = P neighbouring pixels of a row each (8 in float8 lanes on CPUs, 1
 * on GPUs; slice_kernel.h), global size (ceil(W/P), H); work-group: any 2-D shape; the grid
 * may be padded, so the kernel bounds-checks (x = column j < width, y = row i < height).
 * No local memory.
 *
 * Buffers and scalars: slice_kernel.h's SLICE_KERNEL_PARAMS (rot_c, rot_s of pi/SLICES),
 * then
 *   albedo   float[H*W*3] (read only with MULTIBOUNCE; any buffer otherwise)
 *   bent     float[H*W*3] out (packed float3, view space; written only with BENT_NORMAL)
 *   falloff_mul, falloff_add (XeGTAO's falloff; 0 and 1 for a hard cut).
 */
#include "common.h"
#include "projection.h"
#include "slice_kernel.h"
#include "gtao_estimator.h"

#ifndef CLAMP_ABOVE
#define CLAMP_ABOVE 1      /* 0: AO above 1 kept (one slice's estimate), for accumulation */
#endif
#ifndef FALLOFF
#define FALLOFF 1
#endif
#ifndef NORMALIZE
#define NORMALIZE 1        /* 0: the plain mean over slices (XeGTAO's) */
#endif
#ifndef MULTIBOUNCE
#define MULTIBOUNCE 0
#endif
#ifndef BENT_NORMAL
#define BENT_NORMAL 0
#endif

__kernel void gtao(SLICE_KERNEL_PARAMS,
                   __global const float* restrict albedo,
                   __global float* restrict bent,
                   float falloff_mul, float falloff_add)
{
    SLICE_PIXEL_BEGIN(pix)

    vfloat vis = 0.0f;
#if NORMALIZE
    vfloat vis_open = 0.0f;
#endif
#if BENT_NORMAL
    vfloat bx = 0.0f, by = 0.0f, bz = 0.0f;
#endif
    SLICE_UNROLL
    for (int s = 0; s < SLICE_COUNT; ++s) {
        SliceFrame fr;
        slice_frame(&fr, &slice_cp, &slice_sp, s, vis, rot_c, rot_s, &pix);
        const vfloat c2 = gtao_horizon_cos(normal, depth, SLICE_TAP_ARGS, &pix, &fr, fr.ux,
                                           fr.uy, 1.0f, STEP_COUNT, falloff_mul, falloff_add);
        const vfloat c1 = gtao_horizon_cos(normal, depth, SLICE_TAP_ARGS, &pix, &fr,
                                           VSEQ(fr.ux, c2), fr.uy, -1.0f, STEP_COUNT,
                                           falloff_mul, falloff_add);
        vfloat s1, s2;
        vis += gtao_slice_visibility(c1, c2, &fr, &s1, &s2);
#if NORMALIZE
        vis_open += fr.npl * slice_open_arc(fr.cosg, fr.sing);
#endif
#if BENT_NORMAL
        gtao_slice_bent(&bx, &by, &bz, c1, s1, c2, s2, &pix, &fr);
#endif
    }
#if NORMALIZE
    const vfloat a0 = vis_open > 1e-20f ? vis / vis_open : 1.0f;
#else
    const vfloat a0 = vis * (1.0f / (float)SLICE_COUNT);
#endif
    const vfloat a1 = a0 > 0.0f ? a0 : 0.0f;
#if CLAMP_ABOVE
    vfloat a = a1 < 1.0f ? a1 : 1.0f;
#else
    vfloat a = a1;                                      /* unbiased per frame */
#endif
#if MULTIBOUNCE
    {
        const vint idx = pix.idx;
        const vfloat lum = 0.2126f * VLOAD(albedo, 3 * idx)
                           + 0.7152f * VLOAD(albedo, 3 * idx + 1)
                           + 0.0722f * VLOAD(albedo, 3 * idx + 2);
        a = gtao_multibounce(a, lum);
    }
#endif
    SLICE_STORE(ao, 1, 0, pix.fg ? a : 1.0f);
#if BENT_NORMAL
    {
        const vfloat bn_l2 = bx * bx + by * by + bz * bz;
        const vint bn_ok = bn_l2 > 1e-20f;
        const vfloat bn_inv = VRSQRT(bn_ok ? bn_l2 : 1.0f);
        SLICE_STORE(bent, 3, 0, pix.fg ? (bn_ok ? bx * bn_inv : pix.nx) : 0.0f);
        SLICE_STORE(bent, 3, 1, pix.fg ? (bn_ok ? by * bn_inv : pix.ny) : 0.0f);
        SLICE_STORE(bent, 3, 2, pix.fg ? (bn_ok ? bz * bn_inv : pix.nz) : 0.0f);
    }
#endif
}
