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
 * program per light count, so the light loop unrolls); CLAO_EPS (clao/constants.py);
 * CLAO_PADDED_GRID (0: the global size is exactly width x height, no bounds test; 1: it is
 * padded up to the work-group, and work-items outside the image return).
 *
 * Written for PoCL's CPU work-group vectoriser as well as GPUs: straight-line code per
 * work-item (both sides of every per-pixel choice are computed and selected), and no OpenCL
 * builtin call on x86 CPU compilers (PoCL's CPU builtins are out-of-line calls that stop the
 * vectoriser): normalisation is common.h's CLAO_SAFE_NORMALIZE3, and x^y uses bp_log2 /
 * bp_exp2 below (about as accurate as PoCL's log2/exp2); other compilers (GPUs) use rsqrt,
 * log2, exp2. Launched on the exact image (CLAO_PADDED_GRID = 0), every load is
 * unconditional: the light table's loads are hoisted and broadcast, and the packed float3
 * loads and stores are consecutive across work-items, so no gather instruction is made.
 * (With a padded grid the light loads sit under the bounds test and become masked
 * gathers; that path is correct but slower on x86 cores with slow gathers.)
 *
 * Work-group: any 2-D shape (launched as LOCAL_2D = 16x8); x = column j, y = row i.
 * No local memory.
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
#ifndef CLAO_PADDED_GRID
#define CLAO_PADDED_GRID 1
#endif

#if CLAO_CPU_MATH
/* log2(x) for finite x > 0 (denormals included), about 1 ulp: x = m 2^e with m in
 * [sqrt(1/2), sqrt(2)), z = m - 1 (exact), ln(1 + z) = z - z^2/2 + z^3 P(z) (Cephes logf's
 * minimax P), and log2 = e + z/ln 2 + (ln(1 + z) - z)/ln 2 with 1/ln 2 split in two. */
inline float bp_log2(float x) {
    const int sub = x < 1.17549435e-38f;                 /* denormal: scale by 2^24 */
    const float xs = sub ? x * 16777216.0f : x;
    const int bits = as_int(xs);
    int e = ((bits >> 23) & 0xff) - 127 - (sub ? 24 : 0);
    float m = as_float((bits & 0x007fffff) | 0x3f800000);  /* [1, 2) */
    const int big = m > 1.41421356f;
    m = big ? 0.5f * m : m;
    e = big ? e + 1 : e;
    const float z = m - 1.0f;
    const float z2 = z * z;
    float p = 7.0376836292e-2f;
    p = p * z - 1.1514610310e-1f;
    p = p * z + 1.1676998740e-1f;
    p = p * z - 1.2420140846e-1f;
    p = p * z + 1.4249322787e-1f;
    p = p * z - 1.6668057665e-1f;
    p = p * z + 2.0000714765e-1f;
    p = p * z - 2.4999993993e-1f;
    p = p * z + 3.3333331174e-1f;
    const float r = z * z2 * p - 0.5f * z2;              /* ln(1 + z) - z */
    const float L_HI = 1.44269502162933349609375f;       /* float(1/ln 2) */
    const float L_LO = 1.9259629911783e-8f;              /* 1/ln 2 - L_HI */
    return (float)e + (z * L_HI + (z * L_LO + r * 1.44269504088896341f));
}

/* 2^z for z <= 0 (the only use: y log2 x with x in (0, 1], y >= 0 finite), about 1 ulp,
 * denormal results included, 0 below -160: z = n + g, |g| <= 1/2, 2^g by its Taylor series
 * in g ln 2 to degree 7 (truncation < 1e-8), scaled by 2^n in two steps (each normal). */
inline float bp_exp2(float z) {
    const float zc = z > -160.0f ? z : -160.0f;
    const int n = (int)(zc - 0.5f);                      /* zc <= 0: n = round(zc) */
    const float g = (zc - (float)n) * 0.693147181f;
    const float p = 1.0f + g * (1.0f + g * (0.5f + g * (1.0f / 6.0f + g * (1.0f / 24.0f
                  + g * (1.0f / 120.0f + g * (1.0f / 720.0f + g * (1.0f / 5040.0f)))))));
    const int n1 = n / 2, n2 = n - n1;                   /* each >= -80: normal scales */
    return p * as_float((n1 + 127) << 23) * as_float((n2 + 127) << 23);
}
#define BP_LOG2(x) bp_log2(x)
#define BP_EXP2(x) bp_exp2(x)
#else
#define BP_LOG2(x) log2(x)
#define BP_EXP2(x) exp2(x)
#endif

/* x^y for x in [0, 1], y >= 0, with x^0 = 1 (also at x = 0). */
inline float pow01(float x, float y) {
    const float r = BP_EXP2(y * BP_LOG2(x > 0.0f ? x : 1.0f));
    return y == 0.0f ? 1.0f : (x > 0.0f ? r : 0.0f);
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
    /* The light table first, before any per-work-item test: unconditional loads of one
     * address, hoisted and broadcast by the vectoriser (under the bounds test they become
     * masked gathers, slow on some x86 cores). */
    /* size_t indices: the address stays affine in the work-item id, so the vectoriser
     * sees consecutive (interleaved) accesses rather than gathers */
    const size_t j = get_global_id(0);
    const size_t i = get_global_id(1);
#if CLAO_PADDED_GRID
    if (j >= (size_t)width || i >= (size_t)height) return;
#endif
    const size_t idx = i * (size_t)width + j;
    const int fg = mask[idx] > 0.5f;

    const float px = position[3 * idx], py = position[3 * idx + 1], pz = position[3 * idx + 2];
    const float cr = albedo[3 * idx], cg = albedo[3 * idx + 1], cb = albedo[3 * idx + 2];
    float vx, vy, vz, nx, ny, nz;
    CLAO_SAFE_NORMALIZE3(-px, -py, -pz, 0.0f, 0.0f, 1.0f, vx, vy, vz);
    CLAO_SAFE_NORMALIZE3(normal[3 * idx], normal[3 * idx + 1], normal[3 * idx + 2], vx, vy, vz,
                 nx, ny, nz);

    float dr = 0.0f, dg = 0.0f, db = 0.0f;
#if N_LIGHTS <= 16
#pragma unroll
#endif
    for (int k = 0; k < N_LIGHTS; ++k) {
        __global const float* lk = lights + 8 * k;
        const int point = lk[0] > 0.5f;
        const float dx = lk[1] - px, dy = lk[2] - py, dz = lk[3] - pz;
        float lx, ly, lz;
        CLAO_SAFE_NORMALIZE3(dx, dy, dz, nx, ny, nz, lx, ly, lz);
        lx = point ? lx : lk[1]; ly = point ? ly : lk[2]; lz = point ? lz : lk[3];
        const float d2 = dx * dx + dy * dy + dz * dz;
        const float att = point && lk[7] > 0.5f ? 1.0f / (d2 > 1e-12f ? d2 : 1e-12f) : 1.0f;
        const float ndl = nx * lx + ny * ly + nz * lz;
        float hx, hy, hz;
        CLAO_SAFE_NORMALIZE3(lx + vx, ly + vy, lz + vz, nx, ny, nz, hx, hy, hz);
        const float ndh = nx * hx + ny * hy + nz * hz;
        const float spec = pow01(CLAO_CLAMP01(ndh), shininess);
        const int lit = ndl > 0.0f;
        dr += lit ? lk[4] * att * (ndl * cr + spec) : 0.0f;
        dg += lit ? lk[5] * att * (ndl * cg + spec) : 0.0f;
        db += lit ? lk[6] * att * (ndl * cb + spec) : 0.0f;
    }

    const float a = has_ao ? ao[idx] : 1.0f;
    const float occ = has_ao ? pow01(CLAO_CLAMP01(a), ao_power) : 1.0f;
    const float ar = ambient * cr, ag = ambient * cg, ab = ambient * cb;
    float o_r, o_g, o_b;
    if (ao_ambient_only) { o_r = ar * occ + dr; o_g = ag * occ + dg; o_b = ab * occ + db; }
    else { o_r = (ar + dr) * occ; o_g = (ag + dg) * occ; o_b = (ab + db) * occ; }
    color[3 * idx] = fg ? o_r : bg_r;
    color[3 * idx + 1] = fg ? o_g : bg_g;
    color[3 * idx + 2] = fg ? o_b : bg_b;
}
