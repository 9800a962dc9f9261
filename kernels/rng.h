/* rng.h — small integer hashes and uniform floats for clao's kernels (OpenCL C 1.2).
 *
 * Stateless, counter-based randomness: hash (seed, pixel, sample) to a uint, then map the
 * uint to a float in [0, 1). Every function is pure integer arithmetic on 32-bit uints
 * (wrapping), so the same inputs give the same bits on every device, and a numpy version
 * (uint32 arrays) reproduces them exactly.
 *
 *   pcg_hash(x)      one round of PCG-RXS-M-XS 32 (Jarzynski & Olano 2020, "Hash Functions
 *                    for GPU Rendering"): good avalanche, cheap.
 *   wang_hash(x)     Thomas Wang's 32-bit integer hash.
 *   hash2/hash3      combine several words: pcg_hash(a ^ pcg_hash(b ^ ...)).
 *   u01(x)           top 24 bits as float in [0, 1): exactly representable, never 1.0.
 */
#ifndef CLAO_RNG_H
#define CLAO_RNG_H

inline uint pcg_hash(uint x) {
    uint state = x * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

inline uint wang_hash(uint x) {
    x = (x ^ 61u) ^ (x >> 16u);
    x *= 9u;
    x = x ^ (x >> 4u);
    x *= 0x27d4eb2du;
    x = x ^ (x >> 15u);
    return x;
}

inline uint hash2(uint a, uint b) { return pcg_hash(a ^ pcg_hash(b)); }

inline uint hash3(uint a, uint b, uint c) { return pcg_hash(a ^ pcg_hash(b ^ pcg_hash(c))); }

/* Uniform float in [0, 1) from the top 24 bits (2^-24 steps). */
inline float u01(uint x) { return (float)(x >> 8u) * (1.0f / 16777216.0f); }

#endif
