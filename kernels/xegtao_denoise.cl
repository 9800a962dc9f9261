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
 */
#include "common.h"

#define XE_ABS(x) ((x) < 0.0f ? -(x) : (x))
#define XE_MIN(a, b) ((a) < (b) ? (a) : (b))
#define XE_CLAMP01(x) ((x) > 0.0f ? ((x) < 1.0f ? (x) : 1.0f) : 0.0f)

/* Depth of (i, j), +inf outside the image or at background. */
inline float xe_depth(__global const float* restrict depth, int i, int j, int width,
                      int height) {
    const int in = (i >= 0) & (i < height) & (j >= 0) & (j < width);
    const int ii = in ? i : 0, jj = in ? j : 0;
    const float z = depth[ii * width + jj];
    return in & (z < INFINITY) & (z > 0.0f) ? z : INFINITY;
}

/* XeGTAO_CalculateEdges of pixel (i, j): (L, R, T, B) in [0, 1]. */
inline void xe_edges(__global const float* restrict depth, int i, int j, int width, int height,
                     float* l, float* r, float* t, float* b) {
    const float zc = xe_depth(depth, i, j, width, height);
    const float zl = xe_depth(depth, i, j - 1, width, height);
    const float zr = xe_depth(depth, i, j + 1, width, height);
    const float zt = xe_depth(depth, i - 1, j, width, height);
    const float zb = xe_depth(depth, i + 1, j, width, height);
    const int okc = zc < INFINITY;
    const int okl = okc & (zl < INFINITY), okr = okc & (zr < INFINITY);
    const int okt = okc & (zt < INFINITY), okb = okc & (zb < INFINITY);
    const float el = okl ? zl - zc : 0.0f, er = okr ? zr - zc : 0.0f;
    const float et = okt ? zt - zc : 0.0f, eb = okb ? zb - zc : 0.0f;
    /* a slope needs both sides; with one missing it is taken as 0 */
    const float slr = okl & okr ? (er - el) * 0.5f : 0.0f;
    const float stb = okt & okb ? (eb - et) * 0.5f : 0.0f;
    const float inv = okc ? 1.0f / (zc * 0.011f) : 0.0f;
    const float al = XE_MIN(XE_ABS(el), XE_ABS(el + slr));
    const float ar = XE_MIN(XE_ABS(er), XE_ABS(er - slr));
    const float at = XE_MIN(XE_ABS(et), XE_ABS(et + stb));
    const float ab = XE_MIN(XE_ABS(eb), XE_ABS(eb - stb));
    *l = okl ? XE_CLAMP01(1.25f - al * inv) : 0.0f;
    *r = okr ? XE_CLAMP01(1.25f - ar * inv) : 0.0f;
    *t = okt ? XE_CLAMP01(1.25f - at * inv) : 0.0f;
    *b = okb ? XE_CLAMP01(1.25f - ab * inv) : 0.0f;
}

inline float xe_src(__global const float* restrict src, int i, int j, int width, int height) {
    const int in = (i >= 0) & (i < height) & (j >= 0) & (j < width);
    return src[(in ? i : 0) * width + (in ? j : 0)];
}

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
    xe_edges(depth, i, j, width, height, &cl, &cr, &ct, &cb);
    xe_edges(depth, i, j - 1, width, height, &ll, &lr, &lt, &lb);
    xe_edges(depth, i, j + 1, width, height, &rl, &rr, &rt, &rb);
    xe_edges(depth, i - 1, j, width, height, &tl, &tr, &tt, &tb);
    xe_edges(depth, i + 1, j, width, height, &bl, &br, &bt, &bb);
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
    const int inl = xe_depth(depth, i, j - 1, width, height) < INFINITY;
    const int inr = xe_depth(depth, i, j + 1, width, height) < INFINITY;
    const int int_ = xe_depth(depth, i - 1, j, width, height) < INFINITY;
    const int inb = xe_depth(depth, i + 1, j, width, height) < INFINITY;
    const float wl = inl ? cl : 0.0f, wr = inr ? cr : 0.0f;
    const float wt = int_ ? ct : 0.0f, wb = inb ? cb : 0.0f;
    const int intl = xe_depth(depth, i - 1, j - 1, width, height) < INFINITY;
    const int intr = xe_depth(depth, i - 1, j + 1, width, height) < INFINITY;
    const int inbl = xe_depth(depth, i + 1, j - 1, width, height) < INFINITY;
    const int inbr = xe_depth(depth, i + 1, j + 1, width, height) < INFINITY;
    const float vtl = intl ? wtl : 0.0f, vtr = intr ? wtr : 0.0f;
    const float vbl = inbl ? wbl : 0.0f, vbr = inbr ? wbr : 0.0f;
    const float ac = src[c];
    float sum = beta * ac, wsum = beta;
    sum += wl * xe_src(src, i, j - 1, width, height);   wsum += wl;
    sum += wr * xe_src(src, i, j + 1, width, height);   wsum += wr;
    sum += wt * xe_src(src, i - 1, j, width, height);   wsum += wt;
    sum += wb * xe_src(src, i + 1, j, width, height);   wsum += wb;
    sum += vtl * xe_src(src, i - 1, j - 1, width, height); wsum += vtl;
    sum += vtr * xe_src(src, i - 1, j + 1, width, height); wsum += vtr;
    sum += vbl * xe_src(src, i + 1, j - 1, width, height); wsum += vbl;
    sum += vbr * xe_src(src, i + 1, j + 1, width, height); wsum += vbr;
    out[c] = fg ? sum / wsum : ac;
}
