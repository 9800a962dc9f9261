/* projection.h — view vectors, the slice basis and screen-space extents shared by the slice
 * methods (GTAO, VBAO, HBAO). Twin: clao/reference/projection.py.
 *
 * Everything is scalar code, builtin-free on x86 CPU compilers (PoCL's builtins are
 * out-of-line calls that stop its vectoriser): sqrt is clang's __builtin_sqrtf there, the
 * OpenCL builtin elsewhere (GPUs). Vectors are passed as scalars and pointer outputs, which
 * inlining turns back into registers.
 *
 * Conventions (common.h): view space looks down -Z; pixel (i, j) has centre (x, y) =
 * (j + 0.5, i + 0.5) in continuous pixel coordinates, x right, y down; f_px = H / (2 t)
 * pixels per unit of view-space length at depth 1.
 */
#ifndef CLAO_PROJECTION_H
#define CLAO_PROJECTION_H

#if defined(__clang__) && (defined(__x86_64__) || defined(__i386__))
#define CLAO_SQRT(x) __builtin_sqrtf(x)
#define CLAO_RSQRT(x) (1.0f / __builtin_sqrtf(x))
#else
#define CLAO_SQRT(x) sqrt(x)
#define CLAO_RSQRT(x) rsqrt(x)
#endif

#define CLAO_MIN(a, b) ((a) < (b) ? (a) : (b))
#define CLAO_MAX(a, b) ((a) > (b) ? (a) : (b))
#define CLAO_CLAMP01(x) ((x) > 0.0f ? ((x) < 1.0f ? (x) : 1.0f) : 0.0f)

/* Unit view vector V = -P / |P| (from the surface point towards the camera); +z where P is
 * zero. */
inline void view_vector(float px, float py, float pz, float* vx, float* vy, float* vz) {
    const float l2 = px * px + py * py + pz * pz;
    const int ok = l2 > 1e-30f;
    const float s = -CLAO_RSQRT(ok ? l2 : 1.0f);
    *vx = ok ? px * s : 0.0f;
    *vy = ok ? py * s : 0.0f;
    *vz = ok ? pz * s : 1.0f;
}

/* Orthonormal basis (e1, e2) of the plane perpendicular to V: e1 = normalize(y x V) =
 * (Vz, 0, -Vx) / |.|, e2 = V x e1. On the optical axis e1 = +x, e2 = +y, so slice azimuths
 * about V match screen angles there. (Vz > 0 for every point in front of the camera.) */
inline void view_basis(float vx, float vy, float vz,
                       float* e1x, float* e1y, float* e1z,
                       float* e2x, float* e2y, float* e2z) {
    const float l2 = vz * vz + vx * vx;
    const int ok = l2 > 1e-30f;
    const float s = CLAO_RSQRT(ok ? l2 : 1.0f);
    const float ax = ok ? vz * s : 1.0f, az = ok ? -vx * s : 0.0f;
    *e1x = ax; *e1y = 0.0f; *e1z = az;
    *e2x = vy * az;                 /* V x e1 with e1.y = 0 */
    *e2y = vz * ax - vx * az;
    *e2z = -vy * ax;
}

/* Unit screen direction (ux, uy) (pixels, y down) along which the slice plane span(V, o)
 * crosses the image: the plane's direction with no z component, dir = o - V (o.z / V.z),
 * projects to (dir.x, -dir.y). Moving P along +o moves its pixel along +u. */
inline void slice_screen_direction(float ox, float oy, float oz, float vx, float vy, float vz,
                                   float* ux, float* uy) {
    const float k = oz / (vz > 1e-30f ? vz : 1e-30f);
    const float dx = ox - vx * k, dy = oy - vy * k;
    const float l2 = dx * dx + dy * dy;
    const int ok = l2 > 1e-30f;
    const float s = CLAO_RSQRT(ok ? l2 : 1.0f);
    *ux = ok ? dx * s : 1.0f;
    *uy = ok ? -dy * s : 0.0f;
}

/* Pixel extent of the search: every point within `radius` of P, including those nearer the
 * camera, projects within radius * f_px / (depth - radius) pixels of P's pixel (on the
 * optical axis); where depth <= radius the sphere reaches the camera and the extent is
 * max_px. */
inline float search_extent_px(float radius, float depth, float f_px, float max_px) {
    const float den = depth - radius;
    const float e = den > 0.0f ? radius * f_px / den : max_px;
    return e < max_px ? e : max_px;
}

#endif
