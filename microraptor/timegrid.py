"""The fixed communication grid in integer nanoseconds, and the exact step to each of its points.

A grid point is ``t_k = (t0_ns + k * step_ns) / 1e9``, the double nearest to the decimal
time (the integers are exact, the one division rounds once).  The step handed to a unit at
``t_k`` is not ``step_ns / 1e9``: with that, ``fl(t_k + h)`` misses ``t_{k+1}`` by a rounding
unit at about one step in three, and the last step of a run can end one unit past its stop
time, which FMI 2.0 (section 2.1.6) makes an error for the FMU.  It is the ``h`` for which
``fl(t_k + h)`` is ``t_{k+1}`` exactly, so every unit, at every step multiple, lands on the
grid point that the next step starts from and the last step on the stop time itself.

The co-simulation master and :class:`microraptor.closed_loop.ReferenceLoop` both take their
steps from :func:`communication_step`, so the two hand the units the same ``(t, h)`` pairs.
"""

from __future__ import annotations

import math

NS_PER_S = 1_000_000_000
MAX_ULP_MOVES = 64
"""Most rounding units :func:`exact_step` moves ``h`` from ``fl(t_next - t)`` (it needs at most one)."""


def grid_time(ns: int) -> float:
    """A grid time (s) from integer nanoseconds: the double nearest to ``ns * 1e-9``."""
    return ns / NS_PER_S


def exact_step(t: float, t_next: float) -> float:
    """The step ``h > 0`` (s), nearest to ``t_next - t``, for which ``t + h`` rounds to ``t_next`` exactly.

    ``fl(t_next - t)`` is exact, and so already the answer, whenever ``t_next <= 2 t``
    (Sterbenz) or ``t = 0``; otherwise ``h`` is moved by rounding units until it fits.

    Raises
    ------
    ValueError
        ``t_next`` is not after ``t``, or no double ``h`` lands on ``t_next`` (possible only
        for a grid that starts before zero, with ``t`` far larger in magnitude than ``t_next``).
    """
    h = t_next - t
    if t + h == t_next and h > 0.0:
        return h
    if not (t_next > t and math.isfinite(h)):
        raise ValueError(f"the grid point t = {t!r} s is not followed by the later point {t_next!r} s")
    for _ in range(MAX_ULP_MOVES):
        h = math.nextafter(h, math.inf if t + h < t_next else -math.inf)
        if t + h == t_next and h > 0.0:
            return h
    raise ValueError(f"no step h makes t + h round to the grid point {t_next!r} s from t = {t!r} s")


def communication_step(t_ns: int, next_ns: int) -> tuple[float, float]:
    """The communication point ``t`` (s) and the exact step ``h`` (s) from ``t_ns`` to ``next_ns`` (ns).

    ``t == grid_time(t_ns)`` and ``t + h == grid_time(next_ns)`` in floating point.
    """
    t = t_ns / NS_PER_S
    return t, exact_step(t, next_ns / NS_PER_S)


__all__ = ["NS_PER_S", "communication_step", "exact_step", "grid_time"]
