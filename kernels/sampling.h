/* sampling.h — low-discrepancy hemisphere directions, decorrelated per pixel (OpenCL C 1.2).
 *
 * Points: the 2-D Sobol (0,2)-sequence, Owen-scrambled per pixel with Burley's hash-based
 * nested uniform scramble ("Practical Hash-based Owen Scrambling", JCGT 2020), the index
 * shuffled the same way. Any prefix of N points keeps the Sobol stratification, so sample
 * counts need not be powers of two, and batches [begin, begin+count) concatenate to exactly
 * the points a single pass would use. `clao/reference/sampling.py` is the bit-exact numpy twin.
 *
 * Mapping: cosine-weighted (Malley) or uniform hemisphere, in a frame where z is the normal;
 * the angle's cosine and sine by polynomials (within 1e-6 of the twin's float64 ones).
 * No work-group assumptions; pure functions.
 */
#ifndef CLAO_SAMPLING_H
#define CLAO_SAMPLING_H

inline uint reverse_bits32(uint x) {
    x = ((x >> 1) & 0x55555555u) | ((x & 0x55555555u) << 1);
    x = ((x >> 2) & 0x33333333u) | ((x & 0x33333333u) << 2);
    x = ((x >> 4) & 0x0F0F0F0Fu) | ((x & 0x0F0F0F0Fu) << 4);
    x = ((x >> 8) & 0x00FF00FFu) | ((x & 0x00FF00FFu) << 8);
    return (x >> 16) | (x << 16);
}

/* A 32-bit integer hash (Wellons' lowbias32): decorrelates pixel and seed. */
inline uint hash_u32(uint x) {
    x ^= x >> 16; x *= 0x7feb352du;
    x ^= x >> 15; x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

inline uint hash_combine(uint seed, uint v) {
    return hash_u32(seed ^ (v + 0x9e3779b9u + (seed << 6) + (seed >> 2)));
}

inline uint laine_karras_permutation(uint x, uint seed) {
    x += seed;
    x ^= x * 0x6c50b47cu;
    x ^= x * 0xb82f1e52u;
    x ^= x * 0xc7afe638u;
    x ^= x * 0x8d22f6e6u;
    return x;
}

inline uint nested_uniform_scramble(uint x, uint seed) {
    return reverse_bits32(laine_karras_permutation(reverse_bits32(x), seed));
}

/* Second Sobol dimension (primitive polynomial x + 1): direction numbers v_k = v_{k-1} ^
 * (v_{k-1} >> 1), v_0 = 2^31, i.e. v_k = 2^31 (1 + x)^k with >> 1 as multiplication by x.
 * So the point is reverse_bits(B(1 + y)), B the polynomial of i's bits: a Taylor shift by 1
 * over GF(2), done in five steps ((1 + y)^(2^j) = 1 + y^(2^j): each half of a block picks
 * up the half above it). Bit-exact with the direction-number loop, without its 32
 * data-dependent branches. */
inline uint sobol_dim1(uint i) {
    i ^= (i >> 16) & 0x0000FFFFu;
    i ^= (i >> 8) & 0x00FF00FFu;
    i ^= (i >> 4) & 0x0F0F0F0Fu;
    i ^= (i >> 2) & 0x33333333u;
    i ^= (i >> 1) & 0x55555555u;
    return reverse_bits32(i);
}

inline float u32_to_unit(uint x) { return (float)(x >> 8) * (1.0f / 16777216.0f); }

/* Point `index` of the pixel's scrambled sequence, in [0,1)^2. */
inline float2 sobol_owen_2d(uint index, uint pixel_seed) {
    uint i = nested_uniform_scramble(index, hash_combine(pixel_seed, 0x5bd1e995u));
    /* first dimension reverse_bits32(i), scrambled: the two inner reversals cancel */
    uint x = reverse_bits32(laine_karras_permutation(i, hash_combine(pixel_seed, 1u)));
    uint y = nested_uniform_scramble(sobol_dim1(i), hash_combine(pixel_seed, 2u));
    return (float2)(u32_to_unit(x), u32_to_unit(y));
}

/* (cos 2 pi u, sin 2 pi u) for u in [0, 1), without builtins (PoCL leaves cos / sin out of
 * line): nearest quarter turn, then minimax polynomials on [-pi/4, pi/4]; |error| < 1e-6. */
inline float2 cos_sin_2pi(float u) {
    const float q = u * 4.0f;
    const int k = (int)(q + 0.5f);
    const float x = (q - (float)k) * 1.57079632679489662f;
    const float x2 = x * x;
    const float s = x * (1.0f + x2 * (-1.6666667e-1f + x2 * (8.3333310e-3f + x2 * -1.9840874e-4f)));
    const float c = 1.0f + x2 * (-0.5f + x2 * (4.1666638e-2f + x2 * (-1.3888378e-3f +
                                                                     x2 * 2.4760495e-5f)));
    const int m = k & 3;
    return (float2)(m == 0 ? c : (m == 1 ? -s : (m == 2 ? -c : s)),
                    m == 0 ? s : (m == 1 ? c : (m == 2 ? -s : -c)));
}

/* Direction in the local frame (z = normal). */
inline float3 hemisphere_cosine(float2 u) {
    const float r = sqrt(u.x);
    const float2 cs = cos_sin_2pi(u.y);
    return (float3)(r * cs.x, r * cs.y, sqrt(fmax(1.0f - u.x, 0.0f)));
}

inline float3 hemisphere_uniform(float2 u) {
    const float z = 1.0f - u.x;                 /* (0, 1]: never exactly tangent */
    const float r = sqrt(fmax(1.0f - z * z, 0.0f));
    const float2 cs = cos_sin_2pi(u.y);
    return (float3)(r * cs.x, r * cs.y, z);
}

#endif
