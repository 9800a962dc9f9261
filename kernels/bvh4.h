/*
 * bvh4.h - 4-wide BVH ray traversal with explicit float4 slab and triangle tests, so that
 * a CPU's SIMD lanes work inside one work-item (PoCL), the same queries as bvh.h.
 *
 * What it computes
 *   bvh4_closest_hit(): nearest triangle hit by org + t*dir with tmin < t < tmax; returns
 *     its slot (4 * block + lane, see below) or -1, writes t and the barycentrics u, v
 *     (hit = v0 + u*e1 + v*e2); on a miss *t_out = tmax (as passed) and u = v = 0.
 *   bvh4_any_hit(): 1 if any triangle is hit with tmin < t < tmax, else 0 (stops at the
 *     first hit found).
 *   bvh4_triangle(), bvh4_triangle_id(): a slot's v0, e1, e2 and original triangle id.
 *   Same conventions as bvh.h: both sides hit, tmax may be INFINITY, rays with a NaN or
 *   infinite component (or NaN tmin / tmax) hit nothing, dir need not be unit; tmin >= 0.
 *
 * Work-group assumptions: none. Per-work-item functions, no local memory, no barriers;
 *   OpenCL C 1.2. Private stack: BVH4_STACK_SIZE (64) node references (+ 64 floats for
 *   the closest hit); the builder (clao/accel/wide.py) guarantees the tree never needs
 *   more, so no push is ever dropped.
 *
 * Data layout (clao.accel.build_wide_bvh; float4 rows):
 *   nodes[8i + 0..5]  child slots' min.x, max.x, min.y, max.y, min.z, max.z (SoA over the
 *                     4 children; unused slots min = +inf, max = -inf)
 *   nodes[8i + 6]     as_int4: child references: >= 0 inner node, < 0 leaf with
 *                     ~ref = 8 * first_block + (blocks - 1)
 *   tris[12b + 0..8]  triangles of block b, SoA over 4 lanes: v0.xyz, e1.xyz, e2.xyz
 *   tris[12b + 9]     as_int4: original triangle ids (-1 padding lanes: zero triangles)
 *   Node 0 is the root.
 *
 * Tests: the slab test takes each axis's near plane by the sign of dir (no min/max per
 *   child), with a clamped inverse direction as bvh.h (|d| < 1e-20 -> +-1e-20); the far
 *   distance is widened by BVH_SLAB_SLACK relative. Triangles: Moller-Trumbore on 4 lanes
 *   at once, barycentric tests widened by BVH_TRI_EPS, det == 0 rejected. Every min, max
 *   and select is a vector ?: (no builtin calls in the loops: PoCL would leave them out
 *   of line). The closest hit visits children nearest first (a 4-element sort of the hit
 *   slots) and skips popped entries beyond the current hit; the any hit visits them in
 *   slot order (BVH4_ANY_SORT=1 sorts there too: measured slower on PoCL for AO rays).
 *
 * Compile without -cl-fast-relaxed-math / -cl-finite-math-only (IEEE inf / NaN needed).
 */
#ifndef CLAO_BVH4_H
#define CLAO_BVH4_H

#ifndef BVH4_STACK_SIZE
#define BVH4_STACK_SIZE 64
#endif
#ifndef BVH_TRI_EPS
#define BVH_TRI_EPS 1e-6f
#endif
#ifndef BVH_DIR_EPS
#define BVH_DIR_EPS 1e-20f
#endif
#ifndef BVH4_ANY_SORT
#define BVH4_ANY_SORT 0     /* any hit: 1 = nearest child first; 0 = slot order (faster on
                               PoCL for AO rays: no branchy sort, the stop comes anyway) */
#endif
#ifndef BVH_SLAB_SLACK
#define BVH_SLAB_SLACK 4e-7f
#endif

typedef struct {
    float4 ox, oy, oz;          /* org * inv, per axis, broadcast */
    float4 ix, iy, iz;          /* inverse direction, broadcast */
    int nx, ny, nz;             /* row of each axis's near plane (0/1 + 2 axis) */
} bvh4_ray;

inline float4 bvh4_min(float4 a, float4 b) { return a < b ? a : b; }
inline float4 bvh4_max(float4 a, float4 b) { return a > b ? a : b; }

inline int bvh4_ray_ok(float3 org, float3 dir, float tmin, float tmax)
{
    /* x - x == 0 only for finite x (inf - inf and NaN give NaN) */
    const float3 o = org - org, d = dir - dir;
    return o.x == 0.0f && o.y == 0.0f && o.z == 0.0f && d.x == 0.0f && d.y == 0.0f &&
           d.z == 0.0f && tmin == tmin && tmax == tmax;
}

inline float bvh4_inv1(float d)
{
    const float a = d < 0.0f ? -d : d;
    return 1.0f / (a < BVH_DIR_EPS ? (d < 0.0f ? -BVH_DIR_EPS : BVH_DIR_EPS) : d);
}

inline bvh4_ray bvh4_setup(float3 org, float3 dir)
{
    bvh4_ray r;
    const float ix = bvh4_inv1(dir.x), iy = bvh4_inv1(dir.y), iz = bvh4_inv1(dir.z);
    r.ix = (float4)(ix); r.iy = (float4)(iy); r.iz = (float4)(iz);
    r.ox = (float4)(org.x * ix); r.oy = (float4)(org.y * iy); r.oz = (float4)(org.z * iz);
    r.nx = ix < 0.0f ? 1 : 0;
    r.ny = iy < 0.0f ? 3 : 2;
    r.nz = iz < 0.0f ? 5 : 4;
    return r;
}

/* Entry distances of the 4 children (+inf where missed within [tmin, tmax]). */
inline float4 bvh4_slabs(__global const float4* restrict node, const bvh4_ray* r,
                         float4 tmin, float4 tmax)
{
    const float4 nx = node[r->nx] * r->ix - r->ox, fx = node[r->nx ^ 1] * r->ix - r->ox;
    const float4 ny = node[r->ny] * r->iy - r->oy, fy = node[r->ny ^ 1] * r->iy - r->oy;
    const float4 nz = node[r->nz] * r->iz - r->oz, fz = node[r->nz ^ 1] * r->iz - r->oz;
    const float4 tn = bvh4_max(bvh4_max(nx, ny), bvh4_max(nz, tmin));
    float4 tf = bvh4_min(bvh4_min(fx, fy), fz) * (1.0f + BVH_SLAB_SLACK);
    tf = bvh4_min(tf, tmax);
    return tn <= tf ? tn : (float4)(INFINITY);
}

/* Moller-Trumbore on the 4 lanes of a block: t where hit with tmin < t < tmax, else +inf;
   writes u, v. */
inline float4 bvh4_tris(__global const float4* restrict b, float3 org, float3 dir,
                        float4 tmin, float4 tmax, float4* u_out, float4* v_out)
{
    const float4 e1x = b[3], e1y = b[4], e1z = b[5];
    const float4 e2x = b[6], e2y = b[7], e2z = b[8];
    const float4 px = dir.y * e2z - dir.z * e2y;
    const float4 py = dir.z * e2x - dir.x * e2z;
    const float4 pz = dir.x * e2y - dir.y * e2x;
    const float4 det = e1x * px + e1y * py + e1z * pz;
    const float4 inv = (float4)(1.0f) / det;
    const float4 sx = org.x - b[0], sy = org.y - b[1], sz = org.z - b[2];
    const float4 u = (sx * px + sy * py + sz * pz) * inv;
    const float4 qx = sy * e1z - sz * e1y;
    const float4 qy = sz * e1x - sx * e1z;
    const float4 qz = sx * e1y - sy * e1x;
    const float4 v = (dir.x * qx + dir.y * qy + dir.z * qz) * inv;
    const float4 t = (e2x * qx + e2y * qy + e2z * qz) * inv;
    const int4 ok = (det != 0.0f) & (u >= -BVH_TRI_EPS) & (v >= -BVH_TRI_EPS) &
                    (u + v <= 1.0f + BVH_TRI_EPS) & (t > tmin) & (t < tmax);
    *u_out = u;
    *v_out = v;
    return ok ? t : (float4)(INFINITY);
}

/* Sort the 4 (distance, reference) pairs by distance, descending (misses = +inf first):
   a 5-comparator network on scalars. */
#define BVH4_CSWAP(da, ca, db, cb) do { if (da < db) { float td = da; da = db; db = td; \
    int tc = ca; ca = cb; cb = tc; } } while (0)

inline void bvh4_sort_desc(float4 d, int4 c, float* ds, int* cs)
{
    float d0 = d.x, d1 = d.y, d2 = d.z, d3 = d.w;
    int c0 = c.x, c1 = c.y, c2 = c.z, c3 = c.w;
    BVH4_CSWAP(d0, c0, d1, c1);
    BVH4_CSWAP(d2, c2, d3, c3);
    BVH4_CSWAP(d0, c0, d2, c2);
    BVH4_CSWAP(d1, c1, d3, c3);
    BVH4_CSWAP(d1, c1, d2, c2);
    ds[0] = d0; ds[1] = d1; ds[2] = d2; ds[3] = d3;
    cs[0] = c0; cs[1] = c1; cs[2] = c2; cs[3] = c3;
}

int bvh4_any_hit(__global const float4* restrict nodes, __global const float4* restrict tris,
                 float3 org, float3 dir, float tmin, float tmax)
{
    if (!bvh4_ray_ok(org, dir, tmin, tmax) || !(tmin <= tmax))
        return 0;
    const bvh4_ray r = bvh4_setup(org, dir);
    const float4 tmin4 = (float4)(tmin), tmax4 = (float4)(tmax);
    int stack[BVH4_STACK_SIZE];
    int sp = 0;
    int ref = 0;
    for (;;) {
        if (ref >= 0) {
            __global const float4* node = nodes + 8 * ref;
            const float4 d = bvh4_slabs(node, &r, tmin4, tmax4);
#if BVH4_ANY_SORT
            float ds[4];
            int cs[4];
            bvh4_sort_desc(d, as_int4(node[6]), ds, cs);
            /* push the hit children, farthest first, so the nearest is popped next */
            for (int k = 0; k < 4; ++k)
                if (ds[k] < INFINITY)
                    stack[sp++] = cs[k];
#else
            const int4 c = as_int4(node[6]);
            if (d.w < INFINITY) stack[sp++] = c.w;
            if (d.z < INFINITY) stack[sp++] = c.z;
            if (d.y < INFINITY) stack[sp++] = c.y;
            if (d.x < INFINITY) stack[sp++] = c.x;
#endif
        } else {
            const int enc = ~ref;
            __global const float4* b = tris + 12 * (enc >> 3);
            for (int blk = 0; blk <= (enc & 7); ++blk, b += 12) {
                float4 u, v;
                const float4 t = bvh4_tris(b, org, dir, tmin4, tmax4, &u, &v);
                if (t.x < INFINITY || t.y < INFINITY || t.z < INFINITY || t.w < INFINITY)
                    return 1;
            }
        }
        if (sp == 0)
            break;
        ref = stack[--sp];
    }
    return 0;
}

int bvh4_closest_hit(__global const float4* restrict nodes,
                     __global const float4* restrict tris,
                     float3 org, float3 dir, float tmin, float tmax,
                     float* t_out, float* u_out, float* v_out)
{
    *t_out = tmax;
    *u_out = 0.0f;
    *v_out = 0.0f;
    if (!bvh4_ray_ok(org, dir, tmin, tmax) || !(tmin <= tmax))
        return -1;
    const bvh4_ray r = bvh4_setup(org, dir);
    const float4 tmin4 = (float4)(tmin);
    int stack[BVH4_STACK_SIZE];
    float stack_t[BVH4_STACK_SIZE];
    int sp = 0;
    int ref = 0;
    int hit = -1;
    float best_u = 0.0f, best_v = 0.0f;
    for (;;) {
        if (ref >= 0) {
            __global const float4* node = nodes + 8 * ref;
            const float4 d = bvh4_slabs(node, &r, tmin4, (float4)(tmax));
            float ds[4];
            int cs[4];
            bvh4_sort_desc(d, as_int4(node[6]), ds, cs);
            for (int k = 0; k < 4; ++k)
                if (ds[k] < INFINITY) {
                    stack[sp] = cs[k];
                    stack_t[sp] = ds[k];
                    ++sp;
                }
        } else {
            const int enc = ~ref;
            const int b0 = enc >> 3;
            for (int blk = b0; blk <= b0 + (enc & 7); ++blk) {
                float4 u, v;
                const float4 t = bvh4_tris(tris + 12 * blk, org, dir, tmin4, (float4)(tmax),
                                           &u, &v);
                if (t.x < tmax) { tmax = t.x; hit = 4 * blk;     best_u = u.x; best_v = v.x; }
                if (t.y < tmax) { tmax = t.y; hit = 4 * blk + 1; best_u = u.y; best_v = v.y; }
                if (t.z < tmax) { tmax = t.z; hit = 4 * blk + 2; best_u = u.z; best_v = v.z; }
                if (t.w < tmax) { tmax = t.w; hit = 4 * blk + 3; best_u = u.w; best_v = v.w; }
            }
        }
        /* pop the next entry still in front of the closest hit */
        int found = 0;
        while (sp > 0) {
            --sp;
            if (stack_t[sp] <= tmax) { ref = stack[sp]; found = 1; break; }
        }
        if (!found)
            break;
    }
    if (hit >= 0) {
        *t_out = tmax;
        *u_out = best_u;
        *v_out = best_v;
    }
    return hit;
}

/* Slot s's triangle (v0, e1, e2). */
inline void bvh4_triangle(__global const float4* restrict nodes,
                          __global const float4* restrict tris, int s,
                          float3* v0, float3* e1, float3* e2)
{
    __global const float* b = (__global const float*)(tris + 12 * (s >> 2)) + (s & 3);
    *v0 = (float3)(b[0], b[4], b[8]);
    *e1 = (float3)(b[12], b[16], b[20]);
    *e2 = (float3)(b[24], b[28], b[32]);
}

inline int bvh4_triangle_id(__global const float4* restrict nodes,
                            __global const float4* restrict tris, int s)
{
    return ((__global const int*)(tris + 12 * (s >> 2) + 9))[s & 3];
}

#endif /* CLAO_BVH4_H */
