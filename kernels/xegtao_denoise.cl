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
 * Builtin-free (PoCL vectorises it); work-group: any 2-D shape (LOCAL_2D), bounds-checked.
 * Buffers (row-major): src float[H*W] (AO), depth float[H*W] (-z, +inf background),
 * out float[H*W] (must not alias src). Scalars: width, height, beta.
 *
 * Work (XeGTAODenoise.work): streamed 12 B a pixel; no taps (its 12 depth reads, the
 * radius-2 diamond the neighbours' edges need, and 8 AO reads, the 3x3 ring, are coherent
 * neighbours the cache serves); FLOPs 150 a pixel (five pixels' edges at 16 each, the
 * agreement products and leak 14, four corner weights 16, the weighted sum 20).
 */
#include "common.h"

#define XE_ABS(x) ((x) < 0.0f ? -(x) : (x))
#define XE_MIN(a, b) ((a) < (b) ? (a) : (b))
#define XE_CLAMP01(x) ((x) > 0.0f ? ((x) < 1.0f ? (x) : 1.0f) : 0.0f)

/* Helpers are statement macros: PoCL's vectoriser gives up on helper functions that return
 * values (see projection.h). */

/* out = depth of (i, j), +inf outside the image or at background. */
#define XE_DEPTH(out, i, j) {                                                              \
    const int xd_in = ((i) >= 0) & ((i) < height) & ((j) >= 0) & ((j) < width);           \
    const float xd_z = depth[(xd_in ? (i) : 0) * width + (xd_in ? (j) : 0)];               \
    out = (xd_in & (xd_z < INFINITY) & (xd_z > 0.0f)) ? xd_z : INFINITY; }

/* XeGTAO_CalculateEdges of pixel (i, j): (l, r, t, b) in [0, 1]. */
#define XE_EDGES(i, j, l, r, t, b) {                                                       \
    float xe_zc, xe_zl, xe_zr, xe_zt, xe_zb;                                               \
    XE_DEPTH(xe_zc, i, j) XE_DEPTH(xe_zl, i, (j) - 1) XE_DEPTH(xe_zr, i, (j) + 1)          \
    XE_DEPTH(xe_zt, (i) - 1, j) XE_DEPTH(xe_zb, (i) + 1, j)                                \
    const int xe_okc = xe_zc < INFINITY;                                                   \
    const int xe_okl = xe_okc & (xe_zl < INFINITY), xe_okr = xe_okc & (xe_zr < INFINITY);  \
    const int xe_okt = xe_okc & (xe_zt < INFINITY), xe_okb = xe_okc & (xe_zb < INFINITY);  \
    const float xe_el = xe_okl ? xe_zl - xe_zc : 0.0f, xe_er = xe_okr ? xe_zr - xe_zc : 0.0f; \
    const float xe_et = xe_okt ? xe_zt - xe_zc : 0.0f, xe_eb = xe_okb ? xe_zb - xe_zc : 0.0f; \
    /* a slope needs both sides; with one missing it is taken as 0 */                      \
    const float xe_slr = xe_okl & xe_okr ? (xe_er - xe_el) * 0.5f : 0.0f;                  \
    const float xe_stb = xe_okt & xe_okb ? (xe_eb - xe_et) * 0.5f : 0.0f;                  \
    const float xe_inv = xe_okc ? 1.0f / (xe_zc * 0.011f) : 0.0f;                          \
    const float xe_al = XE_MIN(XE_ABS(xe_el), XE_ABS(xe_el + xe_slr));                     \
    const float xe_ar = XE_MIN(XE_ABS(xe_er), XE_ABS(xe_er - xe_slr));                     \
    const float xe_at = XE_MIN(XE_ABS(xe_et), XE_ABS(xe_et + xe_stb));                     \
    const float xe_ab = XE_MIN(XE_ABS(xe_eb), XE_ABS(xe_eb - xe_stb));                     \
    l = xe_okl ? XE_CLAMP01(1.25f - xe_al * xe_inv) : 0.0f;                                \
    r = xe_okr ? XE_CLAMP01(1.25f - xe_ar * xe_inv) : 0.0f;                                \
    t = xe_okt ? XE_CLAMP01(1.25f - xe_at * xe_inv) : 0.0f;                                \
    b = xe_okb ? XE_CLAMP01(1.25f - xe_ab * xe_inv) : 0.0f; }

/* src at (i, j), clamped into the image (a weight of 0 covers the outside). */
#define XE_SRC(i, j) src[(((i) >= 0) & ((i) < height) & ((j) >= 0) & ((j) < width))         \
                         ? (i) * width + (j) : 0]

__kernel void xegtao_denoise(__global const float* restrict src,
                             __global const float* restrict depth,
                             __global float* restrict out,
                             int width, int height, float beta)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    const float zc = depth[c];
    const int fg = (zc < INFINITY) & (zc > 0.0f);

    float cl, cr, ct, cb, ll, lr, lt, lb, rl, rr, rt, rb, tl, tr, tt, tb, bl, br, bt, bb;
    XE_EDGES(i, j, cl, cr, ct, cb)
    XE_EDGES(i, j - 1, ll, lr, lt, lb)
    XE_EDGES(i, j + 1, rl, rr, rt, rb)
    XE_EDGES(i - 1, j, tl, tr, tt, tb)
    XE_EDGES(i + 1, j, bl, br, bt, bb)
    cl *= lr; cr *= rl; ct *= tb; cb *= bt;
    const float s0 = 4.0f - 2.5f - (cl + cr + ct + cb);
    const float edginess = XE_CLAMP01(s0) / 1.5f * 0.5f;
    cl = XE_CLAMP01(cl + edginess); cr = XE_CLAMP01(cr + edginess);
    ct = XE_CLAMP01(ct + edginess); cb = XE_CLAMP01(cb + edginess);
    const float dw = 0.85f * 0.5f;
    const float wtl = dw * (cl * lt + ct * tl);
    const float wtr = dw * (ct * tr + cr * rt);
    const float wbl = dw * (cb * bl + cl * lb);
    const float wbr = dw * (cr * rb + cb * br);
    /* edginess can lift an edge towards a neighbour outside the image or on background:
     * such neighbours get weight 0 explicitly (never leak background's 1 into geometry) */
    float zl, zr, zt, zb, ztl, ztr, zbl, zbr;
    XE_DEPTH(zl, i, j - 1) XE_DEPTH(zr, i, j + 1) XE_DEPTH(zt, i - 1, j) XE_DEPTH(zb, i + 1, j)
    XE_DEPTH(ztl, i - 1, j - 1) XE_DEPTH(ztr, i - 1, j + 1)
    XE_DEPTH(zbl, i + 1, j - 1) XE_DEPTH(zbr, i + 1, j + 1)
    const int inl = zl < INFINITY, inr = zr < INFINITY, int_ = zt < INFINITY;
    const int inb = zb < INFINITY;
    const float wl = inl ? cl : 0.0f, wr = inr ? cr : 0.0f;
    const float wt = int_ ? ct : 0.0f, wb = inb ? cb : 0.0f;
    const int intl = ztl < INFINITY, intr = ztr < INFINITY;
    const int inbl = zbl < INFINITY, inbr = zbr < INFINITY;
    const float vtl = intl ? wtl : 0.0f, vtr = intr ? wtr : 0.0f;
    const float vbl = inbl ? wbl : 0.0f, vbr = inbr ? wbr : 0.0f;
    const float ac = src[c];
    float sum = beta * ac, wsum = beta;
    sum += wl * XE_SRC(i, j - 1);   wsum += wl;
    sum += wr * XE_SRC(i, j + 1);   wsum += wr;
    sum += wt * XE_SRC(i - 1, j);   wsum += wt;
    sum += wb * XE_SRC(i + 1, j);   wsum += wb;
    sum += vtl * XE_SRC(i - 1, j - 1); wsum += vtl;
    sum += vtr * XE_SRC(i - 1, j + 1); wsum += vtr;
    sum += vbl * XE_SRC(i + 1, j - 1); wsum += vbl;
    sum += vbr * XE_SRC(i + 1, j + 1); wsum += vbr;
    /* rounding (FMA contraction on GPUs) can put the weighted mean an ulp outside [0, 1] */
    const float blurred = sum / (fg ? wsum : 1.0f);
    out[c] = fg ? CLAO_CLAMP01(blurred) : ac;
}
