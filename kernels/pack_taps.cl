/* pack_taps.cl — each pixel's (depth, normal) as one float4, for the slice methods' packed
 * taps (the schedule's `taps: packed`, clao/core/schedule.py; read by horizon.h's
 * horizon_tap with TAP_PACKED = 1).
 *
 * Why: a slice tap reads the tap pixel's depth and normal (16 bytes). From the planar
 * arrays that is four scalar loads touching two to three 32-byte cache sectors at scattered
 * addresses; on a SIMT GPU, whose scattered taps are bound by the cache's sector rate, one
 * aligned 16-byte load from one sector is the cheaper tap. The values are copied, not
 * converted, so the slice kernels compute exactly what they do from the planar arrays.
 *
 * Work-items: one a pixel, global id (j, i), any 2-D work-group; the grid may be padded
 * (bounds-checked). No local memory.
 * Buffers (row-major, row 0 = top):
 *   depth   float[H*W]      -z of the view-space position; +inf at background
 *   normal  float[H*W*3]    view-space normal, packed float3
 *   taps    float[H*W*4]    out: (depth, nx, ny, nz) a pixel, 16-byte aligned
 * Work: 32 B streamed a pixel (16 read, 16 written), no taps, no FLOPs.
 */
__kernel void pack_taps(__global const float* restrict depth,
                        __global const float* restrict normal,
                        __global float4* restrict taps, int width, int height)
{
    const int j = get_global_id(0), i = get_global_id(1);
    if (j >= width || i >= height) return;
    const int k = i * width + j;
    taps[k] = (float4)(depth[k], normal[3 * k], normal[3 * k + 1], normal[3 * k + 2]);
}
