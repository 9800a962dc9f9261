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
 * program per light count, so the light loop unrolls); BP_PIXELS_PER_ITEM (1 or 8, chosen
 * per device by the host: clao/lanes.py); from clao/constants.py: CLAO_EPS.
 *
 * Work-items: each one shades BP_PIXELS_PER_ITEM = P neighbouring pixels of one row,
 * (i, Px .. Px+P-1) for global id (x, i), written once on kernels/lanes.h's vfloat / vint
 * (float8 / int8 for P = 8, float / int for P = 1); lanes past the right edge work on the
 * edge pixel and are not stored. The global size is (ceil(W/P), H) padded up to the
 * work-group (launched as 16x8), and every work-item bounds-checks. No local memory.
 *
 * P = 8 (CPUs). Why explicit SIMD: vectorising one pixel per work-item is left to PoCL's
 * compiler, whose result depended on things no user controls. With one light its SLP pass
 * paired the colour channels into 2-wide vectors first and the work-group vectoriser then
 * gave up (5x slower); the light table's conditional loads and the packed float3 accesses
 * became gathers and scatters, whose speed varies by an order of magnitude between x86
 * cores. Here the 8 pixels are the lanes, the light table is uniform scalars, and per-pixel
 * data are scalar loads: the same on every CPU. No OpenCL builtin is called on x86 CPU
 * compilers: normalisation is common.h's CLAO_SAFE_NORMALIZE3_T, and x^y uses bp_log2 /
 * bp_exp2 below (about as accurate as PoCL's log2/exp2); other compilers (GPUs) use rsqrt,
 * log2 and exp2.
 *
 * P = 1 (GPUs: a work-item is one SIMT lane): a warp's loads of the packed float3 images
 * are contiguous (with P = 8 neighbouring threads read 96 bytes apart), the light table is
 * __constant (uniform reads: broadcast), and a background pixel stores the background
 * colour before it reads anything else.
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
 *
 * Work (BlinnPhong.work): streamed 56 B a pixel (position, normal, albedo 12 each, mask
 * and ao 4 each read, ao only when has_ao; colour 12 written); no taps; FLOPs 30 a pixel (normalising n and v,
 * ambient, AO^e, background select) and 60 a light (l and its attenuation 14, n.l, n.h and
 * h 16, the log2 / exp2 polynomials of x^B 24, the colour sums 6).
 */
#include "common.h"

#ifndef N_LIGHTS
#define N_LIGHTS 1
#endif
#ifndef BP_PIXELS_PER_ITEM
#define BP_PIXELS_PER_ITEM 8
#endif
#if BP_PIXELS_PER_ITEM != 8 && BP_PIXELS_PER_ITEM != 1
#error "blinn_phong.cl shades BP_PIXELS_PER_ITEM = 1 or 8 pixels per work-item"
#endif
#define CLAO_LANES BP_PIXELS_PER_ITEM
#include "lanes.h"

/* The light table is uniform: __constant where it fits OpenCL 1.2's minimum 64 KiB. */
#if N_LIGHTS * 8 * 4 <= 65536
#define BP_LIGHTS_SPACE __constant
#else
#define BP_LIGHTS_SPACE __global const
#endif

#if CLAO_CPU_MATH
/* log2(x) for finite x > 0 (denormals included), about 1 ulp: x = m 2^e with m in
 * [sqrt(1/2), sqrt(2)), z = m - 1 (exact), ln(1 + z) = z - z^2/2 + z^3 P(z) (Cephes logf's
 * minimax P), and log2 = e + z/ln 2 + (ln(1 + z) - z)/ln 2 with 1/ln 2 split in two. */
inline vfloat bp_log2(vfloat x) {
    const vint sub = x < 1.17549435e-38f;                /* denormal: scale by 2^24 */
    const vfloat xs = sub ? x * 16777216.0f : x;
    const vint bits = VAS_INT(xs);
    const vint e0 = ((bits >> 23) & 0xff) - 127;
    vint e = sub ? e0 - 24 : e0;
    vfloat m = VAS_FLOAT((bits & 0x007fffff) | 0x3f800000);  /* [1, 2) */
    const vint big = m > 1.41421356f;
    m = big ? 0.5f * m : m;
    e = big ? e + 1 : e;
    const vfloat z = m - 1.0f;
    const vfloat z2 = z * z;
    vfloat p = (vfloat)(7.0376836292e-2f);
    p = p * z - 1.1514610310e-1f;
    p = p * z + 1.1676998740e-1f;
    p = p * z - 1.2420140846e-1f;
    p = p * z + 1.4249322787e-1f;
    p = p * z - 1.6668057665e-1f;
    p = p * z + 2.0000714765e-1f;
    p = p * z - 2.4999993993e-1f;
    p = p * z + 3.3333331174e-1f;
    const vfloat r = z * z2 * p - 0.5f * z2;             /* ln(1 + z) - z */
    const float L_HI = 1.44269502162933349609375f;       /* float(1/ln 2) */
    const float L_LO = 1.9259629911783e-8f;              /* 1/ln 2 - L_HI */
    return VTO_FLOAT(e) + (z * L_HI + (z * L_LO + r * 1.44269504088896341f));
}

/* 2^z for z <= 0 (the only use: y log2 x with x in (0, 1], y >= 0 finite), about 1 ulp,
 * denormal results included, 0 below -160: z = n + g, |g| <= 1/2, 2^g by its Taylor series
 * in g ln 2 to degree 7 (truncation < 1e-8), scaled by 2^n in two steps (each normal). */
inline vfloat bp_exp2(vfloat z) {
    const vfloat zc = z > -160.0f ? z : -160.0f;
    const vint n = VTO_INT(zc - 0.5f);                   /* zc <= 0: n = round(zc) */
    const vfloat g = (zc - VTO_FLOAT(n)) * 0.693147181f;
    const vfloat p = 1.0f + g * (1.0f + g * (0.5f + g * (1.0f / 6.0f + g * (1.0f / 24.0f
                   + g * (1.0f / 120.0f + g * (1.0f / 720.0f + g * (1.0f / 5040.0f)))))));
    const vint n1 = n >> 1, n2 = n - n1;                 /* each >= -80: normal scales */
    return p * VAS_FLOAT((n1 + 127) << 23) * VAS_FLOAT((n2 + 127) << 23);
}
#define BP_LOG2(x) bp_log2(x)
#define BP_EXP2(x) bp_exp2(x)
#else
#define BP_LOG2(x) log2(x)
#define BP_EXP2(x) exp2(x)
#endif

/* x^y for x in [0, 1], y >= 0 (uniform), with x^0 = 1 (also at x = 0). */
inline vfloat pow01(vfloat x, float y) {
    const vfloat r = BP_EXP2(y * BP_LOG2(x > 0.0f ? x : 1.0f));
    return y == 0.0f ? (vfloat)(1.0f) : (x > 0.0f ? r : 0.0f);
}

__kernel void blinn_phong(__global const float* restrict position,
                          __global const float* restrict normal,
                          __global const float* restrict albedo,
                          __global const float* restrict mask,
                          __global const float* restrict ao,
                          BP_LIGHTS_SPACE float* restrict lights,
                          __global float* restrict color,
                          int width, int height, int has_ao,
                          float ambient, float shininess, float ao_power, int ao_ambient_only,
                          float bg_r, float bg_g, float bg_b)
{
    const int j0 = BP_PIXELS_PER_ITEM * (int)get_global_id(0);
    const int i = get_global_id(1);
    if (j0 >= width || i >= height) return;
    const vint jv = j0 + VLANE_IDS;
    const vint jc = jv < width ? jv : width - 1;        /* lanes past the edge: edge pixel */
    const vint idx = i * width + jc;
    const vint i3 = 3 * idx, i3y = i3 + 1, i3z = i3 + 2;
    const vint fg = VLOAD(mask, idx) > 0.5f;
#if BP_PIXELS_PER_ITEM == 1
    if (!fg) {                                          /* background: nothing else to read */
        color[i3] = bg_r; color[i3y] = bg_g; color[i3z] = bg_b;
        return;
    }
#endif

    const vfloat px = VLOAD(position, i3), py = VLOAD(position, i3y), pz = VLOAD(position, i3z);
    const vfloat cr = VLOAD(albedo, i3), cg = VLOAD(albedo, i3y), cb = VLOAD(albedo, i3z);
    vfloat vx, vy, vz, nx, ny, nz;
    CLAO_SAFE_NORMALIZE3_T(vfloat, vint, VRSQRT, -px, -py, -pz, 0.0f, 0.0f, 1.0f, vx, vy, vz);
    CLAO_SAFE_NORMALIZE3_T(vfloat, vint, VRSQRT, VLOAD(normal, i3), VLOAD(normal, i3y),
                           VLOAD(normal, i3z), vx, vy, vz, nx, ny, nz);

    vfloat dr = (vfloat)(0.0f), dg = (vfloat)(0.0f), db = (vfloat)(0.0f);
#if N_LIGHTS <= 16
#pragma unroll
#endif
    for (int k = 0; k < N_LIGHTS; ++k) {
        BP_LIGHTS_SPACE float* lk = lights + 8 * k;      /* uniform scalars */
        const int point = lk[0] > 0.5f;
        const vfloat dx = lk[1] - px, dy = lk[2] - py, dz = lk[3] - pz;
        vfloat lx, ly, lz;
        CLAO_SAFE_NORMALIZE3_T(vfloat, vint, VRSQRT, dx, dy, dz, nx, ny, nz, lx, ly, lz);
        if (!point) { lx = (vfloat)(lk[1]); ly = (vfloat)(lk[2]); lz = (vfloat)(lk[3]); }
        const vfloat d2 = dx * dx + dy * dy + dz * dz;
        const vfloat att = point && lk[7] > 0.5f ? 1.0f / (d2 > 1e-12f ? d2 : 1e-12f)
                                                 : (vfloat)(1.0f);
        const vfloat ndl = nx * lx + ny * ly + nz * lz;
        vfloat hx, hy, hz;
        CLAO_SAFE_NORMALIZE3_T(vfloat, vint, VRSQRT, lx + vx, ly + vy, lz + vz, nx, ny, nz,
                               hx, hy, hz);
        const vfloat ndh = nx * hx + ny * hy + nz * hz;
        const vfloat spec = pow01(CLAO_CLAMP01(ndh), shininess);
        const vint lit = ndl > 0.0f;
        dr += lit ? lk[4] * att * (ndl * cr + spec) : 0.0f;
        dg += lit ? lk[5] * att * (ndl * cg + spec) : 0.0f;
        db += lit ? lk[6] * att * (ndl * cb + spec) : 0.0f;
    }

    const vfloat a = has_ao ? VLOAD(ao, idx) : (vfloat)(1.0f);
    const vfloat occ = has_ao ? pow01(CLAO_CLAMP01(a), ao_power) : (vfloat)(1.0f);
    const vfloat ar = ambient * cr, ag = ambient * cg, ab = ambient * cb;
    vfloat o_r, o_g, o_b;
    if (ao_ambient_only) { o_r = ar * occ + dr; o_g = ag * occ + dg; o_b = ab * occ + db; }
    else { o_r = (ar + dr) * occ; o_g = (ag + dg) * occ; o_b = (ab + db) * occ; }
    o_r = fg ? o_r : bg_r;
    o_g = fg ? o_g : bg_g;
    o_b = fg ? o_b : bg_b;
#if BP_PIXELS_PER_ITEM == 1
    color[i3] = o_r; color[i3y] = o_g; color[i3z] = o_b;
#else
    const int n = width - j0;                           /* pixels of this item in the row */
    __global float* out = color + 3 * (i * width + j0);
#define BP_STORE(k, s) if (k < n) { out[3 * k] = o_r.s; out[3 * k + 1] = o_g.s;            \
                                    out[3 * k + 2] = o_b.s; }
    BP_STORE(0, s0) BP_STORE(1, s1) BP_STORE(2, s2) BP_STORE(3, s3)
    BP_STORE(4, s4) BP_STORE(5, s5) BP_STORE(6, s6) BP_STORE(7, s7)
#undef BP_STORE
#endif
}
