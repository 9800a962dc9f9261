/* slice_kernel.h — the skeleton every slice method (GTAO, HBAO, VBAO) runs on: the
 * work-item's pixels, their set-up, and the loop over their slices. A technique adds
 * only its estimator (gtao_estimator.h, hbao_estimator.h, vbao_estimator.h), called from
 * its kernel's slice loop. Twin: clao/reference/horizon.py (slice_pixel_setup, slice_frames).
 * Needs common.h and projection.h first.
 *
 * A kernel of this family takes SLICE_KERNEL_PARAMS first (buffers row-major, row 0 = top):
 *   position, normal float[H*W*3] (packed float3, view space), depth float[H*W]
 *   dirs     float[64*64*2]  slice 0's (cos psi, sin psi) per noise pixel (noise.h)
 *   jitter   float[64*64]    the tap offset jitter per noise pixel (noise.h)
 *   ao       float[H*W] out
 *   width, height, at = aspect tan(fov/2), t = tan(fov/2), shx, shy the principal point's
 *   shift (common.h), radius (world units),
 *   rot_c, rot_s  cos, sin of the azimuth step between slices (span / slice count),
 *   slice_count, step_count  the loop counts, read only with SLICE_RUNTIME_LOOPS = 1
 * then the technique's own. Work-group: any 2-D shape; the grid may be padded (the kernel
 * bounds-checks). No local memory.
 *
 * Pixels per work-item (SLICE_PIXELS_PER_ITEM = P, 1 or 8, the schedule's pixels_per_item:
 * 8 on CPUs, 1 on SIMT GPUs; clao/core/schedule.py): work-item (x, i) shades pixels
 * (i, Px .. Px+P-1) of row i, so the global size is (ceil(W/P), H) padded up to the
 * work-group. Everything here, in projection.h, horizon.h and the estimators is written
 * once on kernels/lanes.h's vfloat / vint (CLAO_LANES = P): float / int for P = 1, the form
 * the code had before, compiling to the same program (PoCL's IR: bench/slice_ir_check.py);
 * float8 / int8 for P = 8, eight neighbouring pixels as the lanes of one work-item. Lanes
 * past the right edge work on the edge pixel and are not stored (SLICE_STORE). Why explicit
 * lanes on CPUs (kernels/ssao.cl says more): PoCL's work-group vectoriser, which the P = 1
 * form was shaped for (CLAO_SEQ chains, forced inlining, statement macros), is declined by
 * LLVM 14's cost model for AMD's znver3 (tests/vectorise.py), leaving one pixel per SIMD
 * instruction; in lanes every tap is eight scalar loads (VLOAD, no gather) and all
 * arithmetic runs on float8 whatever the compiler's vectoriser decides. The slice and step
 * loops, the side's sign and the image's size stay scalar (uniform across the lanes); the
 * CLAO_SEQ chains become VSEQ, a no-op in lanes (they would only serialise the taps).
 *
 * Loop counts (clao/core/schedule.py picks the form): compile-time SLICES and STEPS, so the
 * loops unroll and PoCL vectorises across work-items (SLICE_RUNTIME_LOOPS = 0), or the
 * arguments slice_count and step_count, so that one program serves every count and a
 * large one does not cost a long build (SLICE_RUNTIME_LOOPS = 1); the price, in the
 * one-pixel form, is PoCL's vectoriser, which does not take a work-item loop with a loop of
 * unknown count inside (tests/test_slice_vectorise.py checks the unrolled one-pixel form); in
 * float8 lanes both loop forms are explicit SIMD.
 *
 * Work (SliceStage.work, clao/stages/slice_family.py; per pixel, whatever the pixels per
 * work-item: lanes past the edge are not counted): streamed 32 B a pixel (position,
 * normal, depth read; ao written; GTAO: 12 more for the albedo with multibounce, 12 for
 * the bent normal written with bent_normal); taps SIDES x slices x steps (GTAO and VBAO two sides a
 * slice, HBAO one a direction), each the tap pixel's depth and normal (16 B; its position
 * is rebuilt from depth, horizon.h; + 4 with DEPTH_MIP, the level's depth read beside
 * level 0's, + 4 with LAYERS 2, depth2); FLOPs 40 a pixel (SLICE_PIXEL_BEGIN's set-up), a
 * slice's (GTAO 95: the frame 25, two acos and slice arcs 50, the open arc 20; HBAO 20:
 * the direction's frame and the sine difference; VBAO 47: the frame 25, the bitmask's arc
 * 20, the open sum 2)
 * and a tap's (slice_tap 35: offset, projection, depth, the tangent-plane rebuild, d2;
 * plus the estimator's step body: GTAO 15, HBAO 13, VBAO 27) as the subclasses'
 * FLOPS_PER_PIXEL, FLOPS_PER_SLICE and FLOPS_PER_TAP state.
 */
#ifndef CLAO_SLICE_KERNEL_H
#define CLAO_SLICE_KERNEL_H

#include "noise.h"
#include "horizon.h"

#ifndef SLICE_RUNTIME_LOOPS
#define SLICE_RUNTIME_LOOPS 0
#endif
#ifndef SLICES
#define SLICES 3
#endif
#ifndef STEPS
#define STEPS 3
#endif

/* An estimator's step loop runs STEP_TRIPS(steps) times, `steps` being its argument: the
 * compile-time STEPS itself where the loops unroll. A count that is only constant after
 * inlining is not unrolled before PoCL's work-group vectoriser runs, which then gives up on
 * the kernel ("value that could not be identified as reduction is used outside the loop"). */
#if SLICE_RUNTIME_LOOPS
#define SLICE_COUNT slice_count
#define STEP_COUNT step_count
#define STEP_TRIPS(steps) (steps)
#define SLICE_UNROLL
#define STEP_UNROLL
#else
#define STEP_TRIPS(steps) STEPS
#define SLICE_COUNT SLICES
#define STEP_COUNT STEPS
#if SLICES <= 16
#define SLICE_UNROLL _Pragma("unroll")
#else
#define SLICE_UNROLL
#endif
#define STEP_UNROLL _Pragma("unroll")
#endif

#define SLICE_KERNEL_PARAMS                                                               \
    __global const float* restrict position, __global const float* restrict normal,       \
    __global const float* restrict depth, __global const float* restrict dirs,            \
    __global const float* restrict jitter, __global float* restrict ao,                   \
    int width, int height, float at, float t, float shx, float shy, float radius,         \
    float rot_c, float rot_s,                                                             \
    int slice_count, int step_count,                                                      \
    __global const float* restrict mip, __constant int* mip_info, float mip_scale,        \
    __global const float* restrict depth2, float thin_z, __global const float* restrict taps

/* The far-step and thickness options' arguments, which SLICE_KERNEL_PARAMS ends with (each
 * read only where its define is on; any buffer otherwise):
 *   mip       float[...]  a depth MIP chain, levels packed (filter.depth_mip; DEPTH_MIP 1)
 *   mip_info  int[3*DEPTH_MIP_LEVELS]  rows: each level's element offset, width, height
 *   mip_scale 2^(1/2 - mip_offset): a tap `off` pixels out reads level
 *             clamp(floor(log2(off mip_scale)), 0, DEPTH_MIP_LEVELS - 1), i.e. XeGTAO's
 *             log2(offset) - DepthMIPSamplingOffset rounded (its point MIP filter)
 *   depth2    float[H*W]  the second depth layer, +inf where none (LAYERS 2; GTAO)
 *   thin_z    1 + XeGTAO's ThinOccluderCompensation (THIN_OCCLUDER 1)
 *   taps      float[H*W*4]  (depth, normal) a texel (kernels/pack_taps.cl), which the taps
 *             read instead of depth and normal with TAP_PACKED 1 (the schedule's `taps`)
 * An estimator passes them on to slice_tap and its own tests as SLICE_TAP_ARGS, declared in
 * its signature as SLICE_TAP_PARAMS; with the defines off they are unused and the code is
 * what it was without them. */
#define SLICE_TAP_PARAMS                                                                  \
    __global const float* restrict mip, __constant int* mip_info, float mip_scale,        \
    __global const float* restrict depth2, __global const float* restrict taps
#define SLICE_TAP_ARGS mip, mip_info, mip_scale, depth2, taps

#ifndef DEPTH_MIP
#define DEPTH_MIP 0
#endif
#ifndef DEPTH_MIP_LEVELS
#define DEPTH_MIP_LEVELS 1
#endif
#ifndef LAYERS
#define LAYERS 1
#endif
#ifndef THIN_OCCLUDER
#define THIN_OCCLUDER 0
#endif

/* Pixel (i, j) as every slice method sees it (j a vint: one column per lane). The image's
 * size, the projection and the radius are the same for every lane: scalars. */
typedef struct {
    vint idx;                       /* i * width + j */
    vint fg;                        /* on geometry (depth finite and > 0): 1, or -1 a lane */
    vint ni;                        /* index into the 64x64 noise tile */
    vfloat px, py, pz;              /* view-space position P */
    vfloat nx, ny, nz;              /* unit normal (+z where degenerate) */
    vfloat vx, vy, vz;              /* unit view vector V = -P/|P| */
    vfloat e1x, e1y, e1z, e2x, e2y, e2z;  /* basis perpendicular to V (projection.h) */
    vfloat x0, y0;                  /* pixel centre, continuous pixel coordinates */
    vfloat extent;                  /* the search extent R f / (z - R), pixels */
    vfloat jit;                     /* the pixel's tap jitter */
    float radius2;                  /* radius^2 */
    vfloat nv;                      /* n.V */
    int width, height;
    float at, t, shx, shy;          /* projection (common.h) */
    float thin_z;                   /* 1 + thin-occluder compensation (THIN_OCCLUDER) */
} SlicePixel;

/* The pixel's set-up. n.V is spelt from P as -(n.P)/|P|, which PoCL's vectoriser accepts. */
CLAO_INLINE void slice_pixel_setup(SlicePixel* p, __global const float* restrict position,
                                   __global const float* restrict normal,
                                   __global const float* restrict depth,
                                   __global const float* restrict jitter, int i, vint j,
                                   int width, int height, float at, float t, float shx,
                                   float shy, float radius)
{
    p->idx = i * width + j;
    const vfloat d = VLOAD(depth, p->idx);
    p->fg = (d < INFINITY) & (d > 0.0f);
    p->px = VLOAD(position, 3 * p->idx);
    p->py = VLOAD(position, 3 * p->idx + 1);
    p->pz = VLOAD(position, 3 * p->idx + 2);
    vfloat nx = VLOAD(normal, 3 * p->idx), ny = VLOAD(normal, 3 * p->idx + 1),
           nz = VLOAD(normal, 3 * p->idx + 2);
    {   /* n = safe_normalize(n, +z) */
        const vfloat l2 = nx * nx + ny * ny + nz * nz;
        const vint ok = (l2 > CLAO_EPS) & (l2 < INFINITY);
        const vfloat s = VRSQRT(ok ? l2 : 1.0f);
        nx = ok ? nx * s : 0.0f;
        ny = ok ? ny * s : 0.0f;
        nz = ok ? nz * s : 1.0f;
    }
    p->nx = nx; p->ny = ny; p->nz = nz;
    vfloat vx, vy, vz, e1x, e1y, e1z, e2x, e2y, e2z;
    VIEW_VECTOR(p->px, p->py, p->pz, vx, vy, vz)
    VIEW_BASIS(vx, vy, vz, e1x, e1y, e1z, e2x, e2y, e2z)
    p->vx = vx; p->vy = vy; p->vz = vz;
    p->e1x = e1x; p->e1y = e1y; p->e1z = e1z;
    p->e2x = e2x; p->e2y = e2y; p->e2z = e2z;
    const float f_px = 0.5f * (float)height / t;
    p->extent = SEARCH_EXTENT_PX(radius, p->fg ? d : 1.0f, f_px, (float)(width + height));
    p->x0 = VTO_FLOAT(j) + 0.5f;
    p->y0 = (float)i + 0.5f;
    p->ni = NOISE_INDEX(i, j);
    p->jit = VLOAD(jitter, p->ni);
    p->radius2 = radius * radius;
    p->nv = -(nx * p->px + ny * p->py + nz * p->pz)
            * VRSQRT(p->px * p->px + p->py * p->py + p->pz * p->pz + 1e-30f);
    p->width = width; p->height = height;
    p->at = at; p->t = t; p->shx = shx; p->shy = shy;
}

/* A kernel's opening: this work-item's pixels (row i, columns j0 .. j0 + CLAO_LANES - 1;
 * returning where j0 is past the image's edge, the grid being padded; lanes past the edge
 * work on the edge pixel, SLICE_STORE leaves them out), their set-up as `pix`, and slice 0's
 * direction (slice_cp, slice_sp) from the noise table, which slice_frame rotates for the
 * others. Uses SLICE_KERNEL_PARAMS. */
#if CLAO_LANES == 1
#define SLICE_COLUMNS(j0) const vint slice_j = (j0);
#else
#define SLICE_COLUMNS(j0)                                                                 \
    const vint slice_jv = (j0) + VLANE_IDS;                                               \
    const vint slice_j = slice_jv < width ? slice_jv : width - 1;
#endif
#define SLICE_PIXEL_BEGIN(pix)                                                            \
    const int j0 = CLAO_LANES * (int)get_global_id(0);                                    \
    const int i = get_global_id(1);                                                       \
    if (j0 >= width || i >= height) return;                                               \
    SLICE_COLUMNS(j0)                                                                     \
    SlicePixel pix;                                                                       \
    slice_pixel_setup(&pix, position, normal, depth, jitter, i, slice_j, width, height, at, \
                      t, shx, shy, radius);                                               \
    pix.thin_z = thin_z;                                                                  \
    vfloat slice_cp = VLOAD(dirs, 2 * pix.ni), slice_sp = VLOAD(dirs, 2 * pix.ni + 1);

/* Stores a kernel's per-pixel result v (a vfloat) to out[stride * (i W + j) + c] for the
 * work-item's pixels that exist (SLICE_PIXEL_BEGIN's row i, columns from j0). */
#define SLICE_STORE(out, stride, c, v)                                                    \
    VSTORE_ROW(out, (stride) * (i * width + j0) + (c), stride, width - j0, v)

/* One slice: its direction o (view space, perpendicular to V), its screen direction u and
 * the normal projected into it (horizon.h's slice_normal). */
typedef struct {
    vfloat ox, oy, oz;
    vfloat ux, uy;
    vfloat npl, cosg, sing;
} SliceFrame;

/* Slice k's frame. (cp, sp) starts as slice 0's direction from the noise table; for k > 0
 * it is rotated by (rot_c, rot_s), chained to the loop's accumulator `acc` by CLAO_SEQ
 * (per-slice table loads, or independent rotations, let the SLP vectoriser pack slices
 * together, which stops the work-group vectoriser). */
CLAO_INLINE void slice_frame(SliceFrame* f, vfloat* cp, vfloat* sp, int k, vfloat acc,
                             float rot_c, float rot_s, const SlicePixel* p)
{
    if (k > 0) {
        const vfloat cn = VSEQ(*cp * rot_c - *sp * rot_s, acc);
        *sp = *sp * rot_c + *cp * rot_s;
        *cp = cn;
    }
    const vfloat ox = *cp * p->e1x + *sp * p->e2x, oy = *cp * p->e1y + *sp * p->e2y,
                 oz = *cp * p->e1z + *sp * p->e2z;
    f->ox = ox; f->oy = oy; f->oz = oz;
    vfloat ux, uy;
    SLICE_SCREEN_DIRECTION(ox, oy, oz, p->vx, p->vy, p->vz, ux, uy)
    f->ux = ux; f->uy = uy;
    slice_normal(p->nv, p->nx * ox + p->ny * oy + p->nz * oz, &f->npl, &f->cosg, &f->sing);
}

/* The texel (row ti, column tj) a tap `off` pixels along (ux, uy) reads: horizon_tap's
 * (the same expressions, which the compiler merges with its own). */
CLAO_INLINE void slice_tap_texel(const SlicePixel* p, vfloat ux, vfloat uy, vfloat off,
                                 vint* ti, vint* tj, vint* on)
{
    const vfloat x = p->x0 + ux * off, y = p->y0 + uy * off;
    const float fw = (float)p->width, fh = (float)p->height;
    *on = (x >= 0.0f) & (x < fw) & (y >= 0.0f) & (y < fh);
    *tj = VPIXEL_INDEX(VPIXEL_ROUND(x - 0.5f, *on));
    *ti = VPIXEL_INDEX(VPIXEL_ROUND(y - 0.5f, *on));
}

/* The tap `off` pixels from the pixel along (ux, uy) (horizon.h's horizon_tap), with the
 * pixel's own projection. With DEPTH_MIP, a tap far enough out for level l >= 1 (see
 * SLICE_KERNEL_PARAMS' mip_scale) takes XeGTAO's far-step sample instead: the depth z of
 * level l's texel (ti >> l, tj >> l) (clamped to the level) on the tap's own view ray r
 * (horizon_tap's), Q = z r, no tangent plane (a coarse texel has no one normal). Level 0 is
 * horizon_tap's tap unchanged. The level comes from the exponent bits of off mip_scale
 * (floor(log2) for values >= 1; below 1 the clamp gives 0 anyway), no builtin call; the
 * level's offset and size are read per lane from mip_info. */
CLAO_INLINE void slice_tap(HorizonTap* tap, __global const float* restrict normal,
                           __global const float* restrict depth, SLICE_TAP_PARAMS,
                           const SlicePixel* p, vfloat ux, vfloat uy, vfloat off)
{
    horizon_tap(tap, normal, depth, taps, p->width, p->height, p->at, p->t, p->shx, p->shy,
                p->x0, p->y0, ux, uy, off, p->px, p->py, p->pz);
#if DEPTH_MIP
    {
        vint ti, tj, on;
        slice_tap_texel(p, ux, uy, off, &ti, &tj, &on);
        const vfloat sl = off * mip_scale;
        const vint e0 = ((VAS_INT(sl) >> 23) & 0xff) - 127;
        const vint e1 = e0 > 0 ? e0 : 0;
        const vint lvl = e1 < DEPTH_MIP_LEVELS - 1 ? e1 : DEPTH_MIP_LEVELS - 1;
        const vint lo = VLOAD_INT(mip_info, lvl);
        const vint lw = VLOAD_INT(mip_info, DEPTH_MIP_LEVELS + lvl),
                   lh = VLOAD_INT(mip_info, 2 * DEPTH_MIP_LEVELS + lvl);
        const vint mj0 = tj >> lvl, mi0 = ti >> lvl;
        const vint mj = mj0 < lw - 1 ? mj0 : lw - 1;
        const vint mi = mi0 < lh - 1 ? mi0 : lh - 1;
        const vfloat zm = VLOAD(mip, lo + mi * lw + mj);
        const vint okm = (zm < INFINITY) & (zm > 0.0f);
        const vfloat z = okm ? zm : 1.0f;
        const vfloat x = p->x0 + ux * off, y = p->y0 + uy * off;
        const vfloat rx = (x * (2.0f / (float)p->width) - 1.0f + p->shx) * p->at;
        const vfloat ry = (1.0f - y * (2.0f / (float)p->height) + p->shy) * p->t;
        const vfloat ex = z * rx - p->px, ey = z * ry - p->py, ez = -z - p->pz;
        const vfloat e2 = ex * ex + ey * ey + ez * ez;
        const vint okf = on & okm & (e2 > 1e-30f) & (e2 < INFINITY);
        const vint far = lvl > 0;
        tap->ok = far ? okf : tap->ok;
        tap->dx = far ? (okf ? ex : 0.0f) : tap->dx;
        tap->dy = far ? (okf ? ey : 0.0f) : tap->dy;
        tap->dz = far ? (okf ? ez : 0.0f) : tap->dz;
        tap->d2 = far ? (okf ? e2 : 0.0f) : tap->d2;
    }
#endif
}

/* The squared distance a tap's weight and radius cut use: |D|^2, or with THIN_OCCLUDER
 * XeGTAO's thin-occluder heuristic, |(Dx, Dy, thin_z Dz)|^2 (thin_z = 1 + compensation):
 * a tap far in front of or behind P along the view axis falls off sooner, as a thin
 * occluder in front of P would have free space behind it ("falloffBase", XeGTAO_MainPass). */
CLAO_INLINE vfloat slice_falloff_d2(const HorizonTap* tap, const SlicePixel* p)
{
#if THIN_OCCLUDER
    const vfloat tz = tap->dz * p->thin_z;
    return tap->dx * tap->dx + tap->dy * tap->dy + tz * tz;
#else
    return tap->d2;
#endif
}

/* LAYERS 2 (a deep G-buffer, Mara et al. 2016): the horizon cosine of the tap's back point
 * B, where its view ray leaves the occluder: Q scaled along its camera ray to the second
 * layer's depth z2 at the tap's texel, B - P = D + (z2/zq - 1) Q (zq = -Q.z). Taken as a
 * direction, D zq/(z2 - zq) + Q, so z2 = +inf (nothing behind) is Q's own ray direction and
 * needs no special case; z2 at or in front of Q (rounding: the layer is at least its
 * separation behind the texel's centre depth) is a zero-thickness slab, B = Q. */
CLAO_INLINE vfloat slice_back_cos(const HorizonTap* tap,
                                  __global const float* restrict depth2,
                                  const SlicePixel* p, vfloat ux, vfloat uy, vfloat off)
{
    vint ti, tj, on;
    slice_tap_texel(p, ux, uy, off, &ti, &tj, &on);
    const vfloat z2 = VLOAD(depth2, ti * p->width + tj);
    const vfloat qx = p->px + tap->dx, qy = p->py + tap->dy, qz = p->pz + tap->dz;
    const vfloat zq = -qz;
    const vfloat gap = z2 - zq;
    const vfloat s = gap > 1e-6f * zq ? zq / gap : 1e6f;
    const vfloat bx = tap->dx * s + qx, by = tap->dy * s + qy, bz = tap->dz * s + qz;
    const vfloat b2 = bx * bx + by * by + bz * bz;
    return (bx * p->vx + by * p->vy + bz * p->vz) * VRSQRT(b2 > 1e-30f ? b2 : 1.0f);
}

#endif
