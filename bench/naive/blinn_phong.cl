/* bench/naive/blinn_phong.cl — the yardstick for kernels/blinn_phong.cl: the same
 * Blinn-Phong shading with AO, written the plain way, with no tuning for any vectoriser:
 * float3 values and vload3/vstore3, a runtime light count, branches, and the OpenCL
 * builtins normalize, dot, pow, clamp.
 *
 * Same buffers and results (to float rounding) as kernels/blinn_phong.cl (see its header),
 * except that `n_lights` is a kernel argument. Any 2-D work-group; the grid may be padded. */

inline float3 safe_unit(float3 v, float3 fallback) {
    float l2 = dot(v, v);
    return (l2 > 1e-20f && l2 < INFINITY) ? v * rsqrt(l2) : fallback;
}

inline float pow01n(float x, float y) { return y == 0.0f ? 1.0f : (x > 0.0f ? pow(x, y) : 0.0f); }

__kernel void blinn_phong_naive(__global const float* position,
                                __global const float* normal,
                                __global const float* albedo,
                                __global const float* mask,
                                __global const float* ao,
                                __global const float* lights,
                                __global float* color,
                                int width, int height, int has_ao,
                                float ambient, float shininess, float ao_power,
                                int ao_ambient_only, float bg_r, float bg_g, float bg_b,
                                int n_lights)
{
    int j = get_global_id(0);
    int i = get_global_id(1);
    if (j >= width || i >= height) return;
    int idx = i * width + j;
    if (!(mask[idx] > 0.5f)) { vstore3((float3)(bg_r, bg_g, bg_b), idx, color); return; }
    float3 p = vload3(idx, position);
    float3 c = vload3(idx, albedo);
    float3 v = safe_unit(-p, (float3)(0.0f, 0.0f, 1.0f));
    float3 n = safe_unit(vload3(idx, normal), v);
    float3 direct = (float3)(0.0f);
    for (int k = 0; k < n_lights; ++k) {
        __global const float* lk = lights + 8 * k;
        float3 l, rgb = (float3)(lk[4], lk[5], lk[6]);
        float att = 1.0f;
        if (lk[0] > 0.5f) {
            float3 dv = (float3)(lk[1], lk[2], lk[3]) - p;
            l = safe_unit(dv, n);
            if (lk[7] > 0.5f) att = 1.0f / fmax(dot(dv, dv), 1e-12f);
        } else {
            l = (float3)(lk[1], lk[2], lk[3]);
        }
        float ndl = dot(n, l);
        if (ndl > 0.0f) {
            float3 h = safe_unit(l + v, n);
            float spec = pow01n(clamp(dot(n, h), 0.0f, 1.0f), shininess);
            direct += rgb * att * (ndl * c + spec);
        }
    }
    float occ = has_ao ? pow01n(clamp(ao[idx], 0.0f, 1.0f), ao_power) : 1.0f;
    float3 amb = ambient * c;
    float3 out = ao_ambient_only ? amb * occ + direct : (amb + direct) * occ;
    vstore3(out, idx, color);
}
