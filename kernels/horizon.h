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

/* Helpers are statement macros (see projection.h for why); outputs are caller lvalues. */

/* out = acos(x) on [-1, 1] (Abramowitz & Stegun 4.4.46, |error| <= 2e-8 rad): a polynomial
 * times a square root, no builtin call. Inputs outside [-1, 1] are clamped. */
#define CLAO_ACOS(out, x) {                                                                \
    const float ac_c = (x) > 1.0f ? 1.0f : ((x) < -1.0f ? -1.0f : (x));                    \
    const float ac_a = ac_c < 0.0f ? -ac_c : ac_c;                                         \
    float ac_p = -0.0012624911f;                                                           \
    ac_p = ac_p * ac_a + 0.0066700901f;                                                    \
    ac_p = ac_p * ac_a - 0.0170881256f;                                                    \
    ac_p = ac_p * ac_a + 0.0308918810f;                                                    \
    ac_p = ac_p * ac_a - 0.0501743046f;                                                    \
    ac_p = ac_p * ac_a + 0.0889789874f;                                                    \
    ac_p = ac_p * ac_a - 0.2145988016f;                                                    \
    ac_p = ac_p * ac_a + 1.5707963050f;                                                    \
    const float ac_r = CLAO_SQRT(1.0f - ac_a) * ac_p;                                      \
    out = ac_c < 0.0f ? CLAO_PI - ac_r : ac_r; }

/* The normal in the slice: |n_p| = sqrt((n.V)^2 + (n.o)^2), cos g = clamp((n.V)/|n_p|, 0, 1),
 * sin g = sign(n.o) sqrt(1 - cos^2 g). A normal along the slice's axis has |n_p| = 0. */
#define SLICE_NORMAL(nv, no, npl, cosg, sing) {                                            \
    const float sn_l2 = (nv) * (nv) + (no) * (no);                                         \
    const int sn_ok = sn_l2 > 1e-30f;                                                      \
    const float sn_len = sn_ok ? CLAO_SQRT(sn_l2) : 0.0f;                                  \
    const float sn_c0 = sn_ok ? (nv) / sn_len : 1.0f;                                      \
    const float sn_c = CLAO_CLAMP01(sn_c0);                                                \
    const float sn_s = CLAO_SQRT(1.0f - sn_c * sn_c);                                      \
    npl = sn_len;                                                                          \
    cosg = sn_c;                                                                           \
    sing = (no) < 0.0f ? -sn_s : sn_s; }

/* The tap `off` pixels from the pixel centre (x0, y0) along (ux, uy): ok = 1 where it is
 * on screen and on geometry, with D = Q - P and d2 = |D|^2 (0 where invalid). Q is where the
 * tap's own view ray (through its continuous screen position, so exactly in the slice
 * plane) meets the tangent plane of the nearest pixel (depth d0, normal m; its point
 * Q0 = d0 r0 on its centre's ray r0, as every G-buffer here stores it):
 * Q = lam r, r = ((2x/W - 1) at, (1 - 2y/H) t, -1), lam = d0 (m.r0)/(m.r). This is exact on
 * planes, where the pixel's own Q0 (off the slice plane by up to half a pixel) makes a
 * plane occlude itself. Where the plane is edge-on to the ray (m.r > -1e-6) or lam leaves
 * [d0/2, 2 d0] (a silhouette), Q = Q0. Four loads a tap (depth, normal): the tap's position
 * is rebuilt from its depth, which matters on CPUs, where each load is a gather. */
#define HORIZON_TAP(ok, dx, dy, dz, d2, normal, depth, width, height, at, t,               \
                    x0, y0, ux, uy, off, px, py, pz) {                                     \
    const float ht_x = (x0) + (ux) * (off), ht_y = (y0) + (uy) * (off);                    \
    const float ht_fw = (float)(width), ht_fh = (float)(height);                           \
    const int ht_on = (ht_x >= 0.0f) & (ht_x < ht_fw) & (ht_y >= 0.0f) & (ht_y < ht_fh);   \
    const int ht_j0 = (int)(ht_on ? ht_x : 0.0f), ht_i0 = (int)(ht_on ? ht_y : 0.0f);      \
    const int ht_j = ht_j0 < (width) - 1 ? ht_j0 : (width) - 1;                            \
    const int ht_i = ht_i0 < (height) - 1 ? ht_i0 : (height) - 1;                          \
    const int ht_tap = ht_i * (width) + ht_j;                                              \
    const float ht_dq = (depth)[ht_tap];                                                   \
    const float ht_mx = (normal)[3 * ht_tap], ht_my = (normal)[3 * ht_tap + 1];            \
    const float ht_mz = (normal)[3 * ht_tap + 2];                                          \
    const int ht_ok0 = (ht_dq < INFINITY) & (ht_dq > 0.0f);                                \
    const float ht_d0 = ht_ok0 ? ht_dq : 1.0f;                                             \
    /* x * (2/W) rather than 2x/W: the reciprocal is the same for every work-item, so the  \
     * divisions leave the loop (a division a tap costs as much as the rest on CPUs) */     \
    const float ht_sw = 2.0f / ht_fw, ht_sh = 2.0f / ht_fh;                                 \
    const float ht_cx = (((float)ht_j + 0.5f) * ht_sw - 1.0f) * (at);                       \
    const float ht_cy = (1.0f - ((float)ht_i + 0.5f) * ht_sh) * (t);                        \
    const float ht_rx = (ht_x * ht_sw - 1.0f) * (at);                                       \
    const float ht_ry = (1.0f - ht_y * ht_sh) * (t);                                        \
    const float ht_mr = ht_mx * ht_rx + ht_my * ht_ry - ht_mz;                             \
    const float ht_lam = ht_d0 * (ht_mx * ht_cx + ht_my * ht_cy - ht_mz)                   \
                         / (ht_mr < -1e-6f ? ht_mr : -1.0f);                               \
    const int ht_plane = (ht_mr < -1e-6f) & (ht_lam >= 0.5f * ht_d0)                       \
                         & (ht_lam <= 2.0f * ht_d0);                                       \
    const float ht_ex = (ht_plane ? ht_lam * ht_rx : ht_d0 * ht_cx) - (px);                \
    const float ht_ey = (ht_plane ? ht_lam * ht_ry : ht_d0 * ht_cy) - (py);                \
    const float ht_ez = (ht_plane ? -ht_lam : -ht_d0) - (pz);                              \
    const float ht_e2 = ht_ex * ht_ex + ht_ey * ht_ey + ht_ez * ht_ez;                     \
    ok = ht_on & ht_ok0 & (ht_e2 > 1e-30f) & (ht_e2 < INFINITY);                           \
    dx = ok ? ht_ex : 0.0f;                                                                \
    dy = ok ? ht_ey : 0.0f;                                                                \
    dz = ok ? ht_ez : 0.0f;                                                                \
    d2 = ok ? ht_e2 : 0.0f; }

/* Distance of tap k of `steps` along a slice side, pixels: XeGTAO's distribution
 * s = (k + jitter) / steps, off = s^power * extent + min_px (power 1 or 2). An expression. */
#define TAP_S(k, steps, jitter) (((float)(k) + (jitter)) * (1.0f / (float)(steps)))
#define TAP_OFFSET_PX(k, steps, jitter, extent, power, min_px)                             \
    (((power) == 2 ? TAP_S(k, steps, jitter) * TAP_S(k, steps, jitter)                     \
                   : TAP_S(k, steps, jitter)) * (extent) + (min_px))

/* The cosine-weighted slice integral from 0 to h (either sign),
 *   F(h) = int_0^h cos(t - g) |sin t| dt  (taken positive for h < 0 too)
 *        = 1/4 [-cos(2h - g) + cos g + 2 h sin g],
 * written with c = cos h and s = sin h so that only h itself needs an acos:
 *        = 1/2 [cos g (1 - c^2) - s c sin g + h sin g].  An expression. */
#define SLICE_ARC(h, c, s, cosg, sing)                                                     \
    (0.5f * ((cosg) * (1.0f - (c) * (c)) - (s) * (c) * (sing) + (h) * (sing)))

/* The cosine-weighted mean direction of a slice's visible arc, unnormalised (the bent normal
 * of Jimenez 2016 / XeGTAO), in the slice's (V, o) coordinates: from 0 to h (either sign),
 *   BENT_V(h) = int_0^h cos t cos(t - g) |sin t| dt = 1/3 [cos g (1 - c^3) + sin g s^3]
 *   BENT_O(h) = int_0^h sin t cos(t - g) |sin t| dt = 1/3 [cos g s^3 + sin g (2 - 3c + c^3)]
 * with c = cos h, s = sin h (the same antiderivative serves h < 0, where |sin t| = -sin t).
 * Expressions. */
#define SLICE_BENT_V(c, s, cosg, sing)                                                     \
    ((1.0f / 3.0f) * ((cosg) * (1.0f - (c) * (c) * (c)) + (sing) * (s) * (s) * (s)))
#define SLICE_BENT_O(c, s, cosg, sing)                                                     \
    ((1.0f / 3.0f) * ((cosg) * (s) * (s) * (s) + (sing) * (2.0f - 3.0f * (c) + (c) * (c) * (c))))

/* GTAO's horizon along one side (side = +1 or -1) of a slice: best = the largest horizon
 * cosine over STEPS taps, starting from the normal's half-circle edge lo = -side sin g and
 * each tap blended towards lo by its distance weight w (XeGTAO: lerp(lo, cos, w)); w is
 * clamp01(|D| falloff_mul + falloff_add) within `radius` of P and 0 beyond. The step loop
 * has the compile-time trip count `steps` and is unrolled. */
#define HORIZON_SEARCH(best, normal, depth, width, height, at, t, x0, y0, ux, uy, \
                       side, extent, jitter, steps, power, min_px, px, py, pz, vx, vy, vz, \
                       sing, radius2, falloff_mul, falloff_add) {                           \
    const float hs_lo = -(side) * (sing);                                                   \
    best = hs_lo;                                                                           \
    _Pragma("unroll")                                                                       \
    for (int hs_k = 0; hs_k < (steps); ++hs_k) {                                            \
        const float hs_off = CLAO_SEQ(TAP_OFFSET_PX(hs_k, steps, jitter, extent, power,      \
                                                    min_px), best);                         \
        float hs_dx, hs_dy, hs_dz, hs_d2;                                                   \
        int hs_ok;                                                                          \
        HORIZON_TAP(hs_ok, hs_dx, hs_dy, hs_dz, hs_d2, normal, depth, width,                \
                    height, at, t, x0, y0, (side) * (ux), (side) * (uy), hs_off, px, py, pz) \
        const float hs_inv = CLAO_RSQRT(hs_ok ? hs_d2 : 1.0f);                              \
        const float hs_hc = (hs_dx * (vx) + hs_dy * (vy) + hs_dz * (vz)) * hs_inv;          \
        const float hs_w0 = hs_d2 * hs_inv * (falloff_mul) + (falloff_add);                 \
        const float hs_w = (hs_ok & (hs_d2 <= (radius2))) ? CLAO_CLAMP01(hs_w0) : 0.0f;     \
        const float hs_shc = hs_lo + (hs_hc - hs_lo) * hs_w;                                \
        best = hs_shc > best ? hs_shc : best;                                               \
    } }

/* The per-pixel set-up every slice method starts from, as one statement macro (a helper
 * function returning values stops PoCL's vectoriser). It declares, for pixel (i, j):
 * idx, d (depth), fg (foreground), px..pz (view-space position), nx..nz (unit normal, +z
 * where degenerate), vx..vz (unit view vector), e1, e2 (a basis perpendicular to it),
 * f_px (focal length in pixels), extent (the R f / (z - R) search extent in pixels), x0, y0
 * (pixel centre), ni (noise index), jit (its jitter), radius2, and nv = n.V, spelt from P
 * as -(n.P)/|P|, which PoCL's vectoriser accepts. Twin: clao/reference/horizon.py. */
#define SLICE_PIXEL_SETUP(position, normal, depth, jitter, width, height, t, radius)          \
    const int idx = i * (width) + j;                                                           \
    const float d = (depth)[idx];                                                              \
    const int fg = (d < INFINITY) & (d > 0.0f);                                                \
    const float px = (position)[3 * idx], py = (position)[3 * idx + 1],                        \
                pz = (position)[3 * idx + 2];                                                  \
    float nx = (normal)[3 * idx], ny = (normal)[3 * idx + 1], nz = (normal)[3 * idx + 2];     \
    {   /* n = safe_normalize(n, +z) */                                                        \
        const float l2_ = nx * nx + ny * ny + nz * nz;                                         \
        const int ok_ = (l2_ > CLAO_EPS) & (l2_ < INFINITY);                                   \
        const float s_ = CLAO_RSQRT(ok_ ? l2_ : 1.0f);                                         \
        nx = ok_ ? nx * s_ : 0.0f;                                                             \
        ny = ok_ ? ny * s_ : 0.0f;                                                             \
        nz = ok_ ? nz * s_ : 1.0f;                                                             \
    }                                                                                          \
    float vx, vy, vz, e1x, e1y, e1z, e2x, e2y, e2z;                                            \
    VIEW_VECTOR(px, py, pz, vx, vy, vz)                                                        \
    VIEW_BASIS(vx, vy, vz, e1x, e1y, e1z, e2x, e2y, e2z)                                       \
    const float f_px = 0.5f * (float)(height) / (t);                                           \
    const float extent = SEARCH_EXTENT_PX(radius, fg ? d : 1.0f, f_px,                         \
                                          (float)((width) + (height)));                        \
    const float x0 = (float)j + 0.5f, y0 = (float)i + 0.5f;                                    \
    const int ni = NOISE_INDEX(i, j);                                                          \
    const float jit = (jitter)[ni];                                                            \
    const float radius2 = (radius) * (radius);                                                 \
    const float nv = -(nx * px + ny * py + nz * pz)                                            \
                     * CLAO_RSQRT(px * px + py * py + pz * pz + 1e-30f);

/* Slice k's frame, inside a slice loop that starts from (cp, sp) = slice 0's direction
 * read from the noise table: for k > 0 it rotates (cp, sp) by (rot_c, rot_s), chained to
 * the loop's accumulator `acc` by CLAO_SEQ (per-slice table loads, or independent
 * rotations, let the SLP vectoriser pack slices together, which stops the work-group
 * vectoriser). It then declares the slice direction ox..oz (view space), its screen
 * direction ux, uy, and the normal projected into the slice (npl, cosg, sing). Uses the
 * names SLICE_PIXEL_SETUP declares. Twin: the slice loops of clao/reference/{gtao,hbao,vbao}.py. */
#define SLICE_FRAME(k, acc)                                                                     \
    if ((k) > 0) {                                                                             \
        const float cn_ = CLAO_SEQ(cp * rot_c - sp * rot_s, acc);                              \
        sp = sp * rot_c + cp * rot_s;                                                          \
        cp = cn_;                                                                              \
    }                                                                                          \
    const float ox = cp * e1x + sp * e2x, oy = cp * e1y + sp * e2y, oz = cp * e1z + sp * e2z;  \
    float ux, uy;                                                                              \
    SLICE_SCREEN_DIRECTION(ox, oy, oz, vx, vy, vz, ux, uy)                                     \
    float npl, cosg, sing;                                                                     \
    SLICE_NORMAL(nv, nx * ox + ny * oy + nz * oz, npl, cosg, sing)

#endif
