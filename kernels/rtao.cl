/* rtao.cl — ray-traced ambient occlusion, the reference every AO technique is measured by
 * (stage `ao.rtao`).
 *
 * For each G-buffer pixel, estimates A(p) = (1/pi) ∫ V(p, w) (n·w) dw (COSINE = 1: directions
 * cosine-distributed, A = mean V) or the unweighted hemisphere average (COSINE = 0: uniform
 * directions, A = mean V), V = 0 where a ray from p hits geometry within max_distance.
 * FALLOFF = 1 replaces the hard cut by GTAO's distance falloff (Jimenez et al. 2016, XeGTAO's
 * weight clamp01(t falloff_mul + falloff_add), 1 up to (1 - falloff_range) max_distance and 0
 * at max_distance): the closest hit at distance t counts 1 - w(t) unoccluded, a miss 1, so a
 * technique with its falloff on is compared with truth of its own definition. It needs the
 * closest hit (trace_closest), not any hit, so it is slower than the default.
 * Directions come from sampling.h: Owen-scrambled Sobol points, decorrelated per pixel.
 * A direction sampled about the shading normal n that falls below the hit triangle's plane
 * (n_g·ω < 0, n_g its face normal turned to the camera side) is reflected into it,
 * ω − 2(n_g·ω)n_g (docs/conventions.md; twin: clao.reference.sampling.reflect_below_geometric), so a convex
 * object alone has AO 1 everywhere however coarse its smooth shading.
 *
 `rtao_origins` (once) moves p and n to world space (the G-buffer is view space, the BVH
 * world space: row0..row2 are the view → world 3x4 matrix, rotation | translation) and
 * offsets the origin; `rtao_accumulate` traces samples [sample_begin, sample_begin +
 * sample_count) of every pixel and adds the number of unoccluded rays to `visible`; the host
 * launches it batch after batch (kernel time limits, progress); `rtao_finish` turns the count
 * into AO and its standard error.
 *
 * Ray origins: p moves along n by a scale-aware distance, ORIGIN_OFFSET (2^-21) times the
 * largest magnitude that went into computing p — as Wächter and Binder (Ray Tracing Gems
 * ch. 6) bound a hit point's float error by its magnitude, here also counting the view →
 * world transform and the hit triangle's vertices — so no surface shadows itself at any
 * scene scale or distance from the origin.
 *
 * Work-group: any 2-D shape (launched 16x8), bounds-checked. Buffers (row-major, row 0 top):
 *   position, normal  float[H*W*3]  view space (vload3); background: depth +inf
 *   depth             float[H*W]
 *   BVH_PARAMS        the BVH, binary (bvh.h) or 4-wide (bvh4.h) by BVH_WIDE (trace.h)
 *   origin            float4[H*W]   world-space ray origin; as_int(.w): 0 background,
 *                                   slot + 1 of the hit triangle, -1 geometry without one
 *   world_normal      float4[H*W]   world-space unit normal
 *   face_normal       float4[F]     world-space unit face normal by original triangle id
 *                                   (0 for degenerate triangles)
 *   visible           float[H*W]    running count of unoccluded rays (accumulate; with
 *                                   FALLOFF their weights 1 - w(t))
 *   ao, stderr_out    float[H*W]    results (finish); background: ao 1, stderr 0
 *
 * Work (RTAO.work): streamed per pixel 28 B in and 32 B out (rtao_origins), 40 B a batch
 * (rtao_accumulate re-reads origin and normal, updates visible) and 16 B (rtao_finish);
 * per ray one tap (its first BVH node, 64 B) and 40 FLOPs (the sample's direction and
 * frame, the ray's set-up). Traversal beyond the root depends on the scene, not on the
 * parameters, and is not counted: the bound is a lower bound.
 */
#include "common.h"
#include "sampling.h"
#include "trace.h"

#ifndef COSINE
#define COSINE 1
#endif
#ifndef FALLOFF
#define FALLOFF 0
#endif
#ifndef ORIGIN_OFFSET
#define ORIGIN_OFFSET 4.76837158203125e-07f   /* 2^-21 (~4-8 float32 ulps) of the scale */
#endif

inline float max_abs3(float3 v) { v = fabs(v); return fmax(fmax(v.x, v.y), v.z); }

/* Robust ray origins, once per run: p and n to world space, then p moved off the surface by
 * ORIGIN_OFFSET times the largest magnitude that went into computing p: |p_world|,
 * |p_view| + |camera| (the transform) and the vertices of the triangle p lies on, found by
 * a ray from the camera through p (a hit point's error scales with its triangle's vertex
 * magnitudes, not with its own). as_int(origin.w) = that triangle's slot + 1 (accumulate
 * reads its plane from it), 0 for background, -1 where the camera ray found none. */
__kernel void rtao_origins(__global const float* restrict position,
                           __global const float* restrict normal,
                           __global const float* restrict depth,
                           BVH_PARAMS,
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
    const int tri = trace_closest(BVH_ARGS, cam, p - cam, 0.0f, 2.0f, &t, &u, &v);
    if (tri >= 0) {
        float3 v0, e1, e2;
        trace_triangle(BVH_ARGS, tri, &v0, &e1, &e2);
        scale = fmax(scale, fmax(max_abs3(v0), fmax(max_abs3(v0 + e1), max_abs3(v0 + e2))));
    }
    origin[c] = (float4)(p + n * (scale * ORIGIN_OFFSET), as_float(tri >= 0 ? tri + 1 : -1));
    world_normal[c] = (float4)(n, 0.0f);
}

/* The hit triangle's unit face normal (face_normal: computed in float64 from the scene's
   vertices, so far from the origin it is the facet's plane and not float32's rounding of
   it), turned to the camera side; n itself where there is no triangle. */
inline float3 geometric_normal(BVH_PARAMS, __global const float4* restrict face_normal,
                               int slot, float3 org, float3 cam, float3 n)
{
    if (slot < 0) return n;
    const float3 g = face_normal[trace_triangle_id(BVH_ARGS, slot)].xyz;
    if (!(dot(g, g) > 0.5f)) return n;              /* degenerate triangle: stored as 0 */
    return dot(g, cam - org) < 0.0f ? -g : g;
}

__kernel void rtao_accumulate(__global const float4* restrict origin,
                              __global const float4* restrict world_normal,
                              BVH_PARAMS,
                              __global const float4* restrict face_normal,
                              __global float* restrict visible,
                              int width, int height, float max_distance,
                              uint sample_begin, uint sample_count, uint seed, float4 camera,
                              float falloff_mul, float falloff_add)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    const float4 o4 = origin[c];
    const int tag = as_int(o4.w);
    if (tag == 0) return;
    const float3 org = o4.xyz;
    const float3 n = world_normal[c].xyz;
    const float3 ng = geometric_normal(BVH_ARGS, face_normal, tag - 1, org, camera.xyz, n);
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
        float3 dir = l.x * t + l.y * b + l.z * n;
        const float below = dir.x * ng.x + dir.y * ng.y + dir.z * ng.z;
        if (below < 0.0f) dir -= (2.0f * below) * ng;      /* reflect into the facet's side */
#if FALLOFF
        float th, uh, vh;
        const int hit = trace_closest(BVH_ARGS, org, dir, 0.0f, max_distance, &th, &uh, &vh);
        count += hit >= 0 ? 1.0f - clamp01(th * falloff_mul + falloff_add) : 1.0f;
#else
        count += trace_any(BVH_ARGS, org, dir, 0.0f, max_distance) ? 0.0f : 1.0f;
#endif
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
