/* depth_normals.h — view-space positions and face normals reconstructed from a depth buffer
 * (OpenCL C 1.2), for every screen-space technique that is given depth only.
 *
 * Position: pixel (i, j) with depth d (= -z, world units) lies at d * r(i, j), r the pixel's
 * unnormalised view ray (z = -1, common.h `pixel_ray`, shx and shy its principal-point shift):
 *     P = ((2(j+.5)/W - 1 + shx) at d, (1 - 2(i+.5)/H + shy) t d, -d).
 * Normal: n = normalize(dP/drow x dP/dcol), turned to face the camera (n.P < 0). Along each
 * axis the derivative is the one-sided difference towards the neighbour whose depth is
 * nearer the centre's (the right / lower one on a tie, up to rounding of the test), so a
 * depth edge on one side does
 * not bend the normal: exact on planes, O(pixel) on curved surfaces. A neighbour outside
 * the image or on background is not used; where an axis has neither neighbour, or the
 * cross product vanishes, the normal is -r/|r| (facing the camera). Background pixels get
 * n = 0. `clao/reference/depth_normals.py` is the numpy float64 twin.
 *
 * Written for PoCL's CPU work-group vectoriser: straight-line code (every case computed and
 * selected, neighbour reads are masked loads at clamped indices) and no OpenCL builtin call
 * on x86 CPU compilers (PoCL's CPU builtins are out-of-line calls that stop the vectoriser):
 * 1/sqrt is clang's __builtin_sqrtf and a division there, rsqrt elsewhere. No work-group
 * assumptions. Layout: depth float[H*W], row-major, row 0 at the top, +inf at background.
 */
#ifndef CLAO_DEPTH_NORMALS_H
#define CLAO_DEPTH_NORMALS_H

#if defined(__clang__) && (defined(__x86_64__) || defined(__i386__))
#define DN_RSQRT(x) (1.0f / __builtin_sqrtf(x))
#else
#define DN_RSQRT(x) rsqrt(x)
#endif

/* Every helper is forced inline: PoCL's inliner otherwise keeps `depth_normal` out of line
 * (it is just over its cost threshold), and a call stops the work-group vectoriser. */
#define DN_INLINE inline __attribute__((always_inline))

/* Unnormalised view-ray components through the centre of column j / row i. */
DN_INLINE float dn_ray_x(int j, int width, float at, float shx) {
    return (2.0f * ((float)j + 0.5f) / (float)width - 1.0f + shx) * at;
}
DN_INLINE float dn_ray_y(int i, int height, float t, float shy) {
    return (1.0f - 2.0f * ((float)i + 0.5f) / (float)height + shy) * t;
}

/* A depth that belongs to geometry: finite and > 0 (not background). */
DN_INLINE int dn_valid(float d) { return (d < INFINITY) & (d > 0.0f); }

/* Face normal at pixel (i, j) of `depth` (its depth d, which must be valid), written to
 * (nx, ny, nz); see the header comment.
 *
 * With kx = 2(j+.5)/W - 1 + shx, ky = 1 - 2(i+.5)/H + shy (the shift is constant over the
 * image, so the derivatives below do not see it), the chosen column neighbour's depth d1,
 * Dx = s (d1 - d) (s = +1 for the right neighbour, -1 for the left), and likewise d2, Dy for
 * the row neighbour (s = +1 below), the cross product dP/drow x dP/dcol is, up to the
 * positive factor 2 / (W H),
 *     n ~ (t W Dx d2,  -at H Dy d1,  at t (W Dx kx d2 - H Dy ky d1 + 2 d1 d2)),
 * computed in that closed form: fewer operations, and no pair of look-alike x / y chains
 * for LLVM's SLP pass to pack into short vectors (which stop PoCL's work-group vectoriser).
 * The side nearer in depth is the right one where |d_r - d| <= |d_l - d|, tested as
 * (d_r - d_l)(d_r + d_l - 2d) <= 0 (one product, not two absolute values). */
DN_INLINE void depth_normal(__global const float* restrict depth, int i, int j,
                            int width, int height, float at, float t, float shx,
                            float shy, float d,
                            float* nx, float* ny, float* nz)
{
    const int c = i * width + j;
    const float fw = (float)width, fh = (float)height;
    const float kx = 2.0f * ((float)j + 0.5f) / fw - 1.0f + shx;
    const float ky = 1.0f - 2.0f * ((float)i + 0.5f) / fh + shy;

    /* column neighbours (masked loads at clamped indices) */
    const float dl0 = depth[j > 0 ? c - 1 : c];
    const float dr0 = depth[j < width - 1 ? c + 1 : c];
    const int vl = j > 0 ? dn_valid(dl0) : 0;
    const int vr = j < width - 1 ? dn_valid(dr0) : 0;
    const int nearer_r = (dr0 - dl0) * ((dr0 + dl0) - 2.0f * d) <= 0.0f;
    const int use_r = vr ? (vl ? nearer_r : 1) : 0;
    const float d1 = use_r ? dr0 : dl0;
    const float dx = use_r ? d1 - d : d - d1;

    /* row neighbours */
    const float du0 = depth[i > 0 ? c - width : c];
    const float dd0 = depth[i < height - 1 ? c + width : c];
    const int vu = i > 0 ? dn_valid(du0) : 0;
    const int vd = i < height - 1 ? dn_valid(dd0) : 0;
    const float ed = dd0 - d, eu = du0 - d;
    const int nearer_d = ed * ed <= eu * eu;
    const int use_d = vd ? (vu ? nearer_d : 1) : 0;
    const float d2 = use_d ? dd0 : du0;
    const float dy = use_d ? d2 - d : d - d2;

    const float cx = t * fw * dx * d2;
    const float cy = -(at * fh) * dy * d1;
    const float cz = at * t * (fw * dx * kx * d2 - fh * dy * ky * d1 + 2.0f * d1 * d2);
    const float l2 = cx * cx + cy * cy + cz * cz;
    const int ok = (vl | vr) ? ((vu | vd) ? (l2 > 1e-30f) & (l2 < INFINITY) : 0) : 0;
    /* the view ray r = (kx at, ky t, -1); a normal facing the camera has n.r < 0 */
    const float rx = kx * at, ry = ky * t;
    const float flip = (cx * rx + cy * ry - cz) > 0.0f ? -1.0f : 1.0f;
    const float s = flip * DN_RSQRT(ok ? l2 : 1.0f);
    const float sr = DN_RSQRT(rx * rx + ry * ry + 1.0f);
    *nx = ok ? cx * s : -rx * sr;
    *ny = ok ? cy * s : -ry * sr;
    *nz = ok ? cz * s : sr;
}

#endif
