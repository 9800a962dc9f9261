/* raycast.cl — the G-buffer by primary rays through the scene's BVH on the device (stage
 * `gbuffer.raycast`), the same G-buffer as `gbuffer.embree` so a pipeline can stay on the GPU.
 *
 * One ray per pixel centre, from the camera, starting on the near plane. At the closest hit:
 * position = unit view direction × distance (view space), depth = -z, normal interpolated
 * from the triangle's corner normals (n0 + u·du + v·dv, u and v the barycentrics of vertices
 * 1 and 2, as Embree's), oriented by the geometric normal to face the camera, and replaced
 * by the geometric normal where it would still face away; albedo per triangle. Hits outside
 * [near, far] and misses are background (depth +inf, the rest 0, mask 0).
 *
 * Work-group: any 2-D shape (launched 16x8), bounds-checked. Buffers:
 *   BVH_PARAMS                       the BVH (world space), binary or 4-wide by BVH_WIDE
 *                                    (trace.h; the same traversal as rtao.cl)
 *   tri_n0, tri_ndu, tri_ndv, tri_ng float4[F]  view-space corner-normal terms and geometric
 *                                    normal, by original triangle id
 *   tri_albedo                       float4[F]  linear RGB, by original triangle id
 *   position, normal, albedo         float[H*W*3] (vstore3); depth, mask float[H*W]
 * Camera: width, height, at, t_half, shx, shy the projection (common.h's pixel_ray);
 * view→world rotation rows row0..row2 (xyz) with the camera position in w.
 *
 * Work (RaycastGBuffer.work): streamed 44 B a pixel (position, normal, albedo, depth,
 * mask written; 28 more for the second layer's position2, normal2, depth2 with `layers: 2`);
 * one primary ray (`layers: 2`: a second one, `raycast_layer2`): one tap each (its first
 * BVH node, 64 B), 80 FLOPs each (the ray's set-up 20, shading the hit 60). Traversal
 * beyond the root is not counted.
 */
#include "common.h"
#include "trace.h"

/* The unit shading normal at barycentrics (u, v) of triangle `hit`, facing the camera along
 * the view direction d: the interpolated corner normal, flipped with the geometric normal
 * to face d; the geometric normal where the interpolated one is degenerate or faces away. */
inline float3 hit_normal(__global const float4* restrict tri_n0,
                         __global const float4* restrict tri_ndu,
                         __global const float4* restrict tri_ndv,
                         __global const float4* restrict tri_ng, int hit, float u, float v,
                         float3 d)
{
    float3 s = tri_n0[hit].xyz + u * tri_ndu[hit].xyz + v * tri_ndv[hit].xyz;
    float3 g = tri_ng[hit].xyz;
    const float flip = dot(g, d) > 0.0f ? -1.0f : 1.0f;
    s *= flip;
    g *= flip;
    const float s_len = length(s);
    return (s_len > 1e-12f && dot(s, d) < 0.0f) ? s / s_len : safe_normalize(g, -d);
}

__kernel void raycast_gbuffer(BVH_PARAMS,
                              __global const float4* restrict tri_n0,
                              __global const float4* restrict tri_ndu,
                              __global const float4* restrict tri_ndv,
                              __global const float4* restrict tri_ng,
                              __global const float4* restrict tri_albedo,
                              __global float* restrict position,
                              __global float* restrict normal,
                              __global float* restrict albedo,
                              __global float* restrict depth,
                              __global float* restrict mask,
                              int width, int height, float at, float t_half, float shx,
                              float shy,
                              float4 row0, float4 row1, float4 row2, float near, float far)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    const float3 raw = pixel_ray(i, j, width, height, at, t_half, shx, shy);
    const float inv_len = rsqrt(dot(raw, raw));
    const float3 d = raw * inv_len;                        /* unit, view space */
    const float3 dw = (float3)(row0.x * d.x + row0.y * d.y + row0.z * d.z,
                               row1.x * d.x + row1.y * d.y + row1.z * d.z,
                               row2.x * d.x + row2.y * d.y + row2.z * d.z);
    const float t0 = near / inv_len;                       /* near / -d.z */
    const float3 org = (float3)(row0.w, row1.w, row2.w) + dw * t0;
    float t, u, v;
    const int slot = trace_closest(BVH_ARGS, org, dw, 0.0f, INFINITY, &t, &u, &v);
    const int hit = slot >= 0 ? trace_triangle_id(BVH_ARGS, slot) : -1;
    float3 p = (float3)(0.0f), n = (float3)(0.0f), a = (float3)(0.0f);
    float z = INFINITY, m = 0.0f;
    if (hit >= 0) {
        const float dist = t + t0;
        const float dep = dist * -d.z;
        if (dep >= near && dep <= far) {
            n = hit_normal(tri_n0, tri_ndu, tri_ndv, tri_ng, hit, u, v, d);
            p = d * dist;
            z = dep;
            a = tri_albedo[hit].xyz;
            m = 1.0f;
        }
    }
    vstore3(p, c, position);
    vstore3(n, c, normal);
    vstore3(a, c, albedo);
    depth[c] = z;
    mask[c] = m;
}

/* `raycast_layer2` (layers: 2): the second layer of a deep G-buffer (Mara et al. 2016), the
 * nearest surface at least `separation` (in depth) behind the first. Per pixel with a first
 * hit (depth1 finite), the same pixel ray from distance (depth1 + separation) / -d.z, closest
 * hit, shaded as above (corner normals oriented to the camera, geometric normal where the
 * shading one faces away); no first hit, no hit, or a hit beyond far: depth2 +inf,
 * position2 and normal2 0. Same work-group rules and buffers as `raycast_gbuffer`, plus
 * depth1 float[H*W] (the first layer's depth) read, position2 / normal2 float[H*W*3] and
 * depth2 float[H*W] written. */
__kernel void raycast_layer2(BVH_PARAMS,
                             __global const float4* restrict tri_n0,
                             __global const float4* restrict tri_ndu,
                             __global const float4* restrict tri_ndv,
                             __global const float4* restrict tri_ng,
                             __global const float* restrict depth1,
                             __global float* restrict position2,
                             __global float* restrict normal2,
                             __global float* restrict depth2,
                             int width, int height, float at, float t_half, float shx,
                              float shy,
                             float4 row0, float4 row1, float4 row2, float far,
                             float separation)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    float3 p = (float3)(0.0f), n = (float3)(0.0f);
    float z = INFINITY;
    const float d1 = depth1[c];
    if (d1 < INFINITY) {
        const float3 raw = pixel_ray(i, j, width, height, at, t_half, shx, shy);
        const float inv_len = rsqrt(dot(raw, raw));
        const float3 d = raw * inv_len;
        const float3 dw = (float3)(row0.x * d.x + row0.y * d.y + row0.z * d.z,
                                   row1.x * d.x + row1.y * d.y + row1.z * d.z,
                                   row2.x * d.x + row2.y * d.y + row2.z * d.z);
        const float t0 = (d1 + separation) / inv_len;         /* (depth1 + sep) / -d.z */
        const float3 org = (float3)(row0.w, row1.w, row2.w) + dw * t0;
        float t, u, v;
        const int slot = trace_closest(BVH_ARGS, org, dw, 0.0f, INFINITY, &t, &u, &v);
        const int hit = slot >= 0 ? trace_triangle_id(BVH_ARGS, slot) : -1;
        if (hit >= 0) {
            const float dist = t + t0;
            const float dep = dist * -d.z;
            if (dep <= far) {
                n = hit_normal(tri_n0, tri_ndu, tri_ndv, tri_ng, hit, u, v, d);
                p = d * dist;
                z = dep;
            }
        }
    }
    vstore3(p, c, position2);
    vstore3(n, c, normal2);
    depth2[c] = z;
}
