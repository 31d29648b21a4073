"""Constraint strategy of Section 5.2: the Eq. 19 clamp, the Eq. 17 ranges and the Eq. 20 hand-off.

Every function here is plain float arithmetic on SI values, so it can be checked
exhaustively (property tests) and cannot emit NaN for finite inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..params import VehicleParams


@dataclass(frozen=True)
class Window:
    """Reachable interval of one command in one control period (SI)."""

    lo: float
    hi: float

    def clamp(self, x: float) -> float:
        """Eq. 19: clip into the window (a non-finite x goes to the bound nearest zero)."""
        if not math.isfinite(x):
            x = 0.0
        return min(max(x, self.lo), self.hi)

    def at_bound(self, x: float, tol: float) -> bool:
        return x <= self.lo + tol or x >= self.hi - tol


def rate_window(prev: float, lo: float, hi: float, rate: float, dt: float) -> Window:
    """Eq. 19: ``[max(prev - rate dt, lo), min(prev + rate dt, hi)]``, position limits winning.

    A previous command outside the position range (or non-finite) still gives a
    non-empty window inside the position range.
    """
    if not math.isfinite(prev):
        prev = min(max(0.0, lo), hi)
    step = rate * dt if math.isfinite(rate) else math.inf
    a = min(max(prev - step, lo), hi)
    b = min(max(prev + step, lo), hi)
    return Window(a, b)


def effector_windows(vp: VehicleParams, prev: tuple[float, ...], dt: float, fan_active: bool,
                     fan_floor: float = 0.0) -> tuple[Window, ...]:
    """Position-and-rate windows of the eight commands (order of ``EFFECTOR_NAMES``).

    Thrusts have no rate limit (the actuator lag is not a limit); with the fan
    active its thrust starts at ``max(fan.T_idle, fan_floor)`` (N), with the fan
    inactive its thrust window is {0} and its vane is driven toward 0.  The
    aileron and elevator channels each get half the surface rate, so every mix
    of the two keeps each of the four surfaces inside its own rate limit.
    """
    e, f, s = vp.engines, vp.fan, vp.surfaces
    inf = math.inf
    if fan_active:
        wF = rate_window(prev[2], min(max(f.T_idle, fan_floor), f.T_max), f.T_max, inf, dt)
        wdF = rate_window(prev[5], -f.vane_max, f.vane_max, f.vane_rate, dt)
    else:
        wF = Window(0.0, 0.0)
        w = rate_window(prev[5], -f.vane_max, f.vane_max, f.vane_rate, dt)
        z = w.clamp(0.0)
        wdF = Window(z, z)
    return (
        rate_window(prev[0], e.T_min, e.T_max, inf, dt),
        rate_window(prev[1], e.T_min, e.T_max, inf, dt),
        wF,
        rate_window(prev[3], e.delta_min, e.delta_max, e.delta_rate, dt),
        rate_window(prev[4], e.delta_min, e.delta_max, e.delta_rate, dt),
        wdF,
        rate_window(prev[6], -s.channel_max, s.channel_max, 0.5 * s.rate, dt),
        rate_window(prev[7], -s.channel_max, s.channel_max, 0.5 * s.rate, dt),
    )


def moment_range(l_c: float, m_c: float, k_l: float, k_m: float, w_a: Window, w_e: Window
                 ) -> tuple[float, float, float, float]:
    """Eq. 17: ``(l_lo, l_hi, m_lo, m_hi)`` of the thrust-vector moments (N m).

    The surface moment ranges are the channel windows times the surface gains
    (N m / rad) at the current dynamic pressure.
    """
    ls = sorted((k_l * w_a.lo, k_l * w_a.hi))
    ms = sorted((k_m * w_e.lo, k_m * w_e.hi))
    return (l_c - ls[1], l_c - ls[0], m_c - ms[1], m_c - ms[0])


def surface_handoff(l_res: float, m_res: float, k_l: float, k_m: float, w_a: Window, w_e: Window,
                    k_eps: float) -> tuple[float, float]:
    """Eq. 20: aileron and elevator channels (rad) that produce the residual moments.

    ``delta = M k / (k^2 + k_eps^2)`` equals ``M / k`` wherever the surfaces
    have authority and goes smoothly to 0 as V -> 0 (no division by zero); the
    result is clipped into the channel windows.
    """
    da = l_res * k_l / (k_l * k_l + k_eps * k_eps)
    de = m_res * k_m / (k_m * k_m + k_eps * k_eps)
    return w_a.clamp(da), w_e.clamp(de)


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
        T = T_F_measured if math.isfinite(T_F_measured) else 0.0
        if not enabled:
            self.active, self.held = False, 0.0
            return False
        if needed and not self.active:
            self.held = self.hold
        if self.held > 0.0:
            self.held = max(self.held - dt, 0.0)
            self.active = True
        elif self.active:
            self.active = T >= self.off
        else:
            self.active = T >= self.on
        return self.active


__all__ = ["Window", "rate_window", "effector_windows", "moment_range", "surface_handoff", "FanSwitch"]
