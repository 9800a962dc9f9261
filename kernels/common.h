/* common.h — shared maths for clao's kernels (OpenCL C 1.2); numpy twin: clao/reference/common.py.
 *
 * Layout used by every image kernel: row-major images, row 0 at the top of the picture;
 * scalars are float[H*W]; vectors are packed float3 (float[H*W*3]), which is exactly
 * numpy's H x W x 3 float32 layout. Background pixels have depth = +INFINITY (or any depth
 * not > 0) and position = normal = 0.
 *
 * Projection: view space is right-handed, the camera looks down -Z. With a = W/H,
 * t = tan(fov_y/2) and the principal point's shift (shx, shy) in NDC units (the projection
 * matrix's m02, m12 plus the frame's jitter; 0 for SPEC's symmetric camera: clao/core/view.py
 * derives them), pixel (i, j) centre maps to the direction
 * ((2(j+.5)/W - 1 + shx)·a·t, (1 - 2(i+.5)/H + shy)·t, -1): a pinhole of focal length
 * f = H/(2t) pixels and principal point ((1 - shx) W/2, (1 + shy) H/2). Kernels get
 * (width, height, at = a·t, t, shx, shy) as arguments; a shift of 0 adds exactly 0, so the
 * symmetric case computes what the formula without the shift does, bit for bit.
 *
 * Every helper is written once, in the CLAO_* macros and clao_* functions on scalar
 * components, without OpenCL builtins on x86 CPU compilers: PoCL leaves its CPU builtins as
 * out-of-line calls, which stop its work-group vectoriser. The macros are type-generic, so
 * the same text works on float, float8 and float16 operands (vector comparisons give -1/0
 * masks and `?:` selects per component). The float3 versions below (safe_normalize,
 * onb_frisvad, ...) wrap the same macros for kernels written with float3.
 *
 * Shared constants come from clao/constants.py as -D defines (the stages pass
 * `clao.constants.kernel_defines()`); the fallbacks here serve programs built by hand and
 * are checked against constants.py by tests/test_constants.py.
 */
#ifndef CLAO_COMMON_H
#define CLAO_COMMON_H

#ifndef CLAO_EPS
#define CLAO_EPS 1e-20f
#endif

/* x86 CPU compilers (PoCL, Intel's CPU runtime): exact sqrt as clang's builtin (an
 * instruction, no call) and, for 1/sqrt, a division; elsewhere (GPUs) the sqrt and rsqrt
 * builtins. -DCLAO_NO_CPU_MATH=1 takes the GPU path on any compiler (the tests use it to run
 * the GPU code on PoCL). Every kernel and header takes CLAO_SQRT and CLAO_RSQRT from here. */
#if !defined(CLAO_NO_CPU_MATH) && defined(__clang__) && (defined(__x86_64__) || defined(__i386__))
#define CLAO_CPU_MATH 1
#define CLAO_SQRT(x) __builtin_sqrtf(x)
#define CLAO_RSQRT(x) (1.0f / __builtin_sqrtf(x))
#else
#define CLAO_CPU_MATH 0
#define CLAO_SQRT(x) sqrt(x)
#define CLAO_RSQRT(x) rsqrt(x)
#endif

/* CLAO_DEVICE_GPU: 1 where the host builds for a GPU (clao/device.py passes
 * -DCLAO_DEVICE_GPU=1 for devices of type GPU). What it changes: CLAO_RCP and lanes.h's
 * VSEQ (no dependency chains between taps, which on a GPU would serialise their loads).
 *
 * 1/x where a reciprocal's last bit does not matter (a tap's perspective divide, a
 * weight's ratio): native_recip on GPUs, one instruction (NVIDIA's rcp.approx: at most
 * 1 ulp, PTX ISA) where `1.0f / x` is a several-instruction division. Elsewhere a
 * division: CPU runtimes' native_recip can be far coarser (Intel's: 5e-5 relative, a
 * 14-bit estimate), which moves taps across pixel edges. CLAO_DIV(a, b) is a / b alike
 * (a times the reciprocal on GPUs). Type-generic. */
#ifndef CLAO_DEVICE_GPU
#define CLAO_DEVICE_GPU 0
#endif
#if CLAO_DEVICE_GPU
#define CLAO_RCP(x) native_recip(x)
#define CLAO_DIV(a, b) ((a) * native_recip(b))
#else
#define CLAO_RCP(x) (1.0f / (x))
#define CLAO_DIV(a, b) ((a) / (b))
#endif

/* Round to nearest (ties to even) through the float adder, for |x| < 2^22: t = x + 1.5 2^23
 * has ulp 1, so the addition rounds x to an integer r held in t's low mantissa bits;
 * r = as_int(t) - CLAO_ROUND_MAGIC_BITS, and t - CLAO_ROUND_MAGIC = r as a float, exactly.
 * A tap's pixel index then costs an add and an integer subtract instead of a
 * float-to-int conversion and back, which NVIDIA GPUs run at a quarter of the FMA rate on
 * the pipe their reciprocals use. Callers keep x in range (an on-screen test first) and
 * pass x - 0.5 for floor(x) (they differ only where x is an integer: a pixel edge). Needs
 * the default strict float rules (no -cl-fast-relaxed-math, which may fold t - M to x).
 * Kernels use it through lanes.h's VPIXEL_ROUND, VPIXEL_INDEX and VPIXEL_FLOAT. */
#define CLAO_ROUND_MAGIC 12582912.0f
#define CLAO_ROUND_MAGIC_BITS 0x4B400000

/* 1 where depth d is geometry (finite, > 0); for float or vector d (then -1/0 masks). */
#define CLAO_FOREGROUND(d) (((d) < INFINITY) & ((d) > 0.0f))

/* min(max(x, 0), 1) with NaN -> 0 (as fmin(fmax(x, 0), 1)). */
#define CLAO_CLAMP01(x) ((x) > 0.0f ? ((x) < 1.0f ? (x) : 1.0f) : 0.0f)

/* |x| by comparison (no fabs call); -0 stays -0, which no caller can tell apart. */
#define CLAO_ABS(x) ((x) < 0.0f ? -(x) : (x))

/* smoothstep(0, 1, x) = t^2 (3 - 2t) with t = clamp01(x) already taken; type-generic. */
#define CLAO_SMOOTHSTEP_OF_CLAMPED(t) ((t) * (t) * (3.0f - 2.0f * (t)))

/* (ox, oy, oz) = (vx, vy, vz) / |v|, or the fallback (fx, fy, fz) where |v|^2 is not in
 * (CLAO_EPS, inf): zero, tiny, infinite or NaN vectors. Scalar operands. */
#define CLAO_SAFE_NORMALIZE3(vx, vy, vz, fx, fy, fz, ox, oy, oz) \
    CLAO_SAFE_NORMALIZE3_T(float, int, CLAO_RSQRT, vx, vy, vz, fx, fy, fz, ox, oy, oz)

/* The same for any float type T with its integer mask type IT and a 1/sqrt for T
 * (CLAO_RSQRT for float; kernels pass their own for vector types). */
#define CLAO_SAFE_NORMALIZE3_T(T, IT, RSQRT, vx, vy, vz, fx, fy, fz, ox, oy, oz) do {      \
        const T l2_ = (vx) * (vx) + (vy) * (vy) + (vz) * (vz);                          \
        const IT ok_ = (l2_ > CLAO_EPS) & (l2_ < INFINITY);                              \
        const T s_ = RSQRT(ok_ ? l2_ : 1.0f);                                            \
        const T x_ = (vx) * s_, y_ = (vy) * s_, z_ = (vz) * s_;                          \
        ox = ok_ ? x_ : (fx); oy = ok_ ? y_ : (fy); oz = ok_ ? z_ : (fz);                \
    } while (0)

/* Orthonormal basis (t, b) around unit n (Duff et al. 2017, "Building an Orthonormal
 * Basis, Revisited"): branch-free, no degenerate case. Scalar operands. */
#define CLAO_ONB_FRISVAD3(nx, ny, nz, tx, ty, tz, bx, by, bz) \
    CLAO_ONB_FRISVAD3_T(float, nx, ny, nz, tx, ty, tz, bx, by, bz)

/* The same for any float type T. */
#define CLAO_ONB_FRISVAD3_T(T, nx, ny, nz, tx, ty, tz, bx, by, bz) do {                 \
        const T s_ = (nz) >= 0.0f ? (T)(1.0f) : (T)(-1.0f);                              \
        const T a_ = -1.0f / (s_ + (nz));                                                \
        const T c_ = (nx) * (ny) * a_;                                                   \
        tx = 1.0f + s_ * (nx) * (nx) * a_; ty = s_ * c_; tz = -s_ * (nx);                \
        bx = c_; by = s_ + (ny) * (ny) * a_; bz = -(ny);                                 \
    } while (0)

/* View-space point -> continuous pixel coordinates (x = column, y = row), pixel centres at
 * integer + 0.5: x = (p.x / (w at) + 1 - shx) W/2, y = (1 + shy - p.y / (w t)) H/2 with
 * w = -p.z, taken with one reciprocal iw = 1/w and the per-image constants of
 * CLAO_PROJECTION_CONSTANTS: (hw, hh) the principal point ((1 - shx) W/2, (1 + shy) H/2)
 * (the image centre for a symmetric camera), xs = W/(2 at), ys = H/(2 t) the focal lengths.
 * The point is in front of the camera where w > 0; callers test that (x and y are
 * meaningless otherwise). Type-generic in the point; the constants are scalars. */
#define CLAO_PROJECTION_CONSTANTS(fwidth, fheight, at, t, shx, shy, hw, hh, xs, ys) do {   \
        const float pc_hw = 0.5f * (fwidth), pc_hh = 0.5f * (fheight);                    \
        xs = pc_hw / (at); ys = pc_hh / (t);                                               \
        hw = pc_hw * (1.0f - (shx)); hh = pc_hh * (1.0f + (shy));                         \
    } while (0)
#define CLAO_PROJECT(px, py, pz, hw, hh, xs, ys, x, y, w, iw) do {                         \
        w = -(pz);                                                                          \
        iw = 1.0f / w;                                                                      \
        x = (px) * iw * (xs) + (hw);                                                        \
        y = (hh) - (py) * iw * (ys);                                                        \
    } while (0)

/* ---- float3 forms of the same helpers ------------------------------------------------ */

inline int is_background(float depth) { return !CLAO_FOREGROUND(depth); }

/* Normalise v; return fallback where v is zero, tiny or not finite. */
inline float3 safe_normalize(float3 v, float3 fallback) {
    float x, y, z;
    CLAO_SAFE_NORMALIZE3(v.x, v.y, v.z, fallback.x, fallback.y, fallback.z, x, y, z);
    return (float3)(x, y, z);
}

inline float clamp01(float x) { return CLAO_CLAMP01(x); }

/* Unnormalised view ray (z = -1) through the centre of pixel (i, j). */
inline float3 pixel_ray(int i, int j, int width, int height, float at, float t, float shx,
                        float shy) {
    return (float3)((2.0f * ((float)j + 0.5f) / (float)width - 1.0f + shx) * at,
                    (1.0f - 2.0f * ((float)i + 0.5f) / (float)height + shy) * t, -1.0f);
}

inline void onb_frisvad(float3 n, float3* t, float3* b) {
    float tx, ty, tz, bx, by, bz;
    CLAO_ONB_FRISVAD3(n.x, n.y, n.z, tx, ty, tz, bx, by, bz);
    *t = (float3)(tx, ty, tz);
    *b = (float3)(bx, by, bz);
}

#endif
