/* SplitMix64: the seeded uniform draws of the Eq. 22 disturbance, the C form of
 * microraptor/splitmix64.py (tested equal on a million draws).  The i-th draw is a
 * function of (seed, i) alone: the state after i draws is seed + i * GOLDEN. */
#ifndef MICRORAPTOR_SPLITMIX64_H
#define MICRORAPTOR_SPLITMIX64_H

#include <stdint.h>

#define SPLITMIX64_GOLDEN UINT64_C(0x9E3779B97F4A7C15)

static inline uint64_t splitmix64_mix(uint64_t z) {
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

/* The index-th (0-based) 64-bit word of the generator seeded with seed. */
static inline uint64_t splitmix64_draw(uint64_t seed, uint64_t index) {
    return splitmix64_mix(seed + (index + 1) * SPLITMIX64_GOLDEN);
}

/* The index-th draw as a double in [0, 1): its 53 high bits over 2^53. */
static inline double splitmix64_uniform(uint64_t seed, uint64_t index) {
    return (double)(splitmix64_draw(seed, index) >> 11) * (1.0 / 9007199254740992.0);
}

#endif
