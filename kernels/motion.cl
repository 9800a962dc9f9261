/* motion.cl — screen-space motion vectors from the previous frame's camera (the `motion`
 * port of `gbuffer.raycast`; numpy twin: clao/reference/motion.py, which `gbuffer.embree`
 * uses on the host).
 *
 * Per pixel, the view-space point p is carried into the previous frame's view space by the
 * 3x4 rows of M = V_prev · V_cur^-1 (q = M p), and p and q are projected through the
 * pinhole of docs/conventions.md to continuous pixel coordinates (x right, y down, a
 * pixel's centre at +0.5):  x = (p.x / -p.z / at + 1 - shx) W / 2,
 * y = (1 + shy - p.y / -p.z / t) H / 2 (common.h's CLAO_PROJECT; the two frames share the
 * projection, so the shift cancels in the difference up to rounding).
 * motion = (x_q - x_p, y_q - y_p) in pixels: where the point was minus where it is now.
 * Background pixels and points with -z <= BEHIND in either frame get (0, 0).
 *
 * Work-group: any 2-D shape (launched 16x8), bounds-checked; x = column j, y = row i.
 * Buffers (row-major, row 0 = top):
 *   position float[H*W*3]  view-space positions (this frame)
 *   depth    float[H*W]    -z; +inf (or not > 0) at background
 *   motion   float[H*W*2]  output (x, y) per pixel
 * Scalars: width, height, at = aspect * tan(fov_y / 2), t = tan(fov_y / 2), shx, shy (the
 * projection, common.h); m0, m1, m2 the rows of M (xyz the rotation, w the translation).
 */
#include "common.h"

#define BEHIND 1e-6f      /* BEHIND in clao/reference/motion.py */

__kernel void gbuffer_motion(__global const float* restrict position,
                             __global const float* restrict depth,
                             __global float* restrict motion,
                             int width, int height, float at, float t, float shx, float shy,
                             float4 m0, float4 m1, float4 m2)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    const float3 p = vload3(c, position);
    const float d = depth[c];
    float mx = 0.0f, my = 0.0f;
    const float3 q = (float3)(m0.x * p.x + m0.y * p.y + m0.z * p.z + m0.w,
                              m1.x * p.x + m1.y * p.y + m1.z * p.z + m1.w,
                              m2.x * p.x + m2.y * p.y + m2.z * p.z + m2.w);
    const float zp = -p.z, zq = -q.z;
    if (CLAO_FOREGROUND(d) && zp > BEHIND && zq > BEHIND) {
        const float xp = (p.x / zp / at + 1.0f - shx) * (float)width * 0.5f;
        const float yp = (1.0f + shy - p.y / zp / t) * (float)height * 0.5f;
        const float xq = (q.x / zq / at + 1.0f - shx) * (float)width * 0.5f;
        const float yq = (1.0f + shy - q.y / zq / t) * (float)height * 0.5f;
        mx = xq - xp;
        my = yq - yp;
    }
    motion[2 * c] = mx;
    motion[2 * c + 1] = my;
}
