"""Numpy twin of kernels/sampling.h: the same Owen-scrambled Sobol points, bit for bit, and
the same hemisphere mappings (in float64), for the host reference and for tests."""
from __future__ import annotations

import numpy as np

from .common import onb_frisvad  # noqa: F401  (re-exported for the RT references)

U32 = np.uint32


def reverse_bits32(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=U32)
    x = ((x >> U32(1)) & U32(0x55555555)) | ((x & U32(0x55555555)) << U32(1))
    x = ((x >> U32(2)) & U32(0x33333333)) | ((x & U32(0x33333333)) << U32(2))
    x = ((x >> U32(4)) & U32(0x0F0F0F0F)) | ((x & U32(0x0F0F0F0F)) << U32(4))
    x = ((x >> U32(8)) & U32(0x00FF00FF)) | ((x & U32(0x00FF00FF)) << U32(8))
    return (x >> U32(16)) | (x << U32(16))


def hash_u32(x):
    x = np.asarray(x, dtype=U32)
    x = x ^ (x >> U32(16))
    x = x * U32(0x7FEB352D)
    x = x ^ (x >> U32(15))
    x = x * U32(0x846CA68B)
    return x ^ (x >> U32(16))


def hash_combine(seed, v):
    seed = np.asarray(seed, dtype=U32)
    v = np.asarray(v, dtype=U32)
    return hash_u32(seed ^ (v + U32(0x9E3779B9) + (seed << U32(6)) + (seed >> U32(2))))


def laine_karras_permutation(x, seed):
    x = np.asarray(x, dtype=U32) + np.asarray(seed, dtype=U32)
    x = x ^ (x * U32(0x6C50B47C))
    x = x ^ (x * U32(0xB82F1E52))
    x = x ^ (x * U32(0xC7AFE638))
    x = x ^ (x * U32(0x8D22F6E6))
    return x


def nested_uniform_scramble(x, seed):
    return reverse_bits32(laine_karras_permutation(reverse_bits32(x), seed))


def sobol_dim1(i):
    i = np.array(i, dtype=U32, copy=True)
    r = np.zeros_like(i)
    v = U32(0x80000000)
    for _ in range(32):
        r ^= np.where(i & U32(1), v, U32(0)).astype(U32)
        i >>= U32(1)
        v = U32(v ^ (v >> U32(1)))
    return r


def u32_to_unit(x) -> np.ndarray:
    return (np.asarray(x, dtype=U32) >> U32(8)).astype(np.float64) * (1.0 / 16777216.0)


def sobol_owen_2d(index, pixel_seed):
    """Points `index` of each pixel's scrambled sequence, (..., 2) float64 in [0, 1)."""
    with np.errstate(over="ignore"):
        i = nested_uniform_scramble(index, hash_combine(pixel_seed, 0x5BD1E995))
        x = nested_uniform_scramble(reverse_bits32(i), hash_combine(pixel_seed, 1))
        y = nested_uniform_scramble(sobol_dim1(i), hash_combine(pixel_seed, 2))
    return np.stack([u32_to_unit(x), u32_to_unit(y)], axis=-1)


def pixel_seeds(n_pixels: int, seed: int) -> np.ndarray:
    """The per-pixel scramble seeds the kernels use: hash_combine(hash(seed), pixel)."""
    with np.errstate(over="ignore"):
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
