/* horizon.h — the taps and slice integrals shared by the slice methods (GTAO, VBAO, HBAO).
 * Twin: clao/reference/horizon.py. Needs common.h and projection.h first.
 *
 * A slice through pixel p is the plane span(V, o): V the unit view vector (towards the
 * camera), o a unit vector perpendicular to V (azimuth psi about V, projection.h). An angle
 * theta in the slice is measured from V towards +o. The normal n projects into the slice as
 * n_p = |n_p| (cos g V + sin g o); g is clamped to [-pi/2, pi/2] (cos g >= 0), as XeGTAO
 * does, so the normal's half-circle in the slice is theta in [g - pi/2, g + pi/2].
 *
 * A tap is the surface point Q seen `off` pixels from p along the slice's screen direction
 * (see horizon_tap; off-screen and background taps are invalid). Its
 * horizon cosine is cos theta = (D . V) / |D| with D = Q - P; for HBAO the same number is
 * the sine of the elevation above the plane perpendicular to V.
 *
 * Written once on kernels/lanes.h's vfloat / vint (one pixel, or eight pixels of a row in
 * float8 lanes: projection.h, slice_kernel.h); the loop indices, step counts, the side's
 * sign and the image's size are scalars shared by the lanes. Taps are loaded per lane
 * (VLOAD: scalar loads, no gather). Everything is builtin-free on x86 CPU compilers (see
 * projection.h). Helpers are functions
 * forced inline (CLAO_INLINE): PoCL's work-group vectoriser gives up on a kernel that still
 * calls one ("instruction return type cannot be vectorized"), and a plain `inline` is only a
 * hint, which a tap called dozens of times in an unrolled loop does not get. Results come
 * back through pointers to the caller's private variables, which inlining turns back into
 * registers.
 */
#ifndef CLAO_HORIZON_H
#define CLAO_HORIZON_H

#ifndef CLAO_INLINE
#define CLAO_INLINE inline __attribute__((always_inline))
#endif

/* TAP_PACKED = 1: taps read (depth, normal) from one float4 a texel (`taps`, built by
 * kernels/pack_taps.cl: the same values), else from the depth and normal arrays. */
#ifndef TAP_PACKED
#define TAP_PACKED 0
#endif

#define CLAO_PI 3.14159265358979f
#define CLAO_HALF_PI 1.57079632679490f

/* acos(x) on [-1, 1] (Abramowitz & Stegun 4.4.46, |error| <= 2e-8 rad): a polynomial
 * times a square root, no builtin call. Inputs outside [-1, 1] are clamped. */
CLAO_INLINE vfloat clao_acos(vfloat x)
{
    const vfloat c = x > 1.0f ? 1.0f : (x < -1.0f ? -1.0f : x);
    const vfloat a = c < 0.0f ? -c : c;
    vfloat p = -0.0012624911f;
    p = p * a + 0.0066700901f;
    p = p * a - 0.0170881256f;
    p = p * a + 0.0308918810f;
    p = p * a - 0.0501743046f;
    p = p * a + 0.0889789874f;
    p = p * a - 0.2145988016f;
    p = p * a + 1.5707963050f;
    const vfloat r = VSQRT(1.0f - a) * p;
    return c < 0.0f ? CLAO_PI - r : r;
}

/* The normal in the slice: |n_p| = sqrt((n.V)^2 + (n.o)^2), cos g = clamp((n.V)/|n_p|, 0, 1),
 * sin g = sign(n.o) sqrt(1 - cos^2 g). A normal along the slice's axis has |n_p| = 0. */
CLAO_INLINE void slice_normal(vfloat nv, vfloat no, vfloat* npl, vfloat* cosg, vfloat* sing)
{
    const vfloat l2 = nv * nv + no * no;
    const vint ok = l2 > 1e-30f;
    const vfloat len = ok ? VSQRT(l2) : 0.0f;
    const vfloat c0 = ok ? nv / len : 1.0f;
    const vfloat c = CLAO_CLAMP01(c0);
    const vfloat s = VSQRT(1.0f - c * c);
    *npl = len;
    *cosg = c;
    *sing = no < 0.0f ? -s : s;
}

/* A tap: D = Q - P and d2 = |D|^2 (0 where invalid), ok = 1 where on screen and geometry. */
typedef struct {
    vfloat dx, dy, dz, d2;
    vint ok;
} HorizonTap;

/* The tap `off` pixels from the pixel centre (x0, y0) along (ux, uy). Q is where the
 * tap's own view ray (through its continuous screen position, so exactly in the slice
 * plane) meets the tangent plane of the nearest pixel (depth d0, normal m; its point
 * Q0 = d0 r0 on its centre's ray r0, as every G-buffer here stores it):
 * Q = lam r, r = ((2x/W - 1 + shx) at, (1 - 2y/H + shy) t, -1) (common.h's pinhole with its
 * principal-point shift), lam = d0 (m.r0)/(m.r). This is exact on
 * planes, where the pixel's own Q0 (off the slice plane by up to half a pixel) makes a
 * plane occlude itself. Where the plane is edge-on to the ray (m.r > -1e-6) or lam leaves
 * [d0/2, 2 d0] (a silhouette), Q = Q0. Four loads a tap (depth, normal; one float4 load
 * with TAP_PACKED, the same values): the tap's position
 * is rebuilt from its depth, which matters on CPUs, where each load is a gather (one pixel
 * a work-item, vectorised across work-items) or eight scalar loads (float8 lanes). */
CLAO_INLINE void horizon_tap(HorizonTap* tap, __global const float* restrict normal,
                             __global const float* restrict depth,
                             __global const float* restrict taps, int width, int height,
                             float at, float t, float shx, float shy, vfloat x0, vfloat y0,
                             vfloat ux, vfloat uy,
                             vfloat off, vfloat px, vfloat py, vfloat pz)
{
    const vfloat x = x0 + ux * off, y = y0 + uy * off;
    const float fw = (float)width, fh = (float)height;
    const vint on = (x >= 0.0f) & (x < fw) & (y >= 0.0f) & (y < fh);
    /* the nearest pixel's column and row, floor(x) and floor(y), with no conversion to int
     * and back (lanes.h's VPIXEL_ROUND) */
    const vfloat xr = VPIXEL_ROUND(x - 0.5f, on), yr = VPIXEL_ROUND(y - 0.5f, on);
    const vint k = VPIXEL_INDEX(yr) * width + VPIXEL_INDEX(xr);
#if TAP_PACKED && CLAO_LANES == 1
    const float4 tq = vload4(k, taps);                  /* one 16-byte load */
    const vfloat dq = tq.x, mx = tq.y, my = tq.z, mz = tq.w;
#elif TAP_PACKED
    const vint k4 = 4 * k;
    const vfloat dq = VLOAD(taps, k4), mx = VLOAD(taps, k4 + 1), my = VLOAD(taps, k4 + 2),
                 mz = VLOAD(taps, k4 + 3);
#else
    const vfloat dq = VLOAD(depth, k);
    const vfloat mx = VLOAD(normal, 3 * k), my = VLOAD(normal, 3 * k + 1),
                 mz = VLOAD(normal, 3 * k + 2);
#endif
    const vint ok0 = (dq < INFINITY) & (dq > 0.0f);
    const vfloat d0 = ok0 ? dq : 1.0f;
    /* x * (2/W) rather than 2x/W: the reciprocal is the same for every work-item, so the
     * divisions leave the loop (a division a tap costs as much as the rest on CPUs) */
    const float sw = 2.0f / fw, sh = 2.0f / fh;
    const vfloat cx = ((VPIXEL_FLOAT(xr) + 0.5f) * sw - 1.0f + shx) * at;
    const vfloat cy = (1.0f - (VPIXEL_FLOAT(yr) + 0.5f) * sh + shy) * t;
    const vfloat rx = (x * sw - 1.0f + shx) * at;
    const vfloat ry = (1.0f - y * sh + shy) * t;
    const vfloat mr = mx * rx + my * ry - mz;
    const vfloat lam = CLAO_DIV(d0 * (mx * cx + my * cy - mz), mr < -1e-6f ? mr : -1.0f);
    const vint plane = (mr < -1e-6f) & (lam >= 0.5f * d0) & (lam <= 2.0f * d0);
    const vfloat ex = (plane ? lam * rx : d0 * cx) - px;
    const vfloat ey = (plane ? lam * ry : d0 * cy) - py;
    const vfloat ez = (plane ? -lam : -d0) - pz;
    const vfloat e2 = ex * ex + ey * ey + ez * ez;
    const vint ok = on & ok0 & (e2 > 1e-30f) & (e2 < INFINITY);
    tap->ok = ok;
    tap->dx = ok ? ex : 0.0f;
    tap->dy = ok ? ey : 0.0f;
    tap->dz = ok ? ez : 0.0f;
    tap->d2 = ok ? e2 : 0.0f;
}

/* Distance of tap k of `steps` along a slice side, pixels: XeGTAO's distribution
 * s = (k + jitter) / steps, off = s^power * extent + min_px (power 1 or 2). */
CLAO_INLINE vfloat tap_offset_px(int k, int steps, vfloat jitter, vfloat extent, int power,
                                 float min_px)
{
    const vfloat s = ((float)k + jitter) * (1.0f / (float)steps);
    return (power == 2 ? s * s : s) * extent + min_px;
}

/* The cosine-weighted slice integral from 0 to h (either sign), Jimenez et al. 2016's
 * inner integral of a-hat for one side:
 *   F(h) = int_0^h cos(t - g) |sin t| dt  (taken positive for h < 0 too)
 *        = 1/4 [-cos(2h - g) + cos g + 2 h sin g],
 * written with c = cos h and s = sin h so that only h itself needs an acos:
 *        = 1/2 [cos g (1 - c^2) - s c sin g + h sin g]. */
CLAO_INLINE vfloat slice_arc(vfloat h, vfloat c, vfloat s, vfloat cosg, vfloat sing)
{
    return 0.5f * (cosg * (1.0f - c * c) - s * c * sing + h * sing);
}

/* The slice's unoccluded measure, |n_p| times this being its weight: the integral above
 * over the whole half-circle, A = F(g - pi/2) + F(g + pi/2) = cos g + g sin g (one acos).
 * Over azimuth, (1/pi) int |n_p| A dpsi = 1 for a normal facing the camera (the cosine
 * integral over the hemisphere, Jimenez et al. 2016 eq. 10), but one slice's |n_p| A runs
 * from n.V to ~pi/2 on a surface seen obliquely: the spread that a few slices leave. */
CLAO_INLINE vfloat slice_open_arc(vfloat cosg, vfloat sing)
{
    const vfloat asg = sing < 0.0f ? -sing : sing;
    return cosg + clao_acos(cosg) * asg;
}

/* The cosine-weighted mean direction of a slice's visible arc, unnormalised (the bent normal
 * of Jimenez 2016 / XeGTAO), in the slice's (V, o) coordinates: from 0 to h (either sign),
 *   bent_v(h) = int_0^h cos t cos(t - g) |sin t| dt = 1/3 [cos g (1 - c^3) + sin g s^3]
 *   bent_o(h) = int_0^h sin t cos(t - g) |sin t| dt = 1/3 [cos g s^3 + sin g (2 - 3c + c^3)]
 * with c = cos h, s = sin h (the same antiderivative serves h < 0, where |sin t| = -sin t). */
CLAO_INLINE vfloat slice_bent_v(vfloat c, vfloat s, vfloat cosg, vfloat sing)
{
    return (1.0f / 3.0f) * (cosg * (1.0f - c * c * c) + sing * s * s * s);
}

CLAO_INLINE vfloat slice_bent_o(vfloat c, vfloat s, vfloat cosg, vfloat sing)
{
    return (1.0f / 3.0f) * (cosg * s * s * s + sing * (2.0f - 3.0f * c + c * c * c));
}

#endif
