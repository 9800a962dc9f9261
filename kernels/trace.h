/*
 * trace.h - one ray-query interface over the two BVH layouts, chosen at compile time by
 * BVH_WIDE (0: binary, bvh.h; 1: 4-wide, bvh4.h). The host (clao.accel.upload) picks the
 * layout per device and passes the matching buffers.
 *
 *   BVH_PARAMS        the kernel parameters holding the BVH (2 or 5 __global buffers)
 *   BVH_ARGS          the same names, to pass on
 *   trace_closest(BVH_ARGS, org, dir, tmin, tmax, &t, &u, &v) -> slot or -1
 *   trace_any(BVH_ARGS, org, dir, tmin, tmax)                -> 0 / 1
 *   trace_triangle(BVH_ARGS, slot, &v0, &e1, &e2)            a hit triangle's geometry
 *   trace_triangle_id(BVH_ARGS, slot)                        its original triangle id
 * A slot is layout-specific (leaf order, or 4 * block + lane); only these functions read
 * it. Semantics of each query: bvh.h and bvh4.h (identical). No work-group assumptions.
 */
#ifndef CLAO_TRACE_H
#define CLAO_TRACE_H

#ifndef BVH_WIDE
#define BVH_WIDE 0
#endif

#if BVH_WIDE
#include "bvh4.h"
#define BVH_PARAMS __global const float4* restrict bvh_nodes, \
                   __global const float4* restrict bvh_tris
#define BVH_ARGS bvh_nodes, bvh_tris
#define trace_closest bvh4_closest_hit
#define trace_any bvh4_any_hit
#define trace_triangle bvh4_triangle
#define trace_triangle_id bvh4_triangle_id
#else
#include "bvh.h"
#define BVH_PARAMS __global const float4* restrict nodes_min, \
                   __global const float4* restrict nodes_max, \
                   __global const float4* restrict tri_v0, \
                   __global const float4* restrict tri_e1, \
                   __global const float4* restrict tri_e2
#define BVH_ARGS nodes_min, nodes_max, tri_v0, tri_e1, tri_e2
#define trace_closest bvh_closest_hit
#define trace_any bvh_any_hit
#define trace_triangle bvh_triangle
#define trace_triangle_id bvh_triangle_id
#endif

#endif /* CLAO_TRACE_H */
