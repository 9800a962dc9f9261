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
 * DEPTH_TEST_PLANE = 1 (param `depth_test: plane`, clao's addition to the seed) replaces the
 * tap's depth by the depth, along S's own view ray, of the tap pixel's tangent plane
 * (its position Q and normal m): d_scene = (m.Q) / (m.r) with r = S / -S.z, where the plane
 * faces the ray (m.r < 0) and d_scene > 0; else the tap's depth. On planar surfaces this is
 * exact, so a surface no longer occludes itself where its depth changes fast across a
 * pixel (grazing angles, low resolution) — the seed's nearest-pixel test does.
 *
 * DEPTH_TEST_GRADIENT = 1 (param `depth_test: gradient`, the default) moves the tap pixel's
 * centre depth, in the occlusion test, to S's sub-pixel position (x, y) along P's own
 * tangent plane, where 1/depth is affine in the pixel coordinates:
 * d_scene = d_tap / den, den = 1 + d_tap g . (x - x_c, y - y_c), with
 * g = (n_x / xs, -n_y / ys) / (n.P) and (x_c, y_c) the tap pixel's centre (den = 1 where it
 * leaves [1/2, 2] or n.P ~ 0); occluded = d_tap <= den (-S.z - bias), no division. The
 * range weight keeps d_tap. The seed's test compares S with the centre depth of whatever
 * pixel it falls in, which on a plane differs from the plane's depth along S's ray by up
 * to half a pixel's depth step, ~d^2 / (f h) on a floor seen from height h: past the depth
 * where that exceeds `bias` (3.5 at h = 1, fov 60, 180 rows, bias 0.025) the floor
 * occludes itself, a band darkening towards the horizon (row means down to 0.77). The
 * moved depth is exact where the tap is on P's plane, costs no load (the plane test reads
 * the tap's position and normal) and moves other surfaces' taps by at most half a pixel's
 * depth step of P's plane.
 *
 * Compile-time defines: SAMPLES (>= 1), NOISE_SIZE (>= 1), DEPTH_TEST_PLANE (0 or 1),
 * DEPTH_TEST_GRADIENT (0 or 1; not with DEPTH_TEST_PLANE),
 * SSAO_PIXELS_PER_ITEM (1 or 8, chosen per device by the host: clao/lanes.py); from
 * clao/constants.py: CLAO_EPS, SSAO_GS_EPS.
 *
 * Work-items: each one shades SSAO_PIXELS_PER_ITEM = P neighbouring pixels of one row,
 * (i, Px .. Px+P-1) for global id (x, i), written once on kernels/lanes.h's vfloat / vint
 * (float8 / int8 for P = 8, float / int for P = 1); lanes past the right edge work on the
 * edge pixel and are not stored. The global size is (ceil(W/P), H) padded up to the
 * work-group (launched as 16x8), and every work-item bounds-checks. No local memory.
 *
 * P = 8 (CPUs: devices with SIMD lanes per work-item). Why explicit SIMD, and why this
 * way: the depth tap is a random access. Vectorising one pixel per work-item across a
 * work-group (PoCL's work-group vectoriser) turns every tap into a gather instruction, and
 * x86 gathers are fast on some cores and an order of magnitude slower on others
 * (Skylake-SP with the Gather Data Sampling microcode, for one); the old kernel was no
 * faster than a naive one there. Here the taps are eight scalar loads each, which cost the
 * same on every CPU, and all arithmetic runs on float8 across the 8 pixels, so nothing
 * depends on the compiler's choice of vectorisation. The sample table is read as uniform
 * scalars. No OpenCL builtin is called on x86 CPU compilers (common.h, lanes.h).
 *
 * P = 1 (GPUs: a work-item is one SIMT lane). A float8 would run as eight serial lanes of
 * one thread: 8x fewer threads to hide the taps' latency, 8x the registers, and
 * neighbouring threads' loads 96 bytes apart. With one pixel each, a warp's loads are
 * contiguous, the sample table sits in __constant memory (uniform: broadcast), and a
 * background pixel returns before the sample loop.
 *
 * Buffers (row-major, row 0 = top of the image):
 *   position  float[H*W*3]  view-space position, packed float3 (x y z)
 *   normal    float[H*W*3]  view-space unit normal facing the camera, packed float3
 *   depth     float[H*W]    -z of position; +inf at background
 *   samples   float[SAMPLES*3]        tangent-space kernel points, packed float3 (constant)
 *   noise     float[NOISE_SIZE^2*3]   rotation vectors (z = 0), row-major [i % NS][j % NS]
 *   ao        float[H*W]    output accessibility in [0, 1]
 * Scalars: width, height; at = aspect * tan(fov_y/2), t = tan(fov_y/2), shx, shy the
 *          principal point's shift (common.h's projection);
 *          radius (world units, > 0), bias (world units, >= 0).
 *
 * Work (SSAO.work, clao/core/work.py; a multiply-add counts 2 FLOPs, a compare, select,
 * min/max, reciprocal or division 1):
 *   streamed  32 B a pixel: position 12, normal 12, depth 4 read; ao 4 written
 *   taps      SAMPLES a pixel: the sample's depth, 4 B (DEPTH_TEST_PLANE: plus the tap
 *             pixel's position and normal, 28 B)
 *   FLOPs     43 a tap: the tap's homogeneous pixel coordinates (X', Y', W) (9
 *             multiply-adds, 18), the reciprocal and x, y (3), the on-screen test (5), the
 *             rounded pixel (two selects and adds, 4), occ (3), |d - ds| (2), radius / dd
 *             (1), clamp and smoothstep (5), the masked sum (2) (+28 with DEPTH_TEST_PLANE:
 *             S.x, S.y (12), m.r, m.Q, the division and plane tests (16); +13 with
 *             DEPTH_TEST_GRADIENT: the two offsets (4), g's dot (3), den (2), its range tests
 *             and select (3), the product (1)); 90 a pixel: the normal's normalisation (10),
 *             the Gram-Schmidt and Frisvad frames and their select (38), the radius fold
 *             (9), the four homogeneous coefficient triples (24), the noise index and the
 *             final clamp (9) (+14 with DEPTH_TEST_GRADIENT: n.P, its test, reciprocal and
 *             g). With CLAO_DEVICE_GPU the reciprocals are native_recip (common.h).
 */
#include "common.h"

#ifndef SAMPLES
#define SAMPLES 32
#endif
#ifndef NOISE_SIZE
#define NOISE_SIZE 4
#endif
#ifndef DEPTH_TEST_PLANE
#define DEPTH_TEST_PLANE 0
#endif
#ifndef DEPTH_TEST_GRADIENT
#define DEPTH_TEST_GRADIENT 0
#endif
#ifndef SSAO_GS_EPS
#define SSAO_GS_EPS 1e-6f
#endif
#ifndef SSAO_PIXELS_PER_ITEM
#define SSAO_PIXELS_PER_ITEM 8
#endif
#if SSAO_PIXELS_PER_ITEM != 8 && SSAO_PIXELS_PER_ITEM != 1
#error "ssao.cl shades SSAO_PIXELS_PER_ITEM = 1 or 8 pixels per work-item"
#endif
#define CLAO_LANES SSAO_PIXELS_PER_ITEM
#include "lanes.h"

__kernel void ssao(__global const float* restrict position,
                   __global const float* restrict normal,
                   __global const float* restrict depth,
                   __constant float* samples,
                   __global const float* restrict noise,
                   __global float* restrict ao,
                   int width, int height, float at, float t, float shx, float shy,
                   float radius, float bias)
{
    const int j0 = SSAO_PIXELS_PER_ITEM * (int)get_global_id(0);
    const int i = get_global_id(1);
    if (j0 >= width || i >= height) return;
    const vint jv = j0 + VLANE_IDS;
    const vint jc = jv < width ? jv : width - 1;
    const vint idx = i * width + jc;                    /* lanes past the edge: edge pixel */
    const vint i3 = 3 * idx, i3y = i3 + 1, i3z = i3 + 2;

    const vfloat d = VLOAD(depth, idx);
    const vint fg = CLAO_FOREGROUND(d);
#if SSAO_PIXELS_PER_ITEM == 1
    if (!fg) { ao[idx] = 1.0f; return; }                /* background: skip the samples */
#endif
    const vfloat px = VLOAD(position, i3), py = VLOAD(position, i3y), pz = VLOAD(position, i3z);
    vfloat nx, ny, nz;
    CLAO_SAFE_NORMALIZE3_T(vfloat, vint, VRSQRT, VLOAD(normal, i3), VLOAD(normal, i3y),
                           VLOAD(normal, i3z), 0.0f, 0.0f, 1.0f, nx, ny, nz);
    const vint ni = ((i % NOISE_SIZE) * NOISE_SIZE + (jc % NOISE_SIZE)) * 3;
    const vfloat rx = VLOAD(noise, ni), ry = VLOAD(noise, ni + 1), rz = VLOAD(noise, ni + 2);

    /* Frame: Gram-Schmidt T = normalize(r - n(r.n)), B = n x T where it is well defined,
     * else the Frisvad/Duff basis of n; both computed and selected. */
    const vfloat rn = rx * nx + ry * ny + rz * nz;
    const vfloat gx = rx - nx * rn, gy = ry - ny * rn, gz = rz - nz * rn;
    const vfloat g2 = gx * gx + gy * gy + gz * gz;
    const vint gs = (g2 > SSAO_GS_EPS * (rx * rx + ry * ry + rz * rz)) & (g2 > CLAO_EPS);
    vfloat tx, ty, tz, bx, by, bz;
    {
        const vfloat gi = VRSQRT(gs ? g2 : 1.0f);
        const vfloat ax = gx * gi, ay = gy * gi, az = gz * gi;
        vfloat fx, fy, fz, ex, ey, ez;
        CLAO_ONB_FRISVAD3_T(vfloat, nx, ny, nz, fx, fy, fz, ex, ey, ez);
        tx = gs ? ax : fx; ty = gs ? ay : fy; tz = gs ? az : fz;
        bx = gs ? ny * az - nz * ay : ex;
        by = gs ? nz * ax - nx * az : ey;
        bz = gs ? nx * ay - ny * ax : ez;
    }
    /* S = P + radius (T k.x + B k.y + N k.z), with radius folded into the frame. */
    const vfloat rtx = radius * tx, rty = radius * ty, rtz = radius * tz;
    const vfloat rbx = radius * bx, rby = radius * by, rbz = radius * bz;
    const vfloat rnx = radius * nx, rny = radius * ny, rnz = radius * nz;
    const float fw = (float)width, fh = (float)height;
    float hw, hh, xs, ys;
    CLAO_PROJECTION_CONSTANTS(fw, fh, at, t, shx, shy, hw, hh, xs, ys);
    /* The projection is linear in homogeneous pixel coordinates (X, Y, W) = (x W, y W, W)
     * with W = -S.z, x = S.x xs / W + hw, y = hh - S.y ys / W (CLAO_PROJECT), and S is
     * linear in k: so each of P, rT, rB, rN is carried as its (X', Y', W) once a pixel and
     * a tap's coordinates are 9 multiply-adds and one reciprocal. X' = X - W/2 (Y' alike)
     * puts x - 1/2 in the tap, which lanes.h's VPIXEL_ROUND rounds to floor(x). */
    const float hx = hw - 0.5f, hy = hh - 0.5f;
#define SSAO_HOMOG(vx_, vy_, vz_, X_, Y_, W_)                                              \
    const vfloat W_ = -(vz_), X_ = (vx_) * xs + hx * W_, Y_ = hy * W_ - (vy_) * ys;
    SSAO_HOMOG(px, py, pz, Xp, Yp, Wp)
    SSAO_HOMOG(rtx, rty, rtz, Xt, Yt, Wt)
    SSAO_HOMOG(rbx, rby, rbz, Xb, Yb, Wb)
    SSAO_HOMOG(rnx, rny, rnz, Xn, Yn, Wn)
#undef SSAO_HOMOG
    const float xhi = fw - 0.5f, yhi = fh - 0.5f;
#if DEPTH_TEST_GRADIENT
    /* d(1/depth)/dx, d(1/depth)/dy of P's tangent plane; 0 where it nearly holds the eye */
    const vfloat npd = nx * px + ny * py + nz * pz;
    const vint gok = (npd < 0.0f) & (npd * npd > 1e-12f * (px * px + py * py + pz * pz));
    const vfloat inpd = 1.0f / (gok ? npd : -1.0f);
    const vfloat gix = gok ? nx * inpd * (1.0f / xs) : 0.0f;
    const vfloat giy = gok ? -ny * inpd * (1.0f / ys) : 0.0f;
#endif

    vfloat occlusion = (vfloat)(0.0f);
#pragma unroll
    for (int s = 0; s < SAMPLES; ++s) {
        const float kx = samples[3 * s], ky = samples[3 * s + 1], kz = samples[3 * s + 2];
        const vfloat w = Wp + (Wt * kx + Wb * ky + Wn * kz);      /* -S.z */
        const vfloat iw = VRCP(w);
        const vfloat xm = (Xp + (Xt * kx + Xb * ky + Xn * kz)) * iw;   /* x - 1/2 */
        const vfloat ym = (Yp + (Yt * kx + Yb * ky + Yn * kz)) * iw;   /* y - 1/2 */
        /* behind the camera (w <= 0) or off-screen: no tap (index 0, result masked) */
        const vint on = (w > 0.0f) & (xm >= -0.5f) & (xm < xhi) & (ym >= -0.5f) & (ym < yhi);
        const vfloat rx = VPIXEL_ROUND(xm, on), ry = VPIXEL_ROUND(ym, on);  /* floor(x, y) */
        const vint tap = VPIXEL_INDEX(ry) * width + VPIXEL_INDEX(rx);
        const vfloat dtap = VLOAD(depth, tap);
#if DEPTH_TEST_PLANE
        const vfloat sx = px + (rtx * kx + rbx * ky + rnx * kz);
        const vfloat sy = py + (rty * kx + rby * ky + rny * kz);
        const vint t3 = 3 * tap, t3y = t3 + 1, t3z = t3 + 2;
        const vfloat qx = VLOAD(position, t3), qy = VLOAD(position, t3y),
                     qz = VLOAD(position, t3z);
        const vfloat mx = VLOAD(normal, t3), my = VLOAD(normal, t3y), mz = VLOAD(normal, t3z);
        const vfloat mr = (mx * sx + my * sy) * iw - mz;   /* m.r, r = S / -S.z */
        const vfloat lam = (mx * qx + my * qy + mz * qz) / mr;
        const vint plane = (mr < -1e-6f) & (lam > 0.0f) & (lam < INFINITY);
        const vfloat ds = (dtap < INFINITY) & plane ? lam : dtap;
#else
        const vfloat ds = dtap;
#endif
#if DEPTH_TEST_GRADIENT
        /* ds / den <= w - bias as ds <= den (w - bias): no division a tap; the tap's
         * offset from its pixel's centre is (x - 1/2) - floor(x) */
        const vfloat den = 1.0f + dtap * (gix * (xm - VPIXEL_FLOAT(rx))
                                          + giy * (ym - VPIXEL_FLOAT(ry)));
        const vfloat lim = ((den >= 0.5f) & (den <= 2.0f) ? den : 1.0f) * (w - bias);
#else
        const vfloat lim = w - bias;
#endif
        /* off-screen taps never occlude; neither does background (ds = inf > lim) */
        const vint occ = on & (ds > 0.0f) & (ds < INFINITY) & (ds <= lim);
        const vfloat dd0 = d - ds;
        const vfloat dd = CLAO_ABS(dd0);
        const vfloat u = CLAO_DIV(radius, dd);          /* +inf where dd == 0: weight 1 */
        const vfloat uc = CLAO_CLAMP01(u);
        const vfloat wgt = CLAO_SMOOTHSTEP_OF_CLAMPED(uc);
        occlusion += occ ? wgt : 0.0f;
    }
    const vfloat a = 1.0f - occlusion / (float)SAMPLES;
    const vfloat res = fg ? CLAO_CLAMP01(a) : 1.0f;
    const int o = i * width + j0;
#if SSAO_PIXELS_PER_ITEM == 1
    ao[o] = res;
#else
    if (j0 + 8 <= width) {
        ao[o] = res.s0; ao[o + 1] = res.s1; ao[o + 2] = res.s2; ao[o + 3] = res.s3;
        ao[o + 4] = res.s4; ao[o + 5] = res.s5; ao[o + 6] = res.s6; ao[o + 7] = res.s7;
    } else {
        const int n = width - j0;
        ao[o] = res.s0;
        if (n > 1) ao[o + 1] = res.s1;
        if (n > 2) ao[o + 2] = res.s2;
        if (n > 3) ao[o + 3] = res.s3;
        if (n > 4) ao[o + 4] = res.s4;
        if (n > 5) ao[o + 5] = res.s5;
        if (n > 6) ao[o + 6] = res.s6;
    }
#endif
}
