/* rtao.cl — ray-traced ambient occlusion, the reference every AO technique is measured by
 * (stage `ao.rtao`).
 *
 * For each G-buffer pixel, estimates A(p) = (1/pi) ∫ V(p, w) (n·w) dw (COSINE = 1: directions
 * cosine-distributed, A = mean V) or the unweighted hemisphere average (COSINE = 0: uniform
 * directions, A = mean V), V = 0 where a ray from p hits geometry within max_distance.
 * Directions come from sampling.h: Owen-scrambled Sobol points, decorrelated per pixel.
 *
 `rtao_origins` (once) moves p and n to world space (the G-buffer is view space, the BVH
 * world space: row0..row2 are the view → world 3x4 matrix, rotation | translation) and
 * offsets the origin; `rtao_accumulate` traces samples [sample_begin, sample_begin +
 * sample_count) of every pixel and adds the number of unoccluded rays to `visible`; the host
 * launches it batch after batch (kernel time limits, progress); `rtao_finish` turns the count
 * into AO and its standard error.
 *
 * Ray origins: p moves along n by a scale-aware distance, ORIGIN_OFFSET (2^-20) times the
 * largest magnitude that went into computing p — as Wächter and Binder (Ray Tracing Gems
 * ch. 6) bound a hit point's float error by its magnitude, here also counting the view →
 * world transform and the hit triangle's vertices — so no surface shadows itself at any
 * scene scale or distance from the origin.
 *
 * Work-group: any 2-D shape (launched 16x8), bounds-checked. Buffers (row-major, row 0 top):
 *   position, normal  float[H*W*3]  view space (vload3); background: depth +inf
 *   depth             float[H*W]
 *   nodes_*, tri_*    the BVH of bvh.h
 *   origin            float4[H*W]   world-space ray origin; .w = 1 geometry, 0 background
 *   world_normal      float4[H*W]   world-space unit normal
 *   visible           float[H*W]    running count of unoccluded rays (accumulate)
 *   ao, stderr_out    float[H*W]    results (finish); background: ao 1, stderr 0
 */
#include "common.h"
#include "sampling.h"
#include "bvh.h"

#ifndef COSINE
#define COSINE 1
#endif
#ifndef ORIGIN_OFFSET
#define ORIGIN_OFFSET 9.5367431640625e-07f   /* 2^-20 (~8-16 float32 ulps) of the scale */
#endif

inline float max_abs3(float3 v) { v = fabs(v); return fmax(fmax(v.x, v.y), v.z); }

/* Robust ray origins, once per run: p and n to world space, then p moved off the surface by
 * ORIGIN_OFFSET times the largest magnitude that went into computing p: |p_world|,
 * |p_view| + |camera| (the transform) and the vertices of the triangle p lies on, found by
 * a ray from the camera through p (a hit point's error scales with its triangle's vertex
 * magnitudes, not with its own). origin.w = 1 for geometry, 0 for background. */
__kernel void rtao_origins(__global const float* restrict position,
                           __global const float* restrict normal,
                           __global const float* restrict depth,
                           __global const float4* restrict nodes_min,
                           __global const float4* restrict nodes_max,
                           __global const float4* restrict tri_v0,
                           __global const float4* restrict tri_e1,
                           __global const float4* restrict tri_e2,
                           __global float4* restrict origin,
                           __global float4* restrict world_normal,
                           int width, int height, float4 row0, float4 row1, float4 row2)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    if (is_background(depth[c])) {
        origin[c] = (float4)(0.0f);
        world_normal[c] = (float4)(0.0f, 0.0f, 1.0f, 0.0f);
        return;
    }
    const float3 pv = vload3(c, position);
    const float3 nv = safe_normalize(vload3(c, normal), (float3)(0.0f, 0.0f, 1.0f));
    const float3 cam = (float3)(row0.w, row1.w, row2.w);
    const float3 p = (float3)(dot(row0.xyz, pv), dot(row1.xyz, pv), dot(row2.xyz, pv)) + cam;
    const float3 n = safe_normalize((float3)(dot(row0.xyz, nv), dot(row1.xyz, nv),
                                             dot(row2.xyz, nv)), (float3)(0.0f, 1.0f, 0.0f));
    float scale = fmax(max_abs3(p), max_abs3(pv) + max_abs3(cam));
    float t, u, v;
    const int tri = bvh_closest_hit(nodes_min, nodes_max, tri_v0, tri_e1, tri_e2, cam, p - cam,
                                    0.0f, 2.0f, &t, &u, &v);
    if (tri >= 0) {
        const float3 v0 = tri_v0[tri].xyz;
        scale = fmax(scale, fmax(max_abs3(v0), fmax(max_abs3(v0 + tri_e1[tri].xyz),
                                                    max_abs3(v0 + tri_e2[tri].xyz))));
    }
    origin[c] = (float4)(p + n * (scale * ORIGIN_OFFSET), 1.0f);
    world_normal[c] = (float4)(n, 0.0f);
}

__kernel void rtao_accumulate(__global const float4* restrict origin,
                              __global const float4* restrict world_normal,
                              __global const float4* restrict nodes_min,
                              __global const float4* restrict nodes_max,
                              __global const float4* restrict tri_v0,
                              __global const float4* restrict tri_e1,
                              __global const float4* restrict tri_e2,
                              __global float* restrict visible,
                              int width, int height, float max_distance,
                              uint sample_begin, uint sample_count, uint seed)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    const float4 o4 = origin[c];
    if (o4.w == 0.0f) return;
    const float3 org = o4.xyz;
    const float3 n = world_normal[c].xyz;
    float3 t, b;
    onb_frisvad(n, &t, &b);

    const uint pixel_seed = hash_combine(hash_u32(seed), (uint)c);
    float count = 0.0f;
    for (uint s = 0; s < sample_count; ++s) {
        const float2 u = sobol_owen_2d(sample_begin + s, pixel_seed);
#if COSINE
        const float3 l = hemisphere_cosine(u);
#else
        const float3 l = hemisphere_uniform(u);
#endif
        const float3 dir = l.x * t + l.y * b + l.z * n;
        count += bvh_any_hit(nodes_min, nodes_max, tri_v0, tri_e1, tri_e2, org, dir, 0.0f,
                             max_distance) ? 0.0f : 1.0f;
    }
    visible[c] += count;
}

__kernel void rtao_finish(__global const float* restrict depth,
                          __global const float* restrict visible,
                          __global float* restrict ao,
                          __global float* restrict stderr_out,
                          int width, int height, float samples)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    if (is_background(depth[c])) { ao[c] = 1.0f; stderr_out[c] = 0.0f; return; }
    const float a = clamp01(visible[c] / samples);
    ao[c] = a;
    /* binary outcomes: sample variance a(1-a)·N/(N-1), so the mean's error is
       sqrt(a(1-a)/(N-1)); an upper bound for low-discrepancy points */
    stderr_out[c] = samples > 1.0f ? sqrt(a * (1.0f - a) / (samples - 1.0f)) : 1.0f;
}
