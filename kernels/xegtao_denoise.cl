/* xegtao_denoise.cl — XeGTAO's edge-aware 3x3 denoise pass (stage `filter.xegtao_denoise`),
 * the denoiser that GTAO and VBAO ship with (XeGTAO.hlsli, XeGTAO_CalculateEdges and
 * XeGTAO_Denoise).
 *
 * Edges of pixel c against its left/right/top/bottom neighbours, from view depth z:
 *     e = z_nbr - z_c,  slope_LR = (e_R - e_L)/2,  slope_TB = (e_B - e_T)/2,
 *     e' = min(|e|, |e + (slope_LR, -slope_LR, slope_TB, -slope_TB)|),
 *     edge = clamp01(1.25 - e' / (0.011 z_c))            (1: same surface, 0: an edge)
 * A neighbour outside the image or on background has edge 0 (and weight 0 below, where
 * XeGTAO's leak would lift it). Then, as XeGTAO:
 *     E_c *= (E_L.R, E_R.L, E_T.B, E_B.T)               (both sides must agree)
 *     E_c = clamp01(E_c + clamp01(4 - 2.5 - sum E_c) / 1.5 * 0.5)  (a little leak when
 *                                                       three or four edges cut c off)
 *     w_TL = 0.425 (E_c.L E_L.T + E_c.T E_T.L), and likewise TR, BL, BR
 *     out = (beta ao_c + sum_nbr w ao_nbr) / (beta + sum w)
 * beta = blur_beta on the final pass, blur_beta / 5 on earlier ones (host's choice).
 * Background pixels (depth +inf or not > 0) pass through unchanged.
 *
 * Work-items: each denoises XE_PIXELS_PER_ITEM = P neighbouring pixels of one row, (i,
 * Px .. Px+P-1) for global id (x, i), written once on kernels/lanes.h's vfloat / vint:
 * P = 8 on CPUs (float8 lanes; every read is eight scalar loads, no gather, so the speed
 * does not hang on whether the runtime vectorises across work-items: PoCL on LLVM 14 does
 * not for AMD's znver3 target), P = 1 on SIMT GPUs; the host picks P per device
 * (clao/core/schedule.py's pixels_per_item). Lanes past the right edge compute the edge
 * pixel and are not stored. Work-group: any 2-D shape; the grid is padded, every
 * work-item bounds-checks. Builtin-free on x86 CPU compilers (common.h, lanes.h).
 * Buffers (row-major): src float[H*W] (AO), depth float[H*W] (-z, +inf background),
 * out float[H*W] (must not alias src). Scalars: width, height, beta.
 *
 * Work (XeGTAODenoise.work): streamed 12 B a pixel; no taps (its 12 depth reads, the
 * radius-2 diamond the neighbours' edges need, and 8 AO reads, the 3x3 ring, are coherent
 * neighbours the cache serves); FLOPs 150 a pixel (five pixels' edges at 16 each, the
 * agreement products and leak 14, four corner weights 16, the weighted sum 20).
 */
#include "common.h"

#ifndef XE_PIXELS_PER_ITEM
#define XE_PIXELS_PER_ITEM 1
#endif
#if XE_PIXELS_PER_ITEM != 8 && XE_PIXELS_PER_ITEM != 1
#error "xegtao_denoise.cl denoises XE_PIXELS_PER_ITEM = 1 or 8 pixels per work-item"
#endif
#define CLAO_LANES XE_PIXELS_PER_ITEM
#include "lanes.h"

#define XE_ABS(x) ((x) < 0.0f ? -(x) : (x))
#define XE_MIN(a, b) ((a) < (b) ? (a) : (b))
#define XE_CLAMP01(x) ((x) > 0.0f ? ((x) < 1.0f ? (x) : 1.0f) : 0.0f)

/* Helpers are statement macros on lanes (row i scalar, column J a vint): PoCL's vectoriser
 * gives up on helper functions that return values (see projection.h). Masks are vints
 * (-1/0 on vectors, 1/0 on scalars: lanes.h), only combined with & and used in selects. */

/* out = depth of (i, J), +inf outside the image or at background. */
#define XE_DEPTH(out, i, J) {                                                              \
    const vint xd_in = ((vint)(i) >= 0) & ((vint)(i) < height) & ((J) >= 0) & ((J) < width); \
    const vint xd_k = xd_in ? (vint)(i) * width + (J) : (vint)(0);                         \
    const vfloat xd_z = VLOAD(depth, xd_k);                                                \
    out = (xd_in & (xd_z < INFINITY) & (xd_z > 0.0f)) ? xd_z : (vfloat)(INFINITY); }

/* XeGTAO_CalculateEdges of pixel (i, J): (l, r, t, b) in [0, 1]. */
#define XE_EDGES(i, J, l, r, t, b) {                                                       \
    vfloat xe_zc, xe_zl, xe_zr, xe_zt, xe_zb;                                              \
    XE_DEPTH(xe_zc, i, J) XE_DEPTH(xe_zl, i, (J) - 1) XE_DEPTH(xe_zr, i, (J) + 1)          \
    XE_DEPTH(xe_zt, (i) - 1, J) XE_DEPTH(xe_zb, (i) + 1, J)                                \
    const vint xe_okc = xe_zc < INFINITY;                                                  \
    const vint xe_okl = xe_okc & (xe_zl < INFINITY), xe_okr = xe_okc & (xe_zr < INFINITY); \
    const vint xe_okt = xe_okc & (xe_zt < INFINITY), xe_okb = xe_okc & (xe_zb < INFINITY); \
    const vfloat xe_el = xe_okl ? xe_zl - xe_zc : 0.0f, xe_er = xe_okr ? xe_zr - xe_zc : 0.0f; \
    const vfloat xe_et = xe_okt ? xe_zt - xe_zc : 0.0f, xe_eb = xe_okb ? xe_zb - xe_zc : 0.0f; \
    /* a slope needs both sides; with one missing it is taken as 0 */                      \
    const vfloat xe_slr = (xe_okl & xe_okr) ? (xe_er - xe_el) * 0.5f : 0.0f;               \
    const vfloat xe_stb = (xe_okt & xe_okb) ? (xe_eb - xe_et) * 0.5f : 0.0f;               \
    const vfloat xe_inv = xe_okc ? 1.0f / (xe_zc * 0.011f) : 0.0f;                         \
    const vfloat xe_al = XE_MIN(XE_ABS(xe_el), XE_ABS(xe_el + xe_slr));                    \
    const vfloat xe_ar = XE_MIN(XE_ABS(xe_er), XE_ABS(xe_er - xe_slr));                    \
    const vfloat xe_at = XE_MIN(XE_ABS(xe_et), XE_ABS(xe_et + xe_stb));                    \
    const vfloat xe_ab = XE_MIN(XE_ABS(xe_eb), XE_ABS(xe_eb - xe_stb));                    \
    l = xe_okl ? XE_CLAMP01(1.25f - xe_al * xe_inv) : 0.0f;                                \
    r = xe_okr ? XE_CLAMP01(1.25f - xe_ar * xe_inv) : 0.0f;                                \
    t = xe_okt ? XE_CLAMP01(1.25f - xe_at * xe_inv) : 0.0f;                                \
    b = xe_okb ? XE_CLAMP01(1.25f - xe_ab * xe_inv) : 0.0f; }

/* src at (i, J), clamped into the image (a weight of 0 covers the outside). */
#define XE_SRC(i, J) VLOAD(src, ((vint)(i) >= 0) & ((vint)(i) < height) & ((J) >= 0)        \
                                & ((J) < width) ? (vint)(i) * width + (J) : (vint)(0))

__kernel void xegtao_denoise(__global const float* restrict src,
                             __global const float* restrict depth,
                             __global float* restrict out,
                             int width, int height, float beta)
{
    VROW_BEGIN(width, height)
    const vfloat zc = VLOAD(depth, c);
    const vint fg = (zc < INFINITY) & (zc > 0.0f);

    vfloat cl, cr, ct, cb, ll, lr, lt, lb, rl, rr, rt, rb, tl, tr, tt, tb, bl, br, bt, bb;
    XE_EDGES(i, j, cl, cr, ct, cb)
    XE_EDGES(i, j - 1, ll, lr, lt, lb)
    XE_EDGES(i, j + 1, rl, rr, rt, rb)
    XE_EDGES(i - 1, j, tl, tr, tt, tb)
    XE_EDGES(i + 1, j, bl, br, bt, bb)
    cl *= lr; cr *= rl; ct *= tb; cb *= bt;
    const vfloat s0 = 4.0f - 2.5f - (cl + cr + ct + cb);
    const vfloat edginess = XE_CLAMP01(s0) / 1.5f * 0.5f;
    cl = XE_CLAMP01(cl + edginess); cr = XE_CLAMP01(cr + edginess);
    ct = XE_CLAMP01(ct + edginess); cb = XE_CLAMP01(cb + edginess);
    const float dw = 0.85f * 0.5f;
    const vfloat wtl = dw * (cl * lt + ct * tl);
    const vfloat wtr = dw * (ct * tr + cr * rt);
    const vfloat wbl = dw * (cb * bl + cl * lb);
    const vfloat wbr = dw * (cr * rb + cb * br);
    /* edginess can lift an edge towards a neighbour outside the image or on background:
     * such neighbours get weight 0 explicitly (never leak background's 1 into geometry) */
    vfloat zl, zr, zt, zb, ztl, ztr, zbl, zbr;
    XE_DEPTH(zl, i, j - 1) XE_DEPTH(zr, i, j + 1) XE_DEPTH(zt, i - 1, j) XE_DEPTH(zb, i + 1, j)
    XE_DEPTH(ztl, i - 1, j - 1) XE_DEPTH(ztr, i - 1, j + 1)
    XE_DEPTH(zbl, i + 1, j - 1) XE_DEPTH(zbr, i + 1, j + 1)
    const vfloat wl = zl < INFINITY ? cl : 0.0f, wr = zr < INFINITY ? cr : 0.0f;
    const vfloat wt = zt < INFINITY ? ct : 0.0f, wb = zb < INFINITY ? cb : 0.0f;
    const vfloat vtl = ztl < INFINITY ? wtl : 0.0f, vtr = ztr < INFINITY ? wtr : 0.0f;
    const vfloat vbl = zbl < INFINITY ? wbl : 0.0f, vbr = zbr < INFINITY ? wbr : 0.0f;
    const vfloat ac = VLOAD(src, c);
    vfloat sum = beta * ac, wsum = (vfloat)(beta);
    sum += wl * XE_SRC(i, j - 1);   wsum += wl;
    sum += wr * XE_SRC(i, j + 1);   wsum += wr;
    sum += wt * XE_SRC(i - 1, j);   wsum += wt;
    sum += wb * XE_SRC(i + 1, j);   wsum += wb;
    sum += vtl * XE_SRC(i - 1, j - 1); wsum += vtl;
    sum += vtr * XE_SRC(i - 1, j + 1); wsum += vtr;
    sum += vbl * XE_SRC(i + 1, j - 1); wsum += vbl;
    sum += vbr * XE_SRC(i + 1, j + 1); wsum += vbr;
    /* rounding (FMA contraction on GPUs) can put the weighted mean an ulp outside [0, 1] */
    const vfloat blurred = sum / (fg ? wsum : 1.0f);
    const vfloat o = fg ? XE_CLAMP01(blurred) : ac;
    VSTORE_ROW(out, i * width + j0, 1, width - j0, o);  /* the row's pixels that exist */
}
