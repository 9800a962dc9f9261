/* depth_mip.cl — one level of a depth MIP chain (stage `filter.depth_mip`), as SAO builds it.
 *
 * Level k+1 texel (i, j) (row i, column j) is one texel of level k, picked on a rotated grid
 * (McGuire, Mara and Luebke 2012, "Scalable Ambient Obscurance", section 2.2):
 *     level_{k+1}[i][j] = level_k[min(2i + (j & 1), H_k - 1)][min(2j + (i & 1), W_k - 1)]
 * Picking, not averaging: a mean of depths across an edge is a surface that isn't there
 * (it invents occluders), and the rotated grid avoids a directional bias. Background (+inf)
 * stays +inf where it is picked. (SAO's shader works in OpenGL's bottom-up rows; the
 * pattern here is the same one in clao's top-down rows.) Level 0 is the depth itself,
 * copied by the host; the host launches this kernel once per further level.
 *
 * Work-group: any 2-D shape (launched as LOCAL_2D = 16x8); the global size is padded to it,
 * so the kernel bounds-checks (x = column j < dst_width, y = row i < dst_height). No local
 * memory, no OpenCL builtins (PoCL-vectoriser friendly: straight-line integer code).
 *
 * Buffer: chain float[sum of level sizes]: the levels packed one after another, each
 * row-major (row 0 = top), level k of size max(1, H >> k) x max(1, W >> k). The kernel
 * reads the level at src_offset (src_width x src_height) and writes the one at dst_offset
 * (dst_width x dst_height); the two ranges are disjoint.
 *
 * Work (DepthMip.work): level 0 copied (8 B a pixel streamed); every texel of levels
 * 1..LEVELS-1 is one picked tap (4 B) and one 4 B write; no FLOPs (integer indexing only).
 */

__kernel void depth_mip_level(__global float* chain,
                              int src_offset, int src_width, int src_height,
                              int dst_offset, int dst_width, int dst_height)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= dst_width || i >= dst_height) return;
    const int si0 = 2 * i + (j & 1), sj0 = 2 * j + (i & 1);
    const int si = si0 < src_height - 1 ? si0 : src_height - 1;
    const int sj = sj0 < src_width - 1 ? sj0 : src_width - 1;
    chain[dst_offset + i * dst_width + j] = chain[src_offset + si * src_width + sj];
}
