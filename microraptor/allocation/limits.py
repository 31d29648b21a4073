"""Constraint strategy of Section 5.2: the Eq. 19 clamp, the Eq. 17 ranges and the Eq. 20 hand-off.

Every function here is arithmetic on SI values in the :mod:`~microraptor.ops` names, so the
same code runs on floats (checked exhaustively by property tests; no NaN for finite inputs)
and builds the allocation cycle's CasADi graph (:mod:`.cycle`).  A flag (fan active, enabled)
is a bool on floats and a 0/1 expression on symbols.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..ops import MATH
from ..params import VehicleParams


def finite_or(x: Any, default: Any, ops: Any = MATH) -> Any:
    """``x`` where it is finite, else ``default`` (a NaN fails the comparison too)."""
    return ops.if_else(ops.fabs(x) < math.inf, x, default)


@dataclass(frozen=True)
class Window:
    """Reachable interval of one command in one control period (SI)."""

    lo: Any
    hi: Any

    def clamp(self, x: Any, ops: Any = MATH) -> Any:
        """Eq. 19: clip into the window (a non-finite x goes to the bound nearest zero)."""
        return ops.fmin(ops.fmax(finite_or(x, 0.0, ops), self.lo), self.hi)

    def at_bound(self, x: Any, tol: Any, ops: Any = MATH) -> Any:
        return ops.or_(x <= self.lo + tol, x >= self.hi - tol)


def rate_window(prev: Any, lo: Any, hi: Any, rate: Any, dt: Any, ops: Any = MATH) -> Window:
    """Eq. 19: ``[max(prev - rate dt, lo), min(prev + rate dt, hi)]``, position limits winning.

    A previous command outside the position range (or non-finite) still gives a
    non-empty window inside the position range.  ``rate`` may be infinite (no rate limit).
    """
    prev = finite_or(prev, ops.fmin(ops.fmax(0.0, lo), hi), ops)
    step = rate * dt
    a = ops.fmin(ops.fmax(prev - step, lo), hi)
    b = ops.fmin(ops.fmax(prev + step, lo), hi)
    return Window(a, b)


def effector_windows(vp: VehicleParams, prev: tuple[Any, ...], dt: Any, fan_active: Any,
                     fan_floor: Any = 0.0, ops: Any = MATH) -> tuple[Window, ...]:
    """Position-and-rate windows of the eight commands (order of ``EFFECTOR_NAMES``).

    Thrusts have no rate limit (the actuator lag is not a limit); with the fan
    active its thrust starts at ``max(fan.T_idle, fan_floor)`` (N), with the fan
    inactive its thrust window is {0} and its vane is driven toward 0.  The
    aileron and elevator channels each get half the surface rate, so every mix
    of the two keeps each of the four surfaces inside its own rate limit.
    """
    e, f, s = vp.engines, vp.fan, vp.surfaces
    inf = math.inf
    vane = rate_window(prev[5], -f.vane_max, f.vane_max, f.vane_rate, dt, ops)
    fan = rate_window(prev[2], ops.fmin(ops.fmax(f.T_idle, fan_floor), f.T_max), f.T_max, inf, dt, ops)
    z = vane.clamp(0.0, ops)  # fan inactive: its thrust window is {0}, its vane goes toward 0
    wF = Window(ops.if_else(fan_active, fan.lo, 0.0), ops.if_else(fan_active, fan.hi, 0.0))
    wdF = Window(ops.if_else(fan_active, vane.lo, z), ops.if_else(fan_active, vane.hi, z))
    return (
        rate_window(prev[0], e.T_min, e.T_max, inf, dt, ops),
        rate_window(prev[1], e.T_min, e.T_max, inf, dt, ops),
        wF,
        rate_window(prev[3], e.delta_min, e.delta_max, e.delta_rate, dt, ops),
        rate_window(prev[4], e.delta_min, e.delta_max, e.delta_rate, dt, ops),
        wdF,
        rate_window(prev[6], -s.channel_max, s.channel_max, 0.5 * s.rate, dt, ops),
        rate_window(prev[7], -s.channel_max, s.channel_max, 0.5 * s.rate, dt, ops),
    )


def moment_range(l_c: Any, m_c: Any, k_l: Any, k_m: Any, w_a: Window, w_e: Window, ops: Any = MATH
                 ) -> tuple[Any, Any, Any, Any]:
    """Eq. 17: ``(l_lo, l_hi, m_lo, m_hi)`` of the thrust-vector moments (N m).

    The surface moment ranges are the channel windows times the surface gains
    (N m / rad) at the current dynamic pressure.
    """
    la, lb = k_l * w_a.lo, k_l * w_a.hi
    ma, mb = k_m * w_e.lo, k_m * w_e.hi
    return (l_c - ops.fmax(la, lb), l_c - ops.fmin(la, lb), m_c - ops.fmax(ma, mb), m_c - ops.fmin(ma, mb))


def surface_handoff(l_res: Any, m_res: Any, k_l: Any, k_m: Any, w_a: Window, w_e: Window,
                    k_eps: Any, ops: Any = MATH) -> tuple[Any, Any]:
    """Eq. 20: aileron and elevator channels (rad) that produce the residual moments.

    ``delta = M k / (k^2 + k_eps^2)`` equals ``M / k`` wherever the surfaces
    have authority and goes smoothly to 0 as V -> 0 (no division by zero); the
    result is clipped into the channel windows.
    """
    da = l_res * k_l / (k_l * k_l + k_eps * k_eps)
    de = m_res * k_m / (k_m * k_m + k_eps * k_eps)
    return w_a.clamp(da, ops), w_e.clamp(de, ops)


def fan_switch(active: Any, held: Any, enabled: Any, T_F_measured: Any, needed: Any, dt: Any,
               on: Any, off: Any, hold: Any, ops: Any = MATH) -> tuple[Any, Any]:
    """:class:`FanSwitch`'s rule: ``(active, held)`` after one cycle from ``(active, held)`` before."""
    T = finite_or(T_F_measured, 0.0, ops)
    held = ops.if_else(ops.and_(needed, ops.not_(active)), hold, held)
    holding = held > 0.0
    now = ops.if_else(holding, True, ops.if_else(active, T >= off, T >= on))
    held = ops.if_else(holding, ops.fmax(held - dt, 0.0), held)
    return ops.if_else(enabled, now, False), ops.if_else(enabled, held, 0.0)


@dataclass
class FanSwitch:
    """Hysteretic choice between the Eq. 14 (fan on) and Eq. 15 (fan off) models.

    Active once the fan is enabled and its measured thrust reaches ``on`` (N), or as soon as
    the allocation needs it: the engines alone (Eq. 15) missed the last cycle's demand.  A fan
    idling at zero thrust so re-engages from rest, and the engagement holds for ``hold`` (s)
    while its thrust builds up.  Inactive as soon as it is disabled, or once its thrust is
    below ``off`` (N) after the hold.
    """

    on: float
    off: float
    hold: float = 0.0
    active: bool = False
    held: float = 0.0  # s of the engagement hold still to run

    def update(self, enabled: bool, T_F_measured: float, needed: bool = False, dt: float = 0.0) -> bool:
        active, self.held = fan_switch(self.active, self.held, enabled, T_F_measured, needed, dt,
                                       self.on, self.off, self.hold)
        self.active = bool(active)
        return self.active


__all__ = ["Window", "finite_or", "rate_window", "effector_windows", "moment_range", "surface_handoff", "fan_switch",
           "FanSwitch"]
