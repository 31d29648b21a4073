"""SplitMix64: the seeded uniform draws of the Eq. 22 disturbance, the same in Python and in C.

The native twins of the FMUs (``fmus/native/splitmix64.h``) draw the disturbance's random
factors in C, where NumPy's generator does not exist, so both forms use this one small
generator (Steele, Lea and Flood, "Fast splittable pseudorandom number generators", OOPSLA
2014; the constants of Java's ``SplittableRandom``).  Its state after ``i`` draws is
``seed + i * GOLDEN``, so the ``i``-th draw is a function of ``(seed, i)`` alone: any draw
is made directly, in any order, with nothing kept between them.
"""

from __future__ import annotations

MASK = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15
"""The state's increment per draw (2^64 over the golden ratio, odd)."""


def mix64(z: int) -> int:
    """The output function: a bijection of 64-bit words that spreads every bit over all of them."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def draw_u64(seed: int, index: int) -> int:
    """The ``index``-th (0-based) 64-bit word of the generator seeded with ``seed`` (taken mod 2^64)."""
    if index < 0:
        raise ValueError(f"draw index {index} must be >= 0")
    return mix64((seed + (index + 1) * GOLDEN) & MASK)


def uniform(seed: int, index: int) -> float:
    """The ``index``-th draw as a double in [0, 1): its 53 high bits over 2^53 (exact in binary)."""
    return (draw_u64(seed, index) >> 11) * (1.0 / (1 << 53))


__all__ = ["GOLDEN", "mix64", "draw_u64", "uniform"]
