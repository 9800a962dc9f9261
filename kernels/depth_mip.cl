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
 * `depth_mip_min_level` (reduce: min) is the hierarchical-Z chain instead (Uludag 2014,
 * "Hi-Z Screen-Space Cone-Traced Reflections", GPU Pro 5; McGuire and Mara 2014): each texel
 * is the minimum (nearest) depth of the 2 x 2 block above it, and the last row / column of a
 * level also takes the odd row / column that the halving drops, so every level-k texel
 * covers its 2 x 2 block (plus the leftovers at the far edges) and the chain is a
 * conservative bound: nothing in a texel's footprint is nearer than its value. +inf only
 * where the whole footprint is background.
 *
 * `depth_mip_xegtao_level` (reduce: xegtao) is XeGTAO's prefilter (XeGTAO_DepthMIPFilter,
 * XeGTAO_PrefilterDepths16x16): each texel a weighted mean of the 2 x 2 block above it
 * (rows 2i, 2i+1 and columns 2j, 2j+1, clamped to the level), weighted towards the block's
 * farthest depth m: w = clamp01((m - d) mul + add), mul = -1/(range R'), add = (1 - range)/range
 * + 1, R' = 0.75 radius (XeGTAO's depthRangeScaleFactor), range XeGTAO's falloff range; so
 * depths within (1 - range) R' of the farthest count fully and those R' nearer not at all (a
 * foreground edge does not drag the texel forward into an occluder that is not there).
 * Background (+inf) is left out of the block (m and the mean over its finite depths); +inf
 * only where the whole block is background.
 *
 * Work (DepthMip.work): level 0 copied (8 B a pixel streamed); level k >= 1 reads level
 * k-1 once (the picks, 2 apart along a row, and the 2 x 2 blocks touch every cache line of
 * the source: strided, coherent reads, not scattered taps) and writes its own texels, 4 B
 * each; FLOPs: none for the picks (integer indexing only), 3 a texel for the minimum of a
 * 2 x 2 (the leftover row / column at the far edges not counted), 24 for XeGTAO's mean.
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

__kernel void depth_mip_min_level(__global float* chain,
                                  int src_offset, int src_width, int src_height,
                                  int dst_offset, int dst_width, int dst_height)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= dst_width || i >= dst_height) return;
    /* rows 2i .. 2i+1 (and the dropped odd row on the last one), clamped to the level */
    const int r1 = i == dst_height - 1 ? src_height - 1 : 2 * i + 1;
    const int c1 = j == dst_width - 1 ? src_width - 1 : 2 * j + 1;
    const int r0 = 2 * i < src_height - 1 ? 2 * i : src_height - 1;
    const int c0 = 2 * j < src_width - 1 ? 2 * j : src_width - 1;
    float m = INFINITY;
    for (int r = r0; r <= r1; ++r)
        for (int c = c0; c <= c1; ++c) {
            const float v = chain[src_offset + r * src_width + c];
            m = v < m ? v : m;
        }
    chain[dst_offset + i * dst_width + j] = m;
}

#define XEGTAO_SEQ(x, dep) ((x) + 0.0f * (dep))
#define XEGTAO_FINITE(d) (((d) < INFINITY) & ((d) > 0.0f))
/* m = the larger of m and d where d is geometry */
#define XEGTAO_MAX(m, d) m = (XEGTAO_FINITE(d) & ((d) > (m))) ? (d) : (m);
/* one sample's weight clamp01((m - d) mul + add) into the sums sw (weights), sd (weighted
 * depths); background weighs 0 */
#define XEGTAO_ACC(sw, sd, m, d, mul, add)                                                  \
    {                                                                                       \
        const float v_ = XEGTAO_SEQ(((m) - (d)) * (mul) + (add), sd);                       \
        const float w_ = XEGTAO_FINITE(d) ? (v_ < 0.0f ? 0.0f : (v_ > 1.0f ? 1.0f : v_))    \
                                          : 0.0f;                                           \
        sw += w_;                                                                           \
        sd += XEGTAO_FINITE(d) ? w_ * (d) : 0.0f;                                           \
    }

__kernel void depth_mip_xegtao_level(__global float* chain,
                                     int src_offset, int src_width, int src_height,
                                     int dst_offset, int dst_width, int dst_height,
                                     float mul, float add)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (j >= dst_width || i >= dst_height) return;
    const int r0 = 2 * i < src_height - 1 ? 2 * i : src_height - 1;
    const int r1 = 2 * i + 1 < src_height - 1 ? 2 * i + 1 : src_height - 1;
    const int c0 = 2 * j < src_width - 1 ? 2 * j : src_width - 1;
    const int c1 = 2 * j + 1 < src_width - 1 ? 2 * j + 1 : src_width - 1;
    /* straight-line code, each sample chained to the sums before it (XEGTAO_SEQ): four
     * independent, alike computations are what LLVM's SLP pass packs into short vectors,
     * after which PoCL's work-group vectoriser gives up on the kernel */
    const float d0 = chain[src_offset + r0 * src_width + c0];
    const float d1 = chain[src_offset + r0 * src_width + c1];
    const float d2 = chain[src_offset + r1 * src_width + c0];
    const float d3 = chain[src_offset + r1 * src_width + c1];
    float m = -INFINITY;
    XEGTAO_MAX(m, d0)
    XEGTAO_MAX(m, d1)
    XEGTAO_MAX(m, d2)
    XEGTAO_MAX(m, d3)
    float sw = 0.0f, sd = 0.0f;
    XEGTAO_ACC(sw, sd, m, d0, mul, add)
    XEGTAO_ACC(sw, sd, m, d1, mul, add)
    XEGTAO_ACC(sw, sd, m, d2, mul, add)
    XEGTAO_ACC(sw, sd, m, d3, mul, add)
    chain[dst_offset + i * dst_width + j] = sw > 0.0f ? sd / sw : INFINITY;
}
