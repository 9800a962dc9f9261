/* blinn_phong.cl — Blinn-Phong shading of a G-buffer, with AO (stage `shade.blinn_phong`).
 *
 * Per pixel with view-space position p, normal n, albedo C, the view vector v = -p/|p|:
 *     L = a C + sum_lights c_k att_k [ max(n.l,0) C + (n.l > 0) max(n.h,0)^B ],  h = |l + v|
 *     colour = L AO^e                                    (ao_ambient_only = 0)
 *     colour = a C AO^e + sum_lights (...)               (ao_ambient_only = 1)
 * with a = ambient, B = shininess, e = ao_power, AO clamped to [0, 1] (AO = 1 when has_ao is
 * 0; x^0 = 1 even at x = 0). Lights are in view space: directional lights carry the
 * unit direction toward the light; point lights their position, l = |pos - p|, and
 * att = 1 / max(|pos - p|^2, 1e-12) with inverse-square falloff, else 1. Colour is linear RGB,
 * not clamped. Pixels with mask <= 0.5 (background) get the background colour. n is
 * renormalised (falling back to v if zero), v falls back to +z at p = 0.
 *
 * Compile-time defines: N_LIGHTS (>= 0), the number of rows of `lights` (the host builds one
 * program per light count, so the light loop unrolls); from clao/constants.py: CLAO_EPS
 * and BP_PIXELS_PER_ITEM (8).
 *
 * Work-items: each one shades BP_PIXELS_PER_ITEM = 8 neighbouring pixels of one row,
 * (i, 8x .. 8x+7) for global id (x, i), in explicit float8 arithmetic; lanes past the right
 * edge work on the edge pixel and are not stored. The global size is (ceil(W/8), H) padded
 * up to the work-group (launched as 16x8), and every work-item bounds-checks. No local memory.
 *
 * Why explicit SIMD: vectorising one pixel per work-item is left to PoCL's compiler, whose
 * result depended on things no user controls. With one light its SLP pass paired the
 * colour channels into 2-wide vectors first and the work-group vectoriser then gave up
 * (5x slower); the light table's conditional loads and the packed float3 accesses became
 * gathers and scatters, whose speed varies by an order of magnitude between x86 cores.
 * Here the 8 pixels are the lanes, the light table is uniform scalars, and per-pixel data
 * are scalar loads: the same on every CPU. No OpenCL builtin is called on x86 CPU
 * compilers: normalisation is common.h's CLAO_SAFE_NORMALIZE3_T, and x^y uses bp_log2 /
 * bp_exp2 below (about as accurate as PoCL's log2/exp2); other compilers (GPUs) use rsqrt,
 * log2 and exp2 on float8.
 *
 * Buffers (row-major, row 0 = top; vectors packed float3, x y z):
 *   position float[H*W*3]   view space, world units
 *   normal   float[H*W*3]   view space, unit, facing the camera
 *   albedo   float[H*W*3]   linear RGB
 *   mask     float[H*W]     1 at geometry, 0 at background
 *   ao       float[H*W]     accessibility; read only when has_ao != 0 (else any buffer)
 *   lights   float[N_LIGHTS*8]  per light: kind (0 directional, 1 point), x, y, z
 *                           (directional: unit vector toward the light; point: position),
 *                           r, g, b (colour * intensity), falloff (0 none, 1 inverse square)
 *   color    float[H*W*3]   output, linear RGB
 */
#include "common.h"

#ifndef N_LIGHTS
#define N_LIGHTS 1
#endif
#ifndef BP_PIXELS_PER_ITEM
#define BP_PIXELS_PER_ITEM 8
#endif
#if BP_PIXELS_PER_ITEM != 8
#error "blinn_phong.cl is written for BP_PIXELS_PER_ITEM = 8 (float8 lanes)"
#endif

#define LOAD8(a, idx) ((float8)((a)[(idx).s0], (a)[(idx).s1], (a)[(idx).s2], (a)[(idx).s3], \
                                (a)[(idx).s4], (a)[(idx).s5], (a)[(idx).s6], (a)[(idx).s7]))

#if CLAO_CPU_MATH
#define TO_INT8(x) __builtin_convertvector((x), int8)
#define TO_FLOAT8(x) __builtin_convertvector((x), float8)
#define RSQRT8(x) (1.0f / (float8)(__builtin_sqrtf((x).s0), __builtin_sqrtf((x).s1),        \
                                   __builtin_sqrtf((x).s2), __builtin_sqrtf((x).s3),        \
                                   __builtin_sqrtf((x).s4), __builtin_sqrtf((x).s5),        \
                                   __builtin_sqrtf((x).s6), __builtin_sqrtf((x).s7)))

/* log2(x) for finite x > 0 (denormals included), about 1 ulp: x = m 2^e with m in
 * [sqrt(1/2), sqrt(2)), z = m - 1 (exact), ln(1 + z) = z - z^2/2 + z^3 P(z) (Cephes logf's
 * minimax P), and log2 = e + z/ln 2 + (ln(1 + z) - z)/ln 2 with 1/ln 2 split in two. */
inline float8 bp_log2(float8 x) {
    const int8 sub = x < 1.17549435e-38f;                /* denormal: scale by 2^24 */
    const float8 xs = sub ? x * 16777216.0f : x;
    const int8 bits = as_int8(xs);
    int8 e = ((bits >> 23) & 0xff) - 127 - (sub & 24);
    float8 m = as_float8((bits & 0x007fffff) | 0x3f800000);  /* [1, 2) */
    const int8 big = m > 1.41421356f;
    m = big ? 0.5f * m : m;
    e = e - big;                                         /* big is -1 where set */
    const float8 z = m - 1.0f;
    const float8 z2 = z * z;
    float8 p = (float8)(7.0376836292e-2f);
    p = p * z - 1.1514610310e-1f;
    p = p * z + 1.1676998740e-1f;
    p = p * z - 1.2420140846e-1f;
    p = p * z + 1.4249322787e-1f;
    p = p * z - 1.6668057665e-1f;
    p = p * z + 2.0000714765e-1f;
    p = p * z - 2.4999993993e-1f;
    p = p * z + 3.3333331174e-1f;
    const float8 r = z * z2 * p - 0.5f * z2;             /* ln(1 + z) - z */
    const float L_HI = 1.44269502162933349609375f;       /* float(1/ln 2) */
    const float L_LO = 1.9259629911783e-8f;              /* 1/ln 2 - L_HI */
    return TO_FLOAT8(e) + (z * L_HI + (z * L_LO + r * 1.44269504088896341f));
}

/* 2^z for z <= 0 (the only use: y log2 x with x in (0, 1], y >= 0 finite), about 1 ulp,
 * denormal results included, 0 below -160: z = n + g, |g| <= 1/2, 2^g by its Taylor series
 * in g ln 2 to degree 7 (truncation < 1e-8), scaled by 2^n in two steps (each normal). */
inline float8 bp_exp2(float8 z) {
    const float8 zc = z > -160.0f ? z : -160.0f;
    const int8 n = TO_INT8(zc - 0.5f);                   /* zc <= 0: n = round(zc) */
    const float8 g = (zc - TO_FLOAT8(n)) * 0.693147181f;
    const float8 p = 1.0f + g * (1.0f + g * (0.5f + g * (1.0f / 6.0f + g * (1.0f / 24.0f
                   + g * (1.0f / 120.0f + g * (1.0f / 720.0f + g * (1.0f / 5040.0f)))))));
    const int8 n1 = n >> 1, n2 = n - n1;                 /* each >= -80: normal scales */
    return p * as_float8((n1 + 127) << 23) * as_float8((n2 + 127) << 23);
}
#define BP_LOG2(x) bp_log2(x)
#define BP_EXP2(x) bp_exp2(x)
#else
#define TO_INT8(x) convert_int8(x)
#define RSQRT8(x) rsqrt(x)
#define BP_LOG2(x) log2(x)
#define BP_EXP2(x) exp2(x)
#endif

/* x^y for x in [0, 1], y >= 0 (uniform), with x^0 = 1 (also at x = 0). */
inline float8 pow01(float8 x, float y) {
    const float8 r = BP_EXP2(y * BP_LOG2(x > 0.0f ? x : 1.0f));
    return y == 0.0f ? (float8)(1.0f) : (x > 0.0f ? r : 0.0f);
}

__kernel void blinn_phong(__global const float* restrict position,
                          __global const float* restrict normal,
                          __global const float* restrict albedo,
                          __global const float* restrict mask,
                          __global const float* restrict ao,
                          __global const float* restrict lights,
                          __global float* restrict color,
                          int width, int height, int has_ao,
                          float ambient, float shininess, float ao_power, int ao_ambient_only,
                          float bg_r, float bg_g, float bg_b)
{
    const int j0 = 8 * (int)get_global_id(0);
    const int i = get_global_id(1);
    if (j0 >= width || i >= height) return;
    const int8 lane = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
    const int8 jv = j0 + lane;
    const int8 jc = jv < width ? jv : width - 1;        /* lanes past the edge: edge pixel */
    const int8 idx = i * width + jc;
    const int8 i3 = 3 * idx, i3y = i3 + 1, i3z = i3 + 2;
    const int8 fg = LOAD8(mask, idx) > 0.5f;

    const float8 px = LOAD8(position, i3), py = LOAD8(position, i3y), pz = LOAD8(position, i3z);
    const float8 cr = LOAD8(albedo, i3), cg = LOAD8(albedo, i3y), cb = LOAD8(albedo, i3z);
    float8 vx, vy, vz, nx, ny, nz;
    CLAO_SAFE_NORMALIZE3_T(float8, int8, RSQRT8, -px, -py, -pz, 0.0f, 0.0f, 1.0f, vx, vy, vz);
    CLAO_SAFE_NORMALIZE3_T(float8, int8, RSQRT8, LOAD8(normal, i3), LOAD8(normal, i3y),
                           LOAD8(normal, i3z), vx, vy, vz, nx, ny, nz);

    float8 dr = (float8)(0.0f), dg = (float8)(0.0f), db = (float8)(0.0f);
#if N_LIGHTS <= 16
#pragma unroll
#endif
    for (int k = 0; k < N_LIGHTS; ++k) {
        __global const float* lk = lights + 8 * k;      /* uniform scalars */
        const int point = lk[0] > 0.5f;
        const float8 dx = lk[1] - px, dy = lk[2] - py, dz = lk[3] - pz;
        float8 lx, ly, lz;
        CLAO_SAFE_NORMALIZE3_T(float8, int8, RSQRT8, dx, dy, dz, nx, ny, nz, lx, ly, lz);
        if (!point) { lx = (float8)(lk[1]); ly = (float8)(lk[2]); lz = (float8)(lk[3]); }
        const float8 d2 = dx * dx + dy * dy + dz * dz;
        const float8 att = point && lk[7] > 0.5f ? 1.0f / (d2 > 1e-12f ? d2 : 1e-12f)
                                                 : (float8)(1.0f);
        const float8 ndl = nx * lx + ny * ly + nz * lz;
        float8 hx, hy, hz;
        CLAO_SAFE_NORMALIZE3_T(float8, int8, RSQRT8, lx + vx, ly + vy, lz + vz, nx, ny, nz,
                               hx, hy, hz);
        const float8 ndh = nx * hx + ny * hy + nz * hz;
        const float8 spec = pow01(CLAO_CLAMP01(ndh), shininess);
        const int8 lit = ndl > 0.0f;
        dr += lit ? lk[4] * att * (ndl * cr + spec) : 0.0f;
        dg += lit ? lk[5] * att * (ndl * cg + spec) : 0.0f;
        db += lit ? lk[6] * att * (ndl * cb + spec) : 0.0f;
    }

    const float8 a = has_ao ? LOAD8(ao, idx) : (float8)(1.0f);
    const float8 occ = has_ao ? pow01(CLAO_CLAMP01(a), ao_power) : (float8)(1.0f);
    const float8 ar = ambient * cr, ag = ambient * cg, ab = ambient * cb;
    float8 o_r, o_g, o_b;
    if (ao_ambient_only) { o_r = ar * occ + dr; o_g = ag * occ + dg; o_b = ab * occ + db; }
    else { o_r = (ar + dr) * occ; o_g = (ag + dg) * occ; o_b = (ab + db) * occ; }
    o_r = fg ? o_r : bg_r;
    o_g = fg ? o_g : bg_g;
    o_b = fg ? o_b : bg_b;
    const int n = width - j0;                           /* pixels of this item in the row */
    __global float* out = color + 3 * (i * width + j0);
#define BP_STORE(k, s) if (k < n) { out[3 * k] = o_r.s; out[3 * k + 1] = o_g.s;            \
                                    out[3 * k + 2] = o_b.s; }
    BP_STORE(0, s0) BP_STORE(1, s1) BP_STORE(2, s2) BP_STORE(3, s3)
    BP_STORE(4, s4) BP_STORE(5, s5) BP_STORE(6, s6) BP_STORE(7, s7)
#undef BP_STORE
}
