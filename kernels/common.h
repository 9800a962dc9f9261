/* common.h — shared maths for clao's kernels (OpenCL C 1.2).
 *
 * Layout used by every image kernel: row-major images, row 0 at the top of the picture;
 * scalars are float[H*W]; vectors are packed float3 (float[H*W*3], read with vload3 and
 * written with vstore3), which is exactly numpy's H x W x 3 float32 layout.
 * Background pixels have depth = +INFINITY and position = normal = 0.
 *
 * Projection: view space is right-handed, the camera looks down -Z. With a = W/H and
 * t = tan(fov_y/2), pixel (i, j) centre maps to direction ((2(j+.5)/W-1)·a·t, (1-2(i+.5)/H)·t, -1).
 * Kernels get (width, height, at = a·t, t) as arguments.
 */
#ifndef CLAO_COMMON_H
#define CLAO_COMMON_H

#define CLAO_EPS 1e-20f

inline int is_background(float depth) { return !(depth < INFINITY) || !(depth > 0.0f); }

/* Normalise v; return fallback where v is zero, tiny or not finite. */
inline float3 safe_normalize(float3 v, float3 fallback) {
    float len2 = dot(v, v);
    if (!(len2 > CLAO_EPS) || !(len2 < INFINITY)) return fallback;
    return v * rsqrt(len2);
}

inline float clamp01(float x) { return fmin(fmax(x, 0.0f), 1.0f); }

/* Smoothstep with the GLSL definition; defined for e0 == e1 (a step). */
inline float smoothstep01(float e0, float e1, float x) {
    float d = e1 - e0;
    float t = d != 0.0f ? clamp01((x - e0) / d) : (x >= e1 ? 1.0f : 0.0f);
    return t * t * (3.0f - 2.0f * t);
}

/* View-space point -> continuous pixel coordinates (x = column, y = row), pixel centres at
 * integer + 0.5. Points at or behind the camera plane map to a far-off-screen value. */
inline float2 project_to_pixel(float3 p, int width, int height, float at, float t) {
    float w = -p.z;
    if (!(w > 0.0f)) return (float2)(-1e30f, -1e30f);
    float ndc_x = p.x / (w * at);
    float ndc_y = p.y / (w * t);
    return (float2)((ndc_x + 1.0f) * 0.5f * (float)width, (1.0f - ndc_y) * 0.5f * (float)height);
}

/* Unnormalised view ray (z = -1) through the centre of pixel (i, j). */
inline float3 pixel_ray(int i, int j, int width, int height, float at, float t) {
    return (float3)((2.0f * ((float)j + 0.5f) / (float)width - 1.0f) * at,
                    (1.0f - 2.0f * ((float)i + 0.5f) / (float)height) * t, -1.0f);
}

/* Orthonormal basis around unit n (Duff et al. 2017, "Building an Orthonormal Basis,
 * Revisited"): branch-free, no degenerate case. */
inline void onb_frisvad(float3 n, float3* t, float3* b) {
    float s = n.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (s + n.z);
    float c = n.x * n.y * a;
    *t = (float3)(1.0f + s * n.x * n.x * a, s * c, -s * n.x);
    *b = (float3)(c, s + n.y * n.y * a, -n.y);
}

#endif
