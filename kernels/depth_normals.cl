/* depth_normals.cl — view-space face normals from a depth buffer, as a kernel of its own.
 *
 * Kernel `normals_from_depth` writes, for every pixel, the normal that depth_normals.h's
 * `depth_normal` reconstructs (see there: one-sided differences towards the nearer-depth
 * neighbour, facing the camera); background pixels (depth +inf, or not > 0) get 0, as in a
 * G-buffer. The AO kernels call the header directly; this kernel is the header's test and
 * serves a graph that wants the normals themselves.
 *
 * Work-group: any 2-D shape (launched as LOCAL_2D = 16x8); the global size is padded, so
 * the kernel bounds-checks (x = column j < width, y = row i < height). No local memory.
 * Buffers (row-major, row 0 = top): depth float[H*W] (-z, +inf at background);
 * normal float[H*W*3] (output, packed float3). Scalars: width, height, at = aspect *
 * tan(fov_y/2), t = tan(fov_y/2), shx, shy the principal point's shift (common.h).
 */
#include "depth_normals.h"

__kernel void normals_from_depth(__global const float* restrict depth,
                                 __global float* restrict normal,
                                 int width, int height, float at, float t, float shx,
                                 float shy)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int c = i * width + j;
    const float d = depth[c];
    const int fg = dn_valid(d);
    float nx, ny, nz;
    depth_normal(depth, i, j, width, height, at, t, shx, shy, fg ? d : 1.0f, &nx, &ny, &nz);
    normal[3 * c] = fg ? nx : 0.0f;
    normal[3 * c + 1] = fg ? ny : 0.0f;
    normal[3 * c + 2] = fg ? nz : 0.0f;
}
