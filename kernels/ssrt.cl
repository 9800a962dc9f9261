/* ssrt.cl — screen-space ray-traced ambient occlusion (stage `ao.ssrt`).
 *
 * Estimates the same A(p) = (1/pi) ∫ V(p, w) (n·w) dw as the ray-traced reference (rtao.cl),
 * but traces the rays against the depth buffer instead of the scene: per foreground pixel p
 * (view-space P, unit normal n, depth d), RAYS cosine-distributed directions w about n
 * (sampling.h's Owen-scrambled Sobol points, decorrelated per pixel, as rtao.cl draws them),
 * each a segment P + t w, 0 < t <= radius (clipped so that its depth stays >= 5 % of d when
 * it heads towards the camera, SSRT_NEAR_FRACTION). The segment is projected to the screen
 * and walked texel by texel; A = (unoccluded rays) / RAYS.
 *
 * A direction below the pixel's face plane (n_g·w < 0; n_g reconstructed from the depth
 * buffer, depth_normals.h) is reflected into it, w - 2(n_g·w) n_g, as rtao.cl reflects those
 * below the hit triangle: on a faceted mesh with smooth shading normals the rays would
 * otherwise enter the facet the depth buffer holds and darken every curved surface.
 *
 * The occupancy model. Texel q (depth d_q, position Q, its face normal N_q reconstructed
 * from the depth buffer, so that its plane is the facet the depth holds, not the shading
 * normal's) stands for its tangent
 * plane, not a flat-fronted box (no stair-step self-occlusion on slanted surfaces): along the
 * view ray through a screen point (x, y), r = ((x - ox)/xs, (oy - y)/ys, -1), (ox, oy) the
 * principal point (the inverse of common.h's CLAO_PROJECT; depth 1), the plane lies at
 * depth d'(x, y) = (N_q·Q) / (N_q·r),
 * taken where N_q·r < 0 and bounded to [d_q / SSRT_PLANE_CLAMP, d_q SSRT_PLANE_CLAMP] (a
 * plane seen edge-on), d_q otherwise. The space from the plane to `thickness` behind it is
 * solid: the ray is blocked in q if its depth z along the crossing of q's footprint, from
 * screen parameter s to s_e, has z - d' in (0, T_q) somewhere; z - d' changes sign at most
 * once on a 3-D line against a plane, so the two ends decide: max(a, b) > 0 and min(a, b) <
 * T_q, a = z(s) - d'(s), b = z(s_e) - d'(s_e). T_q = thickness with one layer; with LAYERS 2,
 * T_q = min(thickness, d2_q - d_q) where the second depth layer has a surface (Mara,
 * McGuire, Nowrouzezahrai and Luebke 2016, "Fast Global Illumination Approximations on Deep
 * G-Buffers": the nearest surface behind the first bounds the first one's thickness). The
 * ray's depth is perspective-correct: 1/z is linear in the screen parameter s.
 *
 * The march is hierarchical (Uludag 2014, "Hi-Z Screen-Space Cone-Traced Reflections", GPU
 * Pro 5; McGuire and Mara 2014, "Efficient GPU Screen-Space Ray Tracing", JCGT 3(4)): with
 * MAX_LEVEL > 0 the `mip` chain holds each 2 x 2's minimum depth (filter.depth_mip, reduce:
 * min; the last row / column of a level covers the odd leftover, so the footprint of texel
 * (cx, cy) of level k is [cx 2^k, (cx + 1) 2^k) x [cy 2^k, (cy + 1) 2^k), the last ones
 * reaching the image's edge). At level k > 0 the ray's depth range over its crossing of the
 * cell is compared with the cell's minimum: wholly nearer, the cell is skipped and the march
 * climbs a level (at most MAX_LEVEL); otherwise it descends. At level 0 it takes the
 * tangent-plane test above, then moves on, climbing to level 1 where the ray passed in front
 * of the texel's depth (behind a surface it stays at level 0). So open space costs
 * O(log of the ray's length in pixels) steps, not one a texel. MAX_LEVEL 0 is the plain
 * texel walk (steps of at most one pixel, every texel the segment crosses). After
 * `max_steps` iterations, or where the segment leaves the screen, the ray counts as
 * unoccluded (what the depth buffer does not hold). The pixel's own texel is never tested.
 * A crossing ends at the cell boundary; the next starts SSRT_STEP_PX pixels past it.
 *
 * Compile-time defines: RAYS (>= 1), MAX_LEVEL (0 .. levels - 1 of the chain), LAYERS (1/2).
 * Work-group: any 2-D shape (LOCAL_2D = 16x8); the global size is padded, so the kernel
 * bounds-checks (x = column j < width, y = row i < height). No local memory.
 *
 * Buffers (row-major, row 0 = top):
 *   position float[H*W*3], normal float[H*W*3] (packed float3, view space), depth float[H*W]
 *   planes   float4[H*W] each texel's (face normal, normal·position), from `ssrt_planes`
 *   mip      float[sum of level sizes] (levels packed, level 0 first; read with MAX_LEVEL > 0)
 *   levels   int[3 * (MAX_LEVEL + 1)]: per level its element offset, width, height
 *   depth2   float[H*W] second layer's depth, +inf where none (read with LAYERS 2)
 *   ao       float[H*W] out; exactly 1 at background
 * Scalars: width, height, at = aspect tan(fov/2), t = tan(fov/2), shx, shy the principal
 *   point's shift (common.h), radius and thickness
 *   (world units), max_steps (iterations per ray), seed (the node's).
 * Twin: clao/reference/ssrt.py (float64).
 *
 * Work (SSRT.work): streamed 20 B a pixel for `ssrt_planes` (depth read, its neighbours
 * coherent; the float4 plane written; 40 FLOPs) and 32 B for the march (position, normal,
 * depth read, ao written; 4 more with LAYERS 2), 10 FLOPs a pixel; per ray one tap (the
 * texel plane of its first step, 16 B) and 60 FLOPs (the Sobol direction and its frame, the
 * reflection, the projection, one step). Steps past a ray's first depend on the depth
 * buffer, not on the parameters, and are not counted: the bound is a lower bound.
 */
#include "common.h"
#include "sampling.h"
#include "depth_normals.h"

#ifndef RAYS
#define RAYS 16
#endif
#ifndef MAX_LEVEL
#define MAX_LEVEL 0
#endif
#ifndef LAYERS
#define LAYERS 1
#endif

#define SSRT_NEAR_FRACTION 0.05f   /* a ray towards the camera stops at 5 % of p's depth */
#define SSRT_PLANE_CLAMP 2.0f      /* tangent-plane depth within [d/2, 2d] of its texel's */
#define SSRT_STEP_PX 0.01f         /* past a cell boundary, in pixels along the segment */

/* Depth of texel q's tangent plane along the view ray through screen point (x, y). */
inline float plane_depth(float x, float y, float hw, float hh, float xs, float ys,
                         float3 nq, float nq_q, float dq)
{
    const float den = nq.x * ((x - hw) / xs) + nq.y * ((hh - y) / ys) - nq.z;
    if (!(den < 0.0f)) return dq;
    const float dp = nq_q / den;
    return fmin(fmax(dp, dq * (1.0f / SSRT_PLANE_CLAMP)), dq * SSRT_PLANE_CLAMP);
}

/* `ssrt_planes`, once per run before `ssrt`: each texel's plane, (N_q, N_q·Q), N_q its face
 * normal from the depth buffer (depth_normals.h), Q its position; 0 at background. The march
 * reads one float4 per texel it tests instead of rebuilding the normal every time. */
__kernel void ssrt_planes(__global const float* restrict position,
                          __global const float* restrict depth,
                          __global float4* restrict planes,
                          int width, int height, float at, float t, float shx,
                          float shy)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int idx = i * width + j;
    const float d = depth[idx];
    if (is_background(d)) { planes[idx] = (float4)(0.0f); return; }
    float nx, ny, nz;
    depth_normal(depth, i, j, width, height, at, t, shx, shy, d, &nx, &ny, &nz);
    const float3 q = vload3(idx, position);
    planes[idx] = (float4)(nx, ny, nz, nx * q.x + ny * q.y + nz * q.z);
}

__kernel void ssrt(__global const float* restrict position,
                   __global const float* restrict normal,
                   __global const float* restrict depth,
                   __global const float4* restrict planes,
                   __global const float* restrict mip,
                   __global const int* restrict levels,
                   __global const float* restrict depth2,
                   __global float* restrict ao,
                   int width, int height, float at, float t, float shx, float shy,
                   float radius, float thickness,
                   int max_steps, uint seed)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int idx = i * width + j;
    const float d = depth[idx];
    if (is_background(d)) { ao[idx] = 1.0f; return; }
    const float3 p = vload3(idx, position);
    const float3 n = safe_normalize(vload3(idx, normal), (float3)(0.0f, 0.0f, 1.0f));
    float3 tb, bb;
    onb_frisvad(n, &tb, &bb);
    float hw, hh, xs, ys;
    CLAO_PROJECTION_CONSTANTS((float)width, (float)height, at, t, shx, shy, hw, hh, xs, ys);
    const float ax = p.x / d * xs + hw, ay = hh - p.y / d * ys;
    const float inv_a = 1.0f / d;
    const uint pixel_seed = hash_combine(hash_u32(seed), (uint)idx);
    const float3 ng = planes[idx].xyz;

    /* One loop over every march step of every ray of the pixel: a ray that ends (hit, off
     * the segment, out of steps) starts the next in the same iteration stream, so the
     * work-items of a SIMD group, whose rays take very different numbers of steps, stay
     * busy until their totals end, not until each group's longest ray does. The steps
     * each ray takes are exactly those of a loop per ray. */
    int visible = 0, r = 0, fresh = 1;
    int hit = 0, level = 0, own = 1, it = 0;
    float dx = 0.0f, dy = 0.0f, inv_b = 0.0f, s_end = 0.0f, idx_ = 0.0f, idy_ = 0.0f;
    float ds = 0.0f, s = 0.0f;
    for (;;) {
        if (fresh) {
            if (r >= RAYS) break;
            const float3 l = hemisphere_cosine(sobol_owen_2d((uint)r, pixel_seed));
            float3 w = l.x * tb + l.y * bb + l.z * n;
            const float below = dot(w, ng);
            if (below < 0.0f) w -= (2.0f * below) * ng;  /* reflect into the facet's side */
            float tend = radius;
            if (w.z > 0.0f) tend = fmin(tend, (1.0f - SSRT_NEAR_FRACTION) * d / w.z);
            const float3 e = p + tend * w;
            const float db = -e.z;
            const float bx = e.x / db * xs + hw, by = hh - e.y / db * ys;
            dx = bx - ax;
            dy = by - ay;
            const float len = sqrt(dx * dx + dy * dy);
            inv_b = 1.0f / db;
            /* the segment's part on the screen, s in [0, s_end] */
            s_end = 1.0f;
            if (dx > 0.0f) s_end = fmin(s_end, ((float)width - ax) / dx);
            if (dx < 0.0f) s_end = fmin(s_end, -ax / dx);
            if (dy > 0.0f) s_end = fmin(s_end, ((float)height - ay) / dy);
            if (dy < 0.0f) s_end = fmin(s_end, -ay / dy);
            idx_ = dx != 0.0f ? 1.0f / dx : 0.0f;
            idy_ = dy != 0.0f ? 1.0f / dy : 0.0f;
            ds = SSRT_STEP_PX / fmax(len, 1e-6f);
            hit = 0; level = 0; own = 1; it = 0; s = 0.0f; fresh = 0;
        }
        int end = !(s < s_end) || it >= max_steps;
        if (!end) {
            const float x = ax + s * dx, y = ay + s * dy;
            const int ix = clamp((int)floor(x), 0, width - 1);
            const int iy = clamp((int)floor(y), 0, height - 1);
            const int lw = levels[3 * level + 1], lh = levels[3 * level + 2];
            const int cx = min(ix >> level, lw - 1), cy = min(iy >> level, lh - 1);
            const float x0 = (float)(cx << level), y0 = (float)(cy << level);
            const float x1 = cx == lw - 1 ? (float)width : (float)((cx + 1) << level);
            const float y1 = cy == lh - 1 ? (float)height : (float)((cy + 1) << level);
            const float sx = dx > 0.0f ? (x1 - ax) * idx_ : (dx < 0.0f ? (x0 - ax) * idx_ : INFINITY);
            const float sy = dy > 0.0f ? (y1 - ay) * idy_ : (dy < 0.0f ? (y0 - ay) * idy_ : INFINITY);
            const float se = fmin(fmin(sx, sy), s_end);
            if (own) {                                   /* the pixel's own texel */
                own = 0;
                s = se + ds;
            } else {
                const float zs = 1.0f / ((1.0f - s) * inv_a + s * inv_b);
                const float ze = 1.0f / ((1.0f - se) * inv_a + se * inv_b);
                if (MAX_LEVEL > 0 && level > 0) {
                    const float cmin = mip[levels[3 * level] + cy * lw + cx];
                    if (fmax(zs, ze) < cmin) { s = se + ds; level = min(level + 1, MAX_LEVEL); }
                    else --level;
                } else {
                    const int q = iy * width + ix;
                    const float dq = depth[q];
                    if (!is_background(dq)) {
                        const float4 pl = planes[q];
                        const float3 nq = pl.xyz;
                        const float nq_q = pl.w;
                        const float xe = ax + se * dx, ye = ay + se * dy;
                        const float a = zs - plane_depth(x, y, hw, hh, xs, ys, nq, nq_q, dq);
                        const float b = ze - plane_depth(xe, ye, hw, hh, xs, ys, nq, nq_q, dq);
                        float tq = thickness;
#if LAYERS == 2
                        const float d2 = depth2[q];
                        if (d2 < INFINITY) tq = fmin(tq, d2 - dq);
#endif
                        hit = fmax(a, b) > 0.0f && fmin(a, b) < tq;
                    }
                    s = se + ds;
                    /* climb only out of a texel the ray passed in front of: behind a
                     * surface the next texels are likely behind it too, and a coarse cell
                     * would send it back */
                    level = MAX_LEVEL > 0 && fmax(zs, ze) < dq ? 1 : 0;
                }
            }
            ++it;
            end = hit;
        }
        if (end) { visible += hit ? 0 : 1; ++r; fresh = 1; }
    }
    ao[idx] = (float)visible * (1.0f / (float)RAYS);
}
