/* lanes.h — one kernel source for 1 or 8 pixels per work-item (OpenCL C 1.2).
 *
 * A kernel defines CLAO_LANES (1 or 8) before including this header and writes its maths
 * once on `vfloat` / `vint`: float8 / int8 with CLAO_LANES = 8 (eight neighbouring pixels
 * of a row as the lanes of one work-item: explicit SIMD for CPUs, see kernels/ssao.cl),
 * float / int with CLAO_LANES = 1 (one pixel per work-item: what a SIMT GPU wants).
 * The host picks the value per device from its reported properties (clao/core/schedule.py's
 * pixels_per_item). Written on these types: ssao.cl, blinn_phong.cl, and the slice methods
 * (projection.h, horizon.h, slice_kernel.h and their estimators).
 *
 * The code written on these types must hold for both: comparisons give -1/0 masks on
 * vectors but 1/0 on scalars, so masks are only combined with & | and used in ?: selects,
 * never in arithmetic. `(vfloat)(c)` splats a constant. No OpenCL builtin is called on x86
 * CPU compilers (CLAO_CPU_MATH, common.h): conversions are clang's __builtin_convertvector,
 * 1/sqrt is __builtin_sqrtf and a division per lane (exactly CLAO_RSQRT).
 *
 *   vuint                  uint8 / uint (bit masks)
 *   VLANE_IDS              lane numbers 0 .. CLAO_LANES-1 (a vint)
 *   VLOAD(a, idx)          a[idx] per lane: scalar loads, never a gather instruction
 *                          (a float array; VLOAD_INT for an int array)
 *   VROW_BEGIN(width, height)  a row kernel's opening: i, j0, the lanes' j and c
 *   VSTORE_ROW(a, o, stride, n, v)  a[o + stride l] = lane l of v for lanes l < n (the
 *                          pixels of the row that exist; n >= 1); with one lane a[o] = v
 *   VTO_INT / VTO_FLOAT    conversions (to int: toward zero); VUTO_FLOAT from vuint
 *   VAS_INT / VAS_UINT / VAS_FLOAT  bit reinterpretations
 *   VSQRT / VRSQRT         sqrt and 1/sqrt per lane (CLAO_SQRT, CLAO_RSQRT with one lane)
 *   VRCP                   1/x per lane where its last bit does not matter (CLAO_RCP)
 *   VPIXEL_ROUND / VPIXEL_INDEX / VPIXEL_FLOAT  a tap's pixel without conversions
 *   VSEQ(x, dep)           CLAO_SEQ (projection.h) with one lane on CPUs; x with eight and
 *                          on GPUs (CLAO_DEVICE_GPU): the chain only steers PoCL's
 *                          work-group vectoriser, which explicit lanes and GPUs do not
 *                          need, and it would serialise independent taps (their loads)
 */
#ifndef CLAO_LANES_H
#define CLAO_LANES_H
#include "common.h"

#ifndef CLAO_LANES
#error "define CLAO_LANES (1 or 8) before including lanes.h"
#endif

/* A row kernel's opening: this work-item's row i and first column j0 = CLAO_LANES x its
 * global id (returning past the image: the grid is padded), its lanes' columns j (the
 * edge pixel for lanes past the right edge, which VSTORE_ROW then leaves out) and their
 * indices c = i width + j. */
#define VROW_BEGIN(width, height)                                                          \
    const int j0 = CLAO_LANES * (int)get_global_id(0);                                     \
    const int i = get_global_id(1);                                                        \
    if (j0 >= (width) || i >= (height)) return;                                            \
    const vint jv = j0 + VLANE_IDS;                                                        \
    const vint j = jv < (width) ? jv : (width) - 1;                                        \
    const vint c = i * (width) + j;

#if CLAO_LANES == 8
typedef float8 vfloat;
typedef int8 vint;
typedef uint8 vuint;
#define VLANE_IDS ((int8)(0, 1, 2, 3, 4, 5, 6, 7))
#define VLOAD(a, idx) ((float8)((a)[(idx).s0], (a)[(idx).s1], (a)[(idx).s2], (a)[(idx).s3], \
                                (a)[(idx).s4], (a)[(idx).s5], (a)[(idx).s6], (a)[(idx).s7]))
#define VLOAD_INT(a, idx) ((int8)((a)[(idx).s0], (a)[(idx).s1], (a)[(idx).s2], (a)[(idx).s3], \
                                  (a)[(idx).s4], (a)[(idx).s5], (a)[(idx).s6], (a)[(idx).s7]))
#define VSTORE_ROW(a, o, stride, n, v) do {                                                \
        if ((n) >= 8) {                                                                    \
            (a)[(o)] = (v).s0; (a)[(o) + (stride)] = (v).s1;                               \
            (a)[(o) + 2 * (stride)] = (v).s2; (a)[(o) + 3 * (stride)] = (v).s3;            \
            (a)[(o) + 4 * (stride)] = (v).s4; (a)[(o) + 5 * (stride)] = (v).s5;            \
            (a)[(o) + 6 * (stride)] = (v).s6; (a)[(o) + 7 * (stride)] = (v).s7;            \
        } else {                                                                           \
            (a)[(o)] = (v).s0;                                                             \
            if ((n) > 1) (a)[(o) + (stride)] = (v).s1;                                     \
            if ((n) > 2) (a)[(o) + 2 * (stride)] = (v).s2;                                 \
            if ((n) > 3) (a)[(o) + 3 * (stride)] = (v).s3;                                 \
            if ((n) > 4) (a)[(o) + 4 * (stride)] = (v).s4;                                 \
            if ((n) > 5) (a)[(o) + 5 * (stride)] = (v).s5;                                 \
            if ((n) > 6) (a)[(o) + 6 * (stride)] = (v).s6;                                 \
        }                                                                                  \
    } while (0)
#define VAS_INT(x) as_int8(x)
#define VAS_UINT(x) as_uint8(x)
#define VAS_FLOAT(x) as_float8(x)
#define VSEQ(x, dep) (x)
#if CLAO_CPU_MATH
#define VTO_INT(x) __builtin_convertvector((x), int8)
#define VTO_FLOAT(x) __builtin_convertvector((x), float8)
#define VUTO_FLOAT(x) __builtin_convertvector((x), float8)
#define VSQRT(x) ((float8)(__builtin_sqrtf((x).s0), __builtin_sqrtf((x).s1),               \
                           __builtin_sqrtf((x).s2), __builtin_sqrtf((x).s3),               \
                           __builtin_sqrtf((x).s4), __builtin_sqrtf((x).s5),               \
                           __builtin_sqrtf((x).s6), __builtin_sqrtf((x).s7)))
#define VRSQRT(x) (1.0f / (float8)(__builtin_sqrtf((x).s0), __builtin_sqrtf((x).s1),       \
                                   __builtin_sqrtf((x).s2), __builtin_sqrtf((x).s3),       \
                                   __builtin_sqrtf((x).s4), __builtin_sqrtf((x).s5),       \
                                   __builtin_sqrtf((x).s6), __builtin_sqrtf((x).s7)))
#else
#define VTO_INT(x) convert_int8(x)
#define VTO_FLOAT(x) convert_float8(x)
#define VUTO_FLOAT(x) convert_float8(x)
#define VSQRT(x) sqrt(x)
#define VRSQRT(x) rsqrt(x)
#endif

#elif CLAO_LANES == 1
typedef float vfloat;
typedef int vint;
typedef uint vuint;
#define VLANE_IDS 0
#define VLOAD(a, idx) ((a)[idx])
#define VLOAD_INT(a, idx) ((a)[idx])
#define VSTORE_ROW(a, o, stride, n, v) ((a)[(o)] = (v))
#define VAS_INT(x) as_int(x)
#define VAS_UINT(x) as_uint(x)
#define VAS_FLOAT(x) as_float(x)
#if CLAO_DEVICE_GPU
#define VSEQ(x, dep) (x)        /* a SIMT lane: a chain would only serialise the loads */
#else
#define VSEQ(x, dep) CLAO_SEQ(x, dep)
#endif
#define VTO_INT(x) ((int)(x))
#define VTO_FLOAT(x) ((float)(x))
#define VUTO_FLOAT(x) ((float)(x))
#define VSQRT(x) CLAO_SQRT(x)
#define VRSQRT(x) CLAO_RSQRT(x)

#else
#error "CLAO_LANES must be 1 or 8"
#endif
#define VRCP(x) CLAO_RCP(x)     /* type-generic: a division or native_recip either way */

/* A tap's pixel, floor(x) of its continuous coordinate x, from xh = x - 1/2 through the
 * float adder (common.h's CLAO_ROUND_MAGIC), for lanes where `on` (0 elsewhere):
 * r = VPIXEL_ROUND(xh, on) holds it, VPIXEL_INDEX(r) is it as an int, VPIXEL_FLOAT(r) as a
 * float (exactly). */
#define VPIXEL_ROUND(xh, on) (((on) ? (xh) : 0.0f) + CLAO_ROUND_MAGIC)
#define VPIXEL_INDEX(r) (VAS_INT(r) - CLAO_ROUND_MAGIC_BITS)
#define VPIXEL_FLOAT(r) ((r) - CLAO_ROUND_MAGIC)

#endif
