/* bench/naive/ssao.cl — the yardstick for kernels/ssao.cl: the same SSAO (Crytek/Chapman
 * normal-oriented hemisphere, `depth_test: nearest`), written the plain way, with no tuning
 * for any vectoriser: OpenCL builtins (normalize, cross, dot, fabs, clamp, smoothstep),
 * float3 values, vload3, a runtime sample count and early exits.
 *
 * Same arguments, buffers and results as `ssao` in kernels/ssao.cl (see its header), except
 * that `samples_count` is a kernel argument. Any 2-D work-group; the grid may be padded. */

inline float3 load3(__global const float* a, int idx) { return vload3(idx, a); }

__kernel void ssao_naive(__global const float* position,
                         __global const float* normal,
                         __global const float* depth,
                         __constant float* samples,
                         __global const float* noise,
                         __global float* ao,
                         int width, int height, float at, float t,
                         float radius, float bias, int samples_count, int noise_size)
{
    int j = get_global_id(0);
    int i = get_global_id(1);
    if (j >= width || i >= height) return;
    int idx = i * width + j;
    float d = depth[idx];
    if (!(d < INFINITY) || !(d > 0.0f)) { ao[idx] = 1.0f; return; }

    float3 p = load3(position, idx);
    float3 n = load3(normal, idx);
    float l2 = dot(n, n);
    n = (l2 > 1e-20f && l2 < INFINITY) ? n * rsqrt(l2) : (float3)(0.0f, 0.0f, 1.0f);
    float3 r = load3(noise, (i % noise_size) * noise_size + (j % noise_size));

    float3 tg, bt;
    float3 g = r - n * dot(r, n);
    float g2 = dot(g, g);
    if (g2 > 1e-6f * dot(r, r) && g2 > 1e-20f) {
        tg = normalize(g);
        bt = cross(n, tg);
    } else {
        float s = n.z >= 0.0f ? 1.0f : -1.0f;
        float a = -1.0f / (s + n.z);
        float c = n.x * n.y * a;
        tg = (float3)(1.0f + s * n.x * n.x * a, s * c, -s * n.x);
        bt = (float3)(c, s + n.y * n.y * a, -n.y);
    }

    float occlusion = 0.0f;
    for (int k = 0; k < samples_count; ++k) {
        float3 ks = vload3(k, samples);
        float3 sp = p + radius * (tg * ks.x + bt * ks.y + n * ks.z);
        float w = -sp.z;
        if (!(w > 0.0f)) continue;
        float x = (sp.x / (w * at) + 1.0f) * 0.5f * (float)width;
        float y = (1.0f - sp.y / (w * t)) * 0.5f * (float)height;
        if (!(x >= 0.0f && x < (float)width && y >= 0.0f && y < (float)height)) continue;
        int sj = min((int)floor(x), width - 1);
        int si = min((int)floor(y), height - 1);
        float ds = depth[si * width + sj];
        if (!(ds < INFINITY) || !(ds > 0.0f)) continue;
        if (ds <= w - bias) {
            float dd = fabs(d - ds);
            occlusion += dd > 0.0f ? smoothstep(0.0f, 1.0f, radius / dd) : 1.0f;
        }
    }
    ao[idx] = clamp(1.0f - occlusion / (float)samples_count, 0.0f, 1.0f);
}
