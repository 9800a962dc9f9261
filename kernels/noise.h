/* noise.h — per-pixel noise of the slice methods (GTAO, VBAO, HBAO), read from tables.
 *
 * The host (clao/reference/noise.py, its twin) makes a 64x64 tile of XeGTAO's
 * Hilbert-curve R2 noise and turns it into
 *   dirs    float[64*64*SLICES*2]  (cos psi, sin psi) of each slice, pixel-major:
 *                                  [((i % 64) * 64 + j % 64) * SLICES + s] * 2
 *   jitter  float[64*64]           the tap offset xi_2 in [0, 1) of pixel (i % 64, j % 64)
 * so kernels do no trigonometry and kernel and twin read identical float32 values.
 */
#ifndef CLAO_NOISE_H
#define CLAO_NOISE_H

#define NOISE_TILE 64

/* Index of pixel (i, j) in the 64x64 noise tile (a macro: see projection.h). */
#define NOISE_INDEX(i, j) (((i) & (NOISE_TILE - 1)) * NOISE_TILE + ((j) & (NOISE_TILE - 1)))

#endif
