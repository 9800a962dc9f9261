/*
 * bvh.h - BVH ray traversal for the clao ambient-occlusion kernels.
 *
 * What it computes
 *   bvh_closest_hit(): nearest triangle hit by the ray org + t*dir with
 *     tmin < t < tmax; returns the leaf-order triangle index (or -1) and
 *     writes t and the barycentrics u, v (hit = v0 + u*e1 + v*e2); on a
 *     miss *t_out = tmax (as passed) and u = v = 0.
 *   bvh_any_hit(): 1 if any triangle is hit with tmin < t < tmax, else 0;
 *     stops at the first hit found (shadow / ambient-occlusion rays).
 *   bvh_triangle(), bvh_triangle_id(): a leaf-order triangle's v0, e1, e2 and id.
 *   Kernels normally include trace.h, which picks this binary layout or the 4-wide
 *   one of bvh4.h.
 *   Both sides of a triangle are hit (no culling).  tmax may be INFINITY.
 *   A ray with a NaN or infinite component in org or dir, or a NaN tmin or
 *   tmax, hits nothing.  dir need not be normalised (t is in units of dir).
 *
 * Work-group assumptions: none.  Plain per-work-item functions, no local
 *   memory, no barriers, no atomics; OpenCL C 1.2 only.  Each call keeps a
 *   private stack of BVH_STACK_SIZE (64) node indices and entry distances.
 *
 * Data layout (built by clao.accel.build_bvh, see clao/accel/bvh.py):
 *   nodes_min[i].xyz  node bounds minimum
 *   nodes_min[i].w    as_int(): inner node: index of the left child (the right
 *                     child is left + 1); leaf: first triangle (leaf order)
 *   nodes_max[i].xyz  node bounds maximum
 *   nodes_max[i].w    as_int(): leaf: triangle count (>= 1); inner node: 0
 *   node 0 is the root.  Tree depth <= 64 levels (guaranteed by the builder),
 *   so the stack cannot overflow; an overflowing push would be dropped
 *   (missed geometry, never a crash or an endless loop).
 *   tri_v0[j].xyz, tri_e1[j].xyz, tri_e2[j].xyz: triangle j in leaf order,
 *   v0, e1 = v1 - v0, e2 = v2 - v0.  as_int(tri_v0[j].w) = original
 *   triangle id; .w of e1/e2 unused (0).  The host's BVH.tri_index maps leaf order to the
 *   original triangle ids too.
 *
 * Ray/triangle test: Moller-Trumbore in float32, with the barycentric tests
 *   widened by BVH_TRI_EPS (1e-6 of the edge parametrisation) so that rays
 *   through a shared edge or vertex are not lost between two triangles
 *   (watertight enough for AO; a ray can then report either neighbour).
 *   det == 0 (ray parallel to the plane, zero-area triangle) is a miss; all
 *   tests are written so that NaN intermediates reject.
 * Ray/box test: slab test with a precomputed inverse direction; direction
 *   components with |d| < 1e-20 are replaced by +-1e-20 (sign kept) so no
 *   0 * inf = NaN appears; the far distance is widened by 4e-7 relative
 *   (about 2 gamma(3) of PBRT's robust slab test) to absorb rounding.
 *   The builder pads triangle bounds by ~1e-6 of their magnitude.
 * Traversal: both children's boxes are tested at their parent; the nearer
 *   child is visited first (closest and any hit), the other pushed.  Closest
 *   hit skips popped nodes whose entry distance is beyond the closest hit.
 *
 * Compile without -cl-fast-relaxed-math / -cl-finite-math-only: the NaN and
 *   INFINITY handling above relies on IEEE semantics.
 * Override before including: BVH_STACK_SIZE (keep >= 64 for clao's trees),
 *   BVH_TRI_EPS.
 */
#ifndef CLAO_BVH_H
#define CLAO_BVH_H

#ifndef BVH_STACK_SIZE
#define BVH_STACK_SIZE 64
#endif

#ifndef BVH_TRI_EPS
#define BVH_TRI_EPS 1e-6f
#endif

#define BVH_DIR_EPS 1e-20f
#define BVH_SLAB_SLACK 4e-7f

/* 1 if the ray is usable (finite org/dir, non-NaN tmin/tmax). */
int bvh_ray_ok(float3 org, float3 dir, float tmin, float tmax)
{
    return all(isfinite(org)) && all(isfinite(dir)) && !isnan(tmin) && !isnan(tmax);
}

/* Inverse direction without infinities. */
float3 bvh_safe_inv_dir(float3 dir)
{
    float3 d = select(dir, copysign((float3)(BVH_DIR_EPS), dir), fabs(dir) < (float3)(BVH_DIR_EPS));
    return (float3)(1.0f) / d;
}

/* Slab test: entry distance if the box is hit within [tmin, tmax],
   else INFINITY. */
float bvh_box_enter(float4 bmin, float4 bmax, float3 org, float3 inv,
                    float tmin, float tmax)
{
    float3 t0 = (bmin.xyz - org) * inv;
    float3 t1 = (bmax.xyz - org) * inv;
    float3 tn = fmin(t0, t1);
    float3 tf = fmax(t0, t1);
    float tnear = fmax(fmax(tn.x, tn.y), fmax(tn.z, tmin));
    float tfar = fmin(fmin(tf.x, tf.y), tf.z);
    tfar += fabs(tfar) * BVH_SLAB_SLACK;      /* -inf -> NaN -> miss */
    return (tnear <= tfar && tnear <= tmax) ? tnear : INFINITY;
}

/* Moller-Trumbore; 1 on a hit with tmin < t < tmax (writes t, u, v). */
int bvh_tri_hit(float3 org, float3 dir, float3 v0, float3 e1, float3 e2,
                float tmin, float tmax, float* t, float* u, float* v)
{
    float3 p = cross(dir, e2);
    float det = dot(e1, p);
    if (det == 0.0f)
        return 0;
    float inv_det = 1.0f / det;
    float3 s = org - v0;
    float uu = dot(s, p) * inv_det;
    if (!(uu >= -BVH_TRI_EPS && uu <= 1.0f + BVH_TRI_EPS))
        return 0;
    float3 q = cross(s, e1);
    float vv = dot(dir, q) * inv_det;
    if (!(vv >= -BVH_TRI_EPS && uu + vv <= 1.0f + BVH_TRI_EPS))
        return 0;
    float tt = dot(e2, q) * inv_det;
    if (!(tt > tmin && tt < tmax))
        return 0;
    *t = tt;
    *u = uu;
    *v = vv;
    return 1;
}

int bvh_closest_hit(__global const float4* nodes_min, __global const float4* nodes_max,
                    __global const float4* tri_v0, __global const float4* tri_e1,
                    __global const float4* tri_e2,
                    float3 org, float3 dir, float tmin, float tmax,
                    float* t_out, float* u_out, float* v_out)
{
    int hit = -1;
    float best_u = 0.0f, best_v = 0.0f;
    *t_out = tmax;
    *u_out = 0.0f;
    *v_out = 0.0f;
    if (!bvh_ray_ok(org, dir, tmin, tmax))
        return -1;
    float3 inv = bvh_safe_inv_dir(dir);
    if (!(bvh_box_enter(nodes_min[0], nodes_max[0], org, inv, tmin, tmax) < INFINITY))
        return -1;

    int stack_node[BVH_STACK_SIZE];
    float stack_t[BVH_STACK_SIZE];
    int sp = 0;
    int first = as_int(nodes_min[0].w);
    int count = as_int(nodes_max[0].w);
    for (;;) {
        if (count > 0) {
            for (int j = first; j < first + count; ++j) {
                float t, u, v;
                if (bvh_tri_hit(org, dir, tri_v0[j].xyz, tri_e1[j].xyz, tri_e2[j].xyz,
                                tmin, tmax, &t, &u, &v)) {
                    tmax = t;
                    hit = j;
                    best_u = u;
                    best_v = v;
                }
            }
        } else {
            /* test both children; descend into the nearer, push the farther */
            int l = first, r = first + 1;
            float4 lmin = nodes_min[l], lmax = nodes_max[l];
            float4 rmin = nodes_min[r], rmax = nodes_max[r];
            float dl = bvh_box_enter(lmin, lmax, org, inv, tmin, tmax);
            float dr = bvh_box_enter(rmin, rmax, org, inv, tmin, tmax);
            if (dl < INFINITY || dr < INFINITY) {
                int go_left = dl <= dr;
                if (dl < INFINITY && dr < INFINITY && sp < BVH_STACK_SIZE) {
                    stack_node[sp] = go_left ? r : l;
                    stack_t[sp] = go_left ? dr : dl;
                    ++sp;
                }
                first = as_int(go_left ? lmin.w : rmin.w);
                count = as_int(go_left ? lmax.w : rmax.w);
                continue;
            }
        }
        /* pop the next node still in front of the closest hit */
        int next = -1;
        while (next < 0 && sp > 0) {
            --sp;
            if (stack_t[sp] <= tmax)
                next = stack_node[sp];
        }
        if (next < 0)
            break;
        first = as_int(nodes_min[next].w);
        count = as_int(nodes_max[next].w);
    }
    if (hit >= 0) {
        *t_out = tmax;
        *u_out = best_u;
        *v_out = best_v;
    }
    return hit;
}

int bvh_any_hit(__global const float4* nodes_min, __global const float4* nodes_max,
                __global const float4* tri_v0, __global const float4* tri_e1,
                __global const float4* tri_e2,
                float3 org, float3 dir, float tmin, float tmax)
{
    if (!bvh_ray_ok(org, dir, tmin, tmax))
        return 0;
    float3 inv = bvh_safe_inv_dir(dir);
    if (!(bvh_box_enter(nodes_min[0], nodes_max[0], org, inv, tmin, tmax) < INFINITY))
        return 0;

    int stack_node[BVH_STACK_SIZE];
    int sp = 0;
    int first = as_int(nodes_min[0].w);
    int count = as_int(nodes_max[0].w);
    for (;;) {
        if (count > 0) {
            for (int j = first; j < first + count; ++j) {
                float t, u, v;
                if (bvh_tri_hit(org, dir, tri_v0[j].xyz, tri_e1[j].xyz, tri_e2[j].xyz,
                                tmin, tmax, &t, &u, &v))
                    return 1;
            }
        } else {
            int l = first, r = first + 1;
            float4 lmin = nodes_min[l], lmax = nodes_max[l];
            float4 rmin = nodes_min[r], rmax = nodes_max[r];
            float dl = bvh_box_enter(lmin, lmax, org, inv, tmin, tmax);
            float dr = bvh_box_enter(rmin, rmax, org, inv, tmin, tmax);
            if (dl < INFINITY || dr < INFINITY) {
                int go_left = dl <= dr;          /* nearer first: finds occluders sooner */
                if (dl < INFINITY && dr < INFINITY && sp < BVH_STACK_SIZE)
                    stack_node[sp++] = go_left ? r : l;
                first = as_int(go_left ? lmin.w : rmin.w);
                count = as_int(go_left ? lmax.w : rmax.w);
                continue;
            }
        }
        if (sp == 0)
            break;
        int next = stack_node[--sp];
        first = as_int(nodes_min[next].w);
        count = as_int(nodes_max[next].w);
    }
    return 0;
}

/* Leaf-order triangle j's v0, e1, e2 and original triangle id. */
inline void bvh_triangle(__global const float4* nodes_min, __global const float4* nodes_max,
                         __global const float4* tri_v0, __global const float4* tri_e1,
                         __global const float4* tri_e2, int j,
                         float3* v0, float3* e1, float3* e2)
{
    *v0 = tri_v0[j].xyz;
    *e1 = tri_e1[j].xyz;
    *e2 = tri_e2[j].xyz;
}

inline int bvh_triangle_id(__global const float4* nodes_min, __global const float4* nodes_max,
                           __global const float4* tri_v0, __global const float4* tri_e1,
                           __global const float4* tri_e2, int j)
{
    return as_int(tri_v0[j].w);
}

#endif /* CLAO_BVH_H */
