/* projection.h — view vectors, the slice basis and screen-space extents shared by the slice
 * methods (GTAO, VBAO, HBAO). Twin: clao/reference/projection.py.
 *
 * Everything is written once on kernels/lanes.h's vfloat / vint: one pixel's values (float,
 * int) with CLAO_LANES = 1, eight neighbouring pixels' (float8, int8) with CLAO_LANES = 8
 * (the slice kernels' SLICE_PIXELS_PER_ITEM, slice_kernel.h).
 * Builtin-free on x86 CPU compilers (PoCL's builtins are out-of-line calls that stop its
 * vectoriser): sqrt is clang's __builtin_sqrtf there (per lane), the OpenCL builtin
 * elsewhere (GPUs), through common.h's CLAO_SQRT / CLAO_RSQRT and lanes.h's VSQRT / VRSQRT
 * (which honour -DCLAO_NO_CPU_MATH=1). 3-vectors are passed as components and pointer
 * outputs, which inlining turns back into registers.
 *
 * Conventions (common.h): view space looks down -Z; pixel (i, j) has centre (x, y) =
 * (j + 0.5, i + 0.5) in continuous pixel coordinates, x right, y down; f_px = H / (2 t)
 * pixels per unit of view-space length at depth 1.
 */
#ifndef CLAO_PROJECTION_H
#define CLAO_PROJECTION_H

#include "common.h"          /* CLAO_SQRT, CLAO_RSQRT, CLAO_CLAMP01 */
#ifndef CLAO_LANES
/* the host passes it (SliceStage: the schedule's pixels_per_item); the fallback is the CPU
 * schedule's, as ssao.cl's */
#ifndef SLICE_PIXELS_PER_ITEM
#define SLICE_PIXELS_PER_ITEM 8
#endif
#define CLAO_LANES SLICE_PIXELS_PER_ITEM
#endif
#include "lanes.h"              /* vfloat, vint */

#define CLAO_MIN(a, b) ((a) < (b) ? (a) : (b))
#define CLAO_MAX(a, b) ((a) > (b) ? (a) : (b))
/* x, made to depend on dep: x + 0 dep is not folded under strict float rules, so copies of a
 * computation (the sides and taps of a slice) become a chain. Independent copies get packed
 * by PoCL's SLP vectoriser into 2-wide vectors, after which its work-group vectoriser (8
 * work-items at once, the big win) gives up on the kernel. Costs one FMA on GPUs. */
#define CLAO_SEQ(x, dep) ((x) + 0.0f * (dep))

/* The helpers are statement macros, not functions: PoCL's work-group vectoriser gives up on
 * a kernel whose helper functions return values ("instruction return type cannot be
 * vectorized"), however they are marked inline. Outputs are lvalues the caller declares;
 * locals are prefixed with the macro's initials. */

/* Unit view vector V = -P / |P| (from the surface point towards the camera); +z where P is
 * zero. */
#define VIEW_VECTOR(px, py, pz, vx, vy, vz) {                                             \
    const vfloat vv_l2 = (px) * (px) + (py) * (py) + (pz) * (pz);                         \
    const vint vv_ok = vv_l2 > 1e-30f;                                                    \
    const vfloat vv_s = -VRSQRT(vv_ok ? vv_l2 : 1.0f);                                    \
    vx = vv_ok ? (px) * vv_s : 0.0f;                                                      \
    vy = vv_ok ? (py) * vv_s : 0.0f;                                                      \
    vz = vv_ok ? (pz) * vv_s : 1.0f; }

/* Orthonormal basis (e1, e2) of the plane perpendicular to V: e1 = normalize(y x V) =
 * (Vz, 0, -Vx) / |.|, e2 = V x e1. On the optical axis e1 = +x, e2 = +y, so slice azimuths
 * about V match screen angles there. (Vz > 0 for every point in front of the camera.) */
#define VIEW_BASIS(vx, vy, vz, e1x, e1y, e1z, e2x, e2y, e2z) {                            \
    const vfloat vb_l2 = (vz) * (vz) + (vx) * (vx);                                       \
    const vint vb_ok = vb_l2 > 1e-30f;                                                    \
    const vfloat vb_s = VRSQRT(vb_ok ? vb_l2 : 1.0f);                                     \
    const vfloat vb_ax = vb_ok ? (vz) * vb_s : 1.0f, vb_az = vb_ok ? -(vx) * vb_s : 0.0f; \
    e1x = vb_ax; e1y = 0.0f; e1z = vb_az;                                                 \
    e2x = (vy) * vb_az;                                                                   \
    e2y = (vz) * vb_ax - (vx) * vb_az;                                                    \
    e2z = -(vy) * vb_ax; }

/* Unit screen direction (ux, uy) (pixels, y down) along which the slice plane span(V, o)
 * crosses the image: the plane's direction with no z component, dir = o - V (o.z / V.z),
 * projects to (dir.x, -dir.y). Moving P along +o moves its pixel along +u. */
#define SLICE_SCREEN_DIRECTION(ox, oy, oz, vx, vy, vz, ux, uy) {                          \
    const vfloat sd_k = (oz) / ((vz) > 1e-30f ? (vz) : 1e-30f);                           \
    const vfloat sd_dx = (ox) - (vx) * sd_k, sd_dy = (oy) - (vy) * sd_k;                  \
    const vfloat sd_l2 = sd_dx * sd_dx + sd_dy * sd_dy;                                   \
    const vint sd_ok = sd_l2 > 1e-30f;                                                    \
    const vfloat sd_s = VRSQRT(sd_ok ? sd_l2 : 1.0f);                                     \
    ux = sd_ok ? sd_dx * sd_s : 1.0f;                                                     \
    uy = sd_ok ? -sd_dy * sd_s : 0.0f; }

/* Pixel extent of the search: every point within `radius` of P, including those nearer the
 * camera, projects within radius * f_px / (depth - radius) pixels of P's pixel (on the
 * optical axis); where depth <= radius the sphere reaches the camera and the extent is
 * max_px. An expression, written without a branch (a division in one arm of a ?: stays a
 * branch, which stops PoCL's vectoriser). */
#define SEARCH_EXTENT_PX(radius, depth, f_px, max_px)                                     \
    CLAO_MIN((radius) * (f_px)                                                            \
             / CLAO_MAX((depth) - (radius), (radius) * (f_px) / (max_px)), (max_px))

#endif
