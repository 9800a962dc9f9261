/* horizon.h — the horizon search shared by the slice methods (GTAO, VBAO, HBAO).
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
 * All functions are builtin-free on x86 CPU compilers (see projection.h).
 */
#ifndef CLAO_HORIZON_H
#define CLAO_HORIZON_H

#define CLAO_PI 3.14159265358979f
#define CLAO_HALF_PI 1.57079632679490f

/* acos on [-1, 1] (Abramowitz & Stegun 4.4.46, |error| <= 2e-8 rad): polynomial times a
 * square root, no builtin call. Inputs outside [-1, 1] are clamped. */
inline float clao_acos(float x) {
    const float c = x > 1.0f ? 1.0f : (x < -1.0f ? -1.0f : x);
    const float a = c < 0.0f ? -c : c;
    float p = -0.0012624911f;
    p = p * a + 0.0066700901f;
    p = p * a - 0.0170881256f;
    p = p * a + 0.0308918810f;
    p = p * a - 0.0501743046f;
    p = p * a + 0.0889789874f;
    p = p * a - 0.2145988016f;
    p = p * a + 1.5707963050f;
    const float r = CLAO_SQRT(1.0f - a) * p;
    return c < 0.0f ? CLAO_PI - r : r;
}

/* The normal in the slice: |n_p| = sqrt((n.V)^2 + (n.o)^2), cos g = clamp((n.V)/|n_p|, 0, 1),
 * sin g = sign(n.o) sqrt(1 - cos^2 g). A normal along the slice's axis has |n_p| = 0. */
inline void slice_normal(float nv, float no, float* npl, float* cosg, float* sing) {
    const float l2 = nv * nv + no * no;
    const int ok = l2 > 1e-30f;
    const float len = ok ? CLAO_SQRT(l2) : 0.0f;
    const float c0 = ok ? nv / len : 1.0f;
    const float c = CLAO_CLAMP01(c0);
    const float s = CLAO_SQRT(1.0f - c * c);
    *npl = len;
    *cosg = c;
    *sing = no < 0.0f ? -s : s;
}

/* The tap `off` pixels from the pixel centre (x0, y0) along (ux, uy): returns 1 where it is
 * on screen and on geometry, with D = Q - P and |D|^2 (0 where invalid). Q is where the
 * tap's own view ray (through its continuous screen position, so exactly in the slice
 * plane) meets the tangent plane of the nearest pixel (position Q0, normal m):
 * Q = lam r, r = ((2x/W - 1) at, (1 - 2y/H) t, -1), lam = (m.Q0)/(m.r). This is exact on
 * planes, where the pixel's own Q0 (off the slice plane by up to half a pixel) makes a
 * plane occlude itself. Where the plane is edge-on to the ray (m.r > -1e-6) or lam leaves
 * [d0/2, 2 d0] (d0 the pixel's depth: a silhouette), Q = Q0. */
inline int horizon_tap(__global const float* restrict position,
                       __global const float* restrict normal,
                       __global const float* restrict depth, int width, int height,
                       float at, float t, float x0, float y0, float ux, float uy, float off,
                       float px, float py, float pz,
                       float* dx, float* dy, float* dz, float* dist2) {
    const float x = x0 + ux * off, y = y0 + uy * off;
    const float fw = (float)width, fh = (float)height;
    const int on = (x >= 0.0f) & (x < fw) & (y >= 0.0f) & (y < fh);
    const int tj0 = (int)(on ? x : 0.0f), ti0 = (int)(on ? y : 0.0f);   /* floor: >= 0 */
    const int tj = tj0 < width - 1 ? tj0 : width - 1;
    const int ti = ti0 < height - 1 ? ti0 : height - 1;
    const int tap = ti * width + tj;
    const float dq = depth[tap];
    const float qx = position[3 * tap], qy = position[3 * tap + 1], qz = position[3 * tap + 2];
    const float mx = normal[3 * tap], my = normal[3 * tap + 1], mz = normal[3 * tap + 2];
    const float rx = (2.0f * x / fw - 1.0f) * at, ry = (1.0f - 2.0f * y / fh) * t;
    const float mr = mx * rx + my * ry - mz;
    const float lam = (mx * qx + my * qy + mz * qz) / (mr < -1e-6f ? mr : -1.0f);
    const int plane = (mr < -1e-6f) & (lam >= 0.5f * dq) & (lam <= 2.0f * dq);
    const float sx = plane ? lam * rx : qx, sy = plane ? lam * ry : qy;
    const float sz = plane ? -lam : qz;
    const float ex = sx - px, ey = sy - py, ez = sz - pz;
    const float e2 = ex * ex + ey * ey + ez * ez;
    const int ok = on & (dq < INFINITY) & (dq > 0.0f) & (e2 > 1e-30f) & (e2 < INFINITY);
    *dx = ok ? ex : 0.0f;
    *dy = ok ? ey : 0.0f;
    *dz = ok ? ez : 0.0f;
    *dist2 = ok ? e2 : 0.0f;
    return ok;
}

/* Distance of tap k of `steps` along a slice side, pixels: XeGTAO's distribution
 * s = (k + jitter) / steps, off = s^power * extent + min_px (power 1 or 2). */
inline float tap_offset_px(int k, int steps, float jitter, float extent, int power,
                           float min_px) {
    const float s = ((float)k + jitter) / (float)steps;
    return (power == 2 ? s * s : s) * extent + min_px;
}

/* The cosine-weighted slice integral from 0 to h (either sign),
 *   F(h) = int_0^h cos(t - g) |sin t| dt  (taken positive for h < 0 too)
 *        = 1/4 [-cos(2h - g) + cos g + 2 h sin g],
 * written with c = cos h and s = sin h so that only h itself needs an acos:
 *        = 1/2 [cos g (1 - c^2) - s c sin g + h sin g]. */
inline float slice_arc(float h, float c, float s, float cosg, float sing) {
    return 0.5f * (cosg * (1.0f - c * c) - s * c * sing + h * sing);
}

/* GTAO's horizon along one side (side = +1 or -1) of a slice: the largest horizon cosine
 * over `steps` taps, starting from the normal's half-circle edge lo = -side sin g and each
 * tap blended towards lo by its distance weight w (XeGTAO: lerp(lo, cos, w)); w is
 * clamp01(|D| falloff_mul + falloff_add) within `radius` of P and 0 beyond. */
inline float horizon_search(__global const float* restrict position,
                            __global const float* restrict normal,
                            __global const float* restrict depth, int width, int height,
                            float at, float t,
                            float x0, float y0, float ux, float uy, float side,
                            float extent, float jitter, int steps, int power, float min_px,
                            float px, float py, float pz, float vx, float vy, float vz,
                            float sing, float radius2, float falloff_mul, float falloff_add) {
    const float lo = -side * sing;
    float best = lo;
    for (int k = 0; k < steps; ++k) {
        const float off = tap_offset_px(k, steps, jitter, extent, power, min_px);
        float dx, dy, dz, d2;
        const int ok = horizon_tap(position, normal, depth, width, height, at, t, x0, y0, side * ux,
                                   side * uy, off, px, py, pz, &dx, &dy, &dz, &d2);
        const float inv = CLAO_RSQRT(ok ? d2 : 1.0f);
        const float hc = (dx * vx + dy * vy + dz * vz) * inv;
        const float w0 = d2 * inv * falloff_mul + falloff_add;
        const float w = (ok & (d2 <= radius2)) ? CLAO_CLAMP01(w0) : 0.0f;
        const float shc = lo + (hc - lo) * w;
        best = shc > best ? shc : best;
    }
    return best;
}

#endif
