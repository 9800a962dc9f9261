"""Numpy twin of kernels/sampling.h: the same Owen-scrambled Sobol points, bit for bit, and
the same hemisphere mappings (in float64), for the host reference and for tests.

The 32-bit integer steps are written once, in the `*_64` functions below: unsigned 32-bit
values held in uint64 (so a product is reduced mod 2^32 by `& M32`, as numba computes it;
numpy's uint32 wrap-around would give the same bits), in the subset of Python that numba
compiles as well as numpy runs: operators on np.uint64 values and module constants, no
dtype conversions, no numpy calls. `clao.jit.rtao_embree` compiles these very functions for
`ao.rtao_embree`'s rays (numba.extending.register_jitable), so the host reference and this
twin share one text. The public functions (`hash_u32`, `sobol_owen_2d`, ...) take and give
uint32 arrays, as sampling.h's buffers do.
"""
from __future__ import annotations

import numpy as np

from .common import onb_frisvad  # noqa: F401  (re-exported for the RT references)

U32 = np.uint32
U64 = np.uint64
M32 = U64(0xFFFFFFFF)
UNIT_24 = 1.0 / 16777216.0                 # a 24-bit fraction: exact in float32


# ---- the integer steps, numpy and numba alike (uint64 values below 2^32) ---------------
def reverse_bits32_64(x):
    x = ((x >> U64(1)) & U64(0x55555555)) | ((x & U64(0x55555555)) << U64(1))
    x = ((x >> U64(2)) & U64(0x33333333)) | ((x & U64(0x33333333)) << U64(2))
    x = ((x >> U64(4)) & U64(0x0F0F0F0F)) | ((x & U64(0x0F0F0F0F)) << U64(4))
    x = ((x >> U64(8)) & U64(0x00FF00FF)) | ((x & U64(0x00FF00FF)) << U64(8))
    return ((x >> U64(16)) | (x << U64(16))) & M32


def hash_u32_64(x):
    """sampling.h `hash_u32` (a 32-bit integer hash, two multiply-xorshift rounds)."""
    x = x ^ (x >> U64(16))
    x = (x * U64(0x7FEB352D)) & M32
    x = x ^ (x >> U64(15))
    x = (x * U64(0x846CA68B)) & M32
    return x ^ (x >> U64(16))


def hash_combine_64(seed, v):
    return hash_u32_64(seed ^ ((v + U64(0x9E3779B9) + ((seed << U64(6)) & M32)
                                + (seed >> U64(2))) & M32))


def laine_karras_64(x, seed):
    """sampling.h `laine_karras_permutation` (Laine and Karras 2011, as improved by Burley
    2020, "Practical Hash-based Owen Scrambling")."""
    x = (x + seed) & M32
    x = x ^ ((x * U64(0x6C50B47C)) & M32)
    x = x ^ ((x * U64(0xB82F1E52)) & M32)
    x = x ^ ((x * U64(0xC7AFE638)) & M32)
    x = x ^ ((x * U64(0x8D22F6E6)) & M32)
    return x


def superset_parity_64(x):
    """reverse_bits32(sobol_dim1(i)) in five steps instead of sampling.h's 32: bit k of the
    result is the XOR of the bits j of x whose 5-bit position j has every bit of k (the
    zeta transform over subsets). Sobol's dimension 1 matrix is the Pascal matrix mod 2,
    and by Lucas's theorem this is exactly it (tests/test_rtao_embree.py checks)."""
    x = x ^ ((x & U64(0xAAAAAAAA)) >> U64(1))
    x = x ^ ((x & U64(0xCCCCCCCC)) >> U64(2))
    x = x ^ ((x & U64(0xF0F0F0F0)) >> U64(4))
    x = x ^ ((x & U64(0xFF00FF00)) >> U64(8))
    x = x ^ ((x & U64(0xFFFF0000)) >> U64(16))
    return x


def scramble_seeds_64(pixel_seed):
    """The three scramble seeds of a pixel's points (index, x, y), as sobol_owen_2d takes
    them from its per-pixel seed."""
    return (hash_combine_64(pixel_seed, U64(0x5BD1E995)), hash_combine_64(pixel_seed, U64(1)),
            hash_combine_64(pixel_seed, U64(2)))


def sobol_owen_point_64(index, seed_i, seed_x, seed_y):
    """sampling.h `sobol_owen_2d` of point `index`, given the pixel's three scramble seeds
    (`scramble_seeds_64`): (u0, u1) float64, 24-bit fractions. Reversals that cancel are
    left out: nested_uniform_scramble(reverse_bits(i), s) is reverse(LK(i, s)), and
    reverse(sobol_dim1(i)) is superset_parity(i)."""
    i = reverse_bits32_64(laine_karras_64(reverse_bits32_64(index), seed_i))
    x = reverse_bits32_64(laine_karras_64(i, seed_x))
    y = reverse_bits32_64(laine_karras_64(superset_parity_64(i), seed_y))
    return (x >> U64(8)) * UNIT_24, (y >> U64(8)) * UNIT_24


# ---- sampling.h's functions on uint32 arrays ------------------------------------------
def _u64(x):
    return np.asarray(x, dtype=U32).astype(U64)


def reverse_bits32(x: np.ndarray) -> np.ndarray:
    return reverse_bits32_64(_u64(x)).astype(U32)


def hash_u32(x):
    return hash_u32_64(_u64(x)).astype(U32)


def hash_combine(seed, v):
    return hash_combine_64(_u64(seed), _u64(v)).astype(U32)


def laine_karras_permutation(x, seed):
    return laine_karras_64(_u64(x), _u64(seed)).astype(U32)


def nested_uniform_scramble(x, seed):
    return reverse_bits32(laine_karras_permutation(reverse_bits32(x), seed))


def sobol_dim1(i):
    """Sobol's second dimension as sampling.h computes it: 32 steps of the direction
    numbers v_k = v_{k-1} ^ (v_{k-1} >> 1)."""
    i = np.array(i, dtype=U32, copy=True)
    r = np.zeros_like(i)
    v = U32(0x80000000)
    for _ in range(32):
        r ^= np.where(i & U32(1), v, U32(0)).astype(U32)
        i >>= U32(1)
        v = U32(v ^ (v >> U32(1)))
    return r


def u32_to_unit(x) -> np.ndarray:
    return (np.asarray(x, dtype=U32) >> U32(8)).astype(np.float64) * UNIT_24


def sobol_owen_2d(index, pixel_seed):
    """Points `index` of each pixel's scrambled sequence, (..., 2) float64 in [0, 1), as
    sampling.h composes them (its own steps; `sobol_owen_point_64` is the shortened form
    the host reference runs, checked against this)."""
    i = nested_uniform_scramble(index, hash_combine(pixel_seed, 0x5BD1E995))
    x = nested_uniform_scramble(reverse_bits32(i), hash_combine(pixel_seed, 1))
    y = nested_uniform_scramble(sobol_dim1(i), hash_combine(pixel_seed, 2))
    return np.stack([u32_to_unit(x), u32_to_unit(y)], axis=-1)


def pixel_seeds(n_pixels: int, seed: int) -> np.ndarray:
    """The per-pixel scramble seeds the kernels use: hash_combine(hash(seed), pixel)."""
    return hash_combine(hash_u32(U32(seed & 0xFFFFFFFF)), np.arange(n_pixels, dtype=U32))


def hemisphere_cosine(u: np.ndarray) -> np.ndarray:
    r = np.sqrt(u[..., 0])
    phi = 2.0 * np.pi * u[..., 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(1 - u[..., 0], 0))], -1)


def hemisphere_uniform(u: np.ndarray) -> np.ndarray:
    z = 1.0 - u[..., 0]
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = 2.0 * np.pi * u[..., 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)


def reflect_below_geometric(omega: np.ndarray, n_g: np.ndarray) -> np.ndarray:
    """The convention (docs/conventions.md) for directions sampled about the shading normal: one below the
    hit triangle's plane (n_g·ω < 0; n_g its unit face normal turned to the camera side)
    is reflected into it, ω − 2(n_g·ω) n_g; the others are kept. (..., 3) float64."""
    omega = np.asarray(omega, np.float64)
    n_g = np.asarray(n_g, np.float64)
    d = (omega * n_g).sum(-1, keepdims=True)
    return np.where(d < 0, omega - 2.0 * d * n_g, omega)
