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
 * Work-group: any 2-D shape (launched as LOCAL_2D = 16x8); the global size is padded, so the
 * kernel bounds-checks (x = column j < width, y = row i < height). No local memory.
 *
 * Buffers (row-major, row 0 = top; vectors packed float3, vload3/vstore3):
 *   position float[H*W*3]   view space, world units
 *   normal   float[H*W*3]   view space, unit, facing the camera
 *   albedo   float[H*W*3]   linear RGB
 *   mask     float[H*W]     1 at geometry, 0 at background
 *   ao       float[H*W]     accessibility; read only when has_ao != 0 (else any buffer)
 *   lights   float[n_lights*8]  per light: kind (0 directional, 1 point), x, y, z
 *                           (directional: unit vector toward the light; point: position),
 *                           r, g, b (colour * intensity), falloff (0 none, 1 inverse square)
 *   color    float[H*W*3]   output, linear RGB
 */
#include "common.h"

/* x^y for x in [0, 1], y >= 0, with x^0 = 1 (also at x = 0): exp2(y log2 x), several times
 * cheaper than the general pow() on PoCL; relative error ~ (1 + |y log2 x|) * a few ulp. */
inline float pow01(float x, float y) {
    if (y == 0.0f) return 1.0f;
    return x > 0.0f ? exp2(y * log2(x)) : 0.0f;
}

__kernel void blinn_phong(__global const float* restrict position,
                          __global const float* restrict normal,
                          __global const float* restrict albedo,
                          __global const float* restrict mask,
                          __global const float* restrict ao,
                          __global const float* restrict lights,
                          __global float* restrict color,
                          int width, int height, int n_lights, int has_ao,
                          float ambient, float shininess, float ao_power, int ao_ambient_only,
                          float bg_r, float bg_g, float bg_b)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int idx = i * width + j;

    if (!(mask[idx] > 0.5f)) { vstore3((float3)(bg_r, bg_g, bg_b), idx, color); return; }

    const float3 p = vload3(idx, position);
    const float3 c = vload3(idx, albedo);
    const float3 v = safe_normalize(-p, (float3)(0.0f, 0.0f, 1.0f));
    const float3 n = safe_normalize(vload3(idx, normal), v);

    float3 direct = (float3)(0.0f);
    for (int k = 0; k < n_lights; ++k) {
        __global const float* lk = lights + 8 * k;
        const float3 lv = (float3)(lk[1], lk[2], lk[3]);
        float3 l = lv;
        float att = 1.0f;
        if (lk[0] > 0.5f) {                         /* point light */
            const float3 dv = lv - p;
            l = safe_normalize(dv, n);
            if (lk[7] > 0.5f) att = 1.0f / fmax(dot(dv, dv), 1e-12f);
        }
        const float ndl = dot(n, l);
        if (ndl > 0.0f) {
            const float3 h = safe_normalize(l + v, n);
            const float spec = pow01(fmin(fmax(dot(n, h), 0.0f), 1.0f), shininess);
            direct += (float3)(lk[4], lk[5], lk[6]) * att * (ndl * c + spec);
        }
    }

    const float occ = has_ao ? pow01(clamp01(ao[idx]), ao_power) : 1.0f;
    const float3 amb = ambient * c;
    const float3 out = ao_ambient_only ? amb * occ + direct : (amb + direct) * occ;
    vstore3(out, idx, color);
}
