"""Per-pixel noise of the slice methods (GTAO, VBAO, HBAO), made once on the host.

XeGTAO's noise: the pixel's index along a 64x64 Hilbert curve drives the R2 sequence,
`xi = frac(0.5 + k * (0.7548776662, 0.5698402909))`, so that any small neighbourhood holds
well-spread values (what a 3x3 denoiser averages). The seed shifts k by 288 per step.

Over the frames of a sequence each pixel's (xi_1, xi_2) is turned by the Halton point of the
frame index (a Cranley-Patterson rotation): xi_f = frac(xi + (phi_2(f), phi_3(f))), phi_b the
radical inverse in base b (van der Corput). Frame 0 adds (0, 0): the single-frame noise
exactly. phi_2 stratifies: frames 0..2^m − 1 turn xi_1 by exactly k / 2^m, so 8 accumulated
frames of GTAO at 1 slice see slice angles as stratified as GTAO's 8 slices (spacing π/8,
at another offset), and phi_3 spreads the step offsets likewise. (XeGTAO's own
spatio-temporal noise adds 288 · frame to k instead, a Kronecker sequence over frames,
which clusters: after 6 frames two of them lie 0.02 apart.) The kernels do no
trigonometry on it: the host turns xi_1 into each slice's direction (cos, sin) and uploads
the tables; kernels and twins read the same float32 values (`kernels/noise.h`).
"""
from __future__ import annotations

import math

import numpy as np

NOISE_TILE = 64                       # NOISE_TILE in noise.h
R2 = (0.75487766624669276005, 0.5698402909980532659114)


def hilbert_index(x: np.ndarray, y: np.ndarray, width: int = NOISE_TILE) -> np.ndarray:
    """XeGTAO's `HilbertIndex(x, y)` over integer arrays in [0, width)."""
    x = np.array(x, dtype=np.int64, copy=True)
    y = np.array(y, dtype=np.int64, copy=True)
    index = np.zeros(np.broadcast(x, y).shape, np.int64)
    x, y = np.broadcast_arrays(x, y)
    x, y = x.copy(), y.copy()
    level = width // 2
    while level > 0:
        rx = ((x & level) > 0).astype(np.int64)
        ry = ((y & level) > 0).astype(np.int64)
        index += level * level * ((3 * rx) ^ ry)
        flip = (ry == 0) & (rx == 1)
        x = np.where(flip, width - 1 - x, x)
        y = np.where(flip, width - 1 - y, y)
        swap = ry == 0
        x, y = np.where(swap, y, x), np.where(swap, x, y)
        level //= 2
    return index


def radical_inverse(index: int, base: int) -> float:
    """phi_base(index): the digits of `index` in `base` mirrored about the point (van der
    Corput); phi_2(1, 2, 3, ...) = 1/2, 1/4, 3/4, 1/8, ..."""
    out, scale, n = 0.0, 1.0 / base, int(index)
    while n > 0:
        n, digit = divmod(n, base)
        out += digit * scale
        scale /= base
    return out


def r2_noise(seed: int = 0, frame: int = 0) -> np.ndarray:
    """(64, 64, 2) float64 in [0, 1): (xi_1, xi_2) of pixel (i % 64, j % 64) at `frame`
    (turned by the frame's Halton (2, 3) point; frame 0 unturned)."""
    ii, jj = np.meshgrid(np.arange(NOISE_TILE), np.arange(NOISE_TILE), indexing="ij")
    k = hilbert_index(jj, ii) + 288 * (int(seed) % 65536)
    xi = 0.5 + k[..., None].astype(np.float64) * np.asarray(R2)
    xi = xi - np.floor(xi)
    if frame:
        xi = xi + np.array([radical_inverse(frame, 2), radical_inverse(frame, 3)])
        xi = xi - np.floor(xi)
    return xi


def slice_directions(slices: int, seed: int = 0, full_circle: bool = False,
                     frame: int = 0) -> np.ndarray:
    """(64, 64, slices, 2) float32: (cos psi, sin psi) of each pixel's slices.

    psi_s = span (s + xi_1) / slices with span = pi (two-sided slices: GTAO, VBAO) or 2 pi
    (one-sided directions: HBAO). psi is the azimuth about the pixel's view vector in the
    basis of `projection.view_basis`, so slices are uniform in azimuth about V.
    """
    xi1 = r2_noise(seed, frame)[..., 0]
    span = 2.0 * math.pi if full_circle else math.pi
    psi = span * (np.arange(int(slices))[None, None, :] + xi1[..., None]) / int(slices)
    return np.stack([np.cos(psi), np.sin(psi)], -1).astype(np.float32)


def step_jitter(seed: int = 0, frame: int = 0) -> np.ndarray:
    """(64, 64) float32 in [0, 1): xi_2, the pixel's offset of its taps along a slice."""
    return r2_noise(seed, frame)[..., 1].astype(np.float32)


def frame_rotation(frame: int) -> float:
    """The angle (radians) by which a technique with a fixed random rotation table (SSAO's
    noise) turns it at `frame`: 2π · phi_2(frame), so 2^m frames turn it by exactly the
    multiples of 2π / 2^m; 0 at frame 0."""
    return 2.0 * math.pi * radical_inverse(frame, 2)


def per_pixel(table: np.ndarray, height: int, width: int) -> np.ndarray:
    """The tile `table` (64, 64, ...) tiled over an image: entry [i % 64, j % 64]."""
    ii = np.arange(height)[:, None] % NOISE_TILE
    jj = np.arange(width)[None, :] % NOISE_TILE
    return np.asarray(table)[ii, jj]
