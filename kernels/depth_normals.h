/* depth_normals.h — view-space positions and face normals reconstructed from a depth buffer
 * (OpenCL C 1.2), for every screen-space technique that is given depth only.
 *
 * Position: pixel (i, j) with depth d (= -z, world units) lies at d * r(i, j), r the pixel's
 * unnormalised view ray (z = -1, common.h `pixel_ray`):
 *     P = ((2(j+.5)/W - 1) at d, (1 - 2(i+.5)/H) t d, -d).
 * Normal: n = normalize(dP/drow x dP/dcol), turned to face the camera (n.P < 0). Along each
 * axis the derivative is the one-sided difference towards the neighbour whose depth is
 * nearer the centre's (the right / lower one on a tie), so a depth edge on one side does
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
DN_INLINE float dn_ray_x(int j, int width, float at) {
    return (2.0f * ((float)j + 0.5f) / (float)width - 1.0f) * at;
}
DN_INLINE float dn_ray_y(int i, int height, float t) {
    return (1.0f - 2.0f * ((float)i + 0.5f) / (float)height) * t;
}

/* A depth that belongs to geometry: finite and > 0 (not background). */
DN_INLINE int dn_valid(float d) { return (d < INFINITY) & (d > 0.0f); }

/* Face normal at pixel (i, j) of `depth` (its depth d, which must be valid), written to
 * (nx, ny, nz); see the header comment. */
DN_INLINE void depth_normal(__global const float* restrict depth, int i, int j,
                         int width, int height, float at, float t, float d,
                         float* nx, float* ny, float* nz)
{
    const int c = i * width + j;
    const float rx = dn_ray_x(j, width, at), ry = dn_ray_y(i, height, t);
    const float px = rx * d, py = ry * d, pz = -d;

    /* columns j - 1 and j + 1 (masked loads) */
    const int hl = j > 0, hr = j < width - 1;
    const float dl0 = depth[hl ? c - 1 : c], dr0 = depth[hr ? c + 1 : c];
    const int vl = hl & dn_valid(dl0), vr = hr & dn_valid(dr0);
    const float el = dl0 - d, er = dr0 - d;
    const float al = el < 0.0f ? -el : el, ar = er < 0.0f ? -er : er;
    const int use_r = vr & (!vl | (ar <= al));
    const int has_x = vl | vr;
    const int jn = use_r ? j + 1 : j - 1;
    const float dn_x = use_r ? dr0 : dl0;
    const float qxx = dn_ray_x(jn, width, at) * dn_x, qxy = ry * dn_x, qxz = -dn_x;
    /* dP/dcol, one-sided: Q - P to the right, P - Q to the left */
    const float sx = use_r ? 1.0f : -1.0f;
    const float ax = sx * (qxx - px), ay = sx * (qxy - py), az = sx * (qxz - pz);

    /* rows i - 1 and i + 1 */
    const int hu = i > 0, hd = i < height - 1;
    const float du0 = depth[hu ? c - width : c], dd0 = depth[hd ? c + width : c];
    const int vu = hu & dn_valid(du0), vd = hd & dn_valid(dd0);
    const float eu = du0 - d, ed = dd0 - d;
    const float au = eu < 0.0f ? -eu : eu, ad = ed < 0.0f ? -ed : ed;
    const int use_d = vd & (!vu | (ad <= au));
    const int has_y = vu | vd;
    const int in_ = use_d ? i + 1 : i - 1;
    const float dn_y = use_d ? dd0 : du0;
    const float qyx = rx * dn_y, qyy = dn_ray_y(in_, height, t) * dn_y, qyz = -dn_y;
    const float sy = use_d ? 1.0f : -1.0f;
    const float bx = sy * (qyx - px), by = sy * (qyy - py), bz = sy * (qyz - pz);

    /* n = dP/drow x dP/dcol faces the camera for a surface seen from the front */
    float cx = by * az - bz * ay;
    float cy = bz * ax - bx * az;
    float cz = bx * ay - by * ax;
    const float flip = (cx * px + cy * py + cz * pz) > 0.0f ? -1.0f : 1.0f;
    const float l2 = cx * cx + cy * cy + cz * cz;
    const int ok = has_x & has_y & (l2 > 1e-30f) & (l2 < INFINITY);
    const float s = flip * DN_RSQRT(ok ? l2 : 1.0f);
    const float r2 = rx * rx + ry * ry + 1.0f;
    const float sr = DN_RSQRT(r2);
    *nx = ok ? cx * s : -rx * sr;
    *ny = ok ? cy * s : -ry * sr;
    *nz = ok ? cz * s : sr;
}

#endif
