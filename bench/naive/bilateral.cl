/* bench/naive/bilateral.cl — the yardstick for kernels/bilateral.cl: the same depth-aware
 * Gaussian pass, written the plain way, with no tuning for any vectoriser: a runtime radius,
 * branches and `continue`, OpenCL builtins (isfinite, fabs).
 *
 * Same buffers and results as kernels/bilateral.cl (see its header), except that `radius`
 * and `along_x` are kernel arguments. Any 2-D work-group; the grid may be padded. */

__kernel void bilateral_naive(__global const float* src,
                              __global const float* depth,
                              __constant float* weights,
                              __global float* out,
                              int width, int height, float depth_threshold,
                              int radius, int along_x)
{
    int j = get_global_id(0);
    int i = get_global_id(1);
    if (j >= width || i >= height) return;
    int c = i * width + j;
    float vc = src[c];
    float dc = depth[c];
    if (!(dc < INFINITY) || !(dc > 0.0f)) { out[c] = vc; return; }
    float base = isfinite(vc) ? vc : 0.0f;
    float sum = 0.0f, wsum = 0.0f;
    for (int k = -radius; k <= radius; ++k) {
        int ti = along_x ? i : i + k;
        int tj = along_x ? j + k : j;
        if (ti < 0 || ti >= height || tj < 0 || tj >= width) continue;
        float v = src[ti * width + tj];
        float d = depth[ti * width + tj];
        if (!isfinite(v) || !(d < INFINITY) || !(d > 0.0f)) continue;
        if (!(fabs(d - dc) <= depth_threshold * dc)) continue;
        float w = weights[abs(k)];
        sum += w * (v - base);
        wsum += w;
    }
    out[c] = wsum > 0.0f ? base + sum / wsum : vc;
}
