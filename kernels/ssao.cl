/* ssao.cl — Crytek/Chapman normal-oriented hemisphere SSAO (stage `ao.ssao`).
 *
 * For each pixel p (view-space position P, unit normal n, depth d = -P.z) the kernel takes
 * SAMPLES points of a tangent-space hemisphere kernel k_s (z >= 0, made on the host), rotates
 * them with a per-pixel noise vector r = noise[i % NOISE_SIZE][j % NOISE_SIZE] through the
 * Gram-Schmidt frame T = normalize(r - n(r.n)), B = n x T, N = n (Frisvad/Duff basis when r
 * is (nearly) parallel to n or zero), and places S = P + radius (T k.x + B k.y + N k.z).
 * S is projected to pixel (floor of its continuous coordinates); off-screen samples and
 * samples landing on background never occlude. Otherwise, with d_scene the depth there,
 *     occluded  = d_scene <= -S.z - bias
 *     weight    = smoothstep(0, 1, radius / |d - d_scene|)      (1 where d == d_scene)
 *     AO        = clamp(1 - sum(occluded * weight) / SAMPLES, 0, 1)       (accessibility)
 * Background pixels (depth +inf, or not > 0) get AO exactly 1.
 *
 * Compile-time defines: SAMPLES (>= 1), NOISE_SIZE (>= 1).
 * Work-group: any 2-D shape (launched as LOCAL_2D = 16x8); the global size is padded to it,
 * so every kernel bounds-checks (x = column j < width, y = row i < height). No local memory.
 *
 * Buffers (row-major, row 0 = top of the image):
 *   position  float[H*W*3]  view-space position, packed float3 (vload3)
 *   normal    float[H*W*3]  view-space unit normal facing the camera, packed float3
 *   depth     float[H*W]    -z of position; +inf at background
 *   samples   float[SAMPLES*3]        tangent-space kernel points, packed float3 (constant)
 *   noise     float[NOISE_SIZE^2*3]   rotation vectors (z = 0), row-major [i % NS][j % NS]
 *   ao        float[H*W]    output accessibility in [0, 1]
 * Scalars: width, height; at = aspect * tan(fov_y/2), t = tan(fov_y/2) (projection);
 *          radius (world units, > 0), bias (world units, >= 0).
 */
#include "common.h"

#ifndef SAMPLES
#define SAMPLES 32
#endif
#ifndef NOISE_SIZE
#define NOISE_SIZE 4
#endif

/* Gram-Schmidt is used while |r - n(r.n)|^2 > SSAO_GS_EPS * |r|^2 (the reference matches). */
#define SSAO_GS_EPS 1e-6f

__kernel void ssao(__global const float* restrict position,
                   __global const float* restrict normal,
                   __global const float* restrict depth,
                   __constant float* samples,
                   __global const float* restrict noise,
                   __global float* restrict ao,
                   int width, int height, float at, float t,
                   float radius, float bias)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int idx = i * width + j;

    const float d = depth[idx];
    if (is_background(d)) { ao[idx] = 1.0f; return; }

    const float3 p = vload3(idx, position);
    const float3 n = safe_normalize(vload3(idx, normal), (float3)(0.0f, 0.0f, 1.0f));
    const float3 r = vload3((i % NOISE_SIZE) * NOISE_SIZE + (j % NOISE_SIZE), noise);

    float3 tg, bt;
    const float3 g = r - n * dot(r, n);
    const float g2 = dot(g, g);
    if (g2 > SSAO_GS_EPS * dot(r, r) && g2 > CLAO_EPS) {
        tg = g * rsqrt(g2);
        bt = cross(n, tg);
    } else {
        onb_frisvad(n, &tg, &bt);
    }

    float occlusion = 0.0f;
    for (int s = 0; s < SAMPLES; ++s) {
        const float3 k = vload3(s, samples);
        const float3 sp = p + radius * (tg * k.x + bt * k.y + n * k.z);
        const float2 xy = project_to_pixel(sp, width, height, at, t);
        if (!(xy.x >= 0.0f && xy.x < (float)width && xy.y >= 0.0f && xy.y < (float)height))
            continue;                                   /* off-screen: not occluded */
        const int sj = min((int)xy.x, width - 1);       /* floor: xy >= 0 */
        const int si = min((int)xy.y, height - 1);
        const float ds = depth[si * width + sj];
        if (is_background(ds)) continue;                /* background never occludes */
        if (ds <= -sp.z - bias) {
            const float dd = fabs(d - ds);
            occlusion += dd > 0.0f ? smoothstep01(0.0f, 1.0f, radius / dd) : 1.0f;
        }
    }
    ao[idx] = clamp01(1.0f - occlusion / (float)SAMPLES);
}
