"""Typed records of the allocation problems and results (SI units throughout).

Frames: demands ``Vdot_des, chidot_des, gammadot_des`` refer to the flight-path
frame (Eq. 1-2); forces ``Tx, Ty, Tz`` and moments ``l, m, n`` are body FRD axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

EFFECTOR_NAMES = ("T_L", "T_R", "T_F", "delta_L", "delta_R", "delta_F", "delta_a", "delta_e")


@dataclass(frozen=True)
class TranslationalDemand:
    """Stage-1 input from the translational dynamics loop (Eq. 1).

    Vdot_des in m/s^2, chidot_des and gammadot_des in rad/s, in the measured
    flight-path frame.  Optionally the same demand as NED acceleration
    ``a_ned`` (m/s^2, gravity excluded) with the frame ``(gamma_k, chi_k)``
    (rad) the controller builds its attitude command on: then Eq. 2's left-hand
    side is ``L_kg(gamma_k, chi_k) a_ned``, exact at every speed (the robust reading
    of docs/readings.md, section 4), and stage 1 works in that frame.
    """

    Vdot_des: float
    chidot_des: float
    gammadot_des: float
    a_ned: tuple[float, float, float] | None = None
    gamma_k: float | None = None
    chi_k: float | None = None

    def frame(self, gamma: float, chi: float) -> tuple[float, float]:
        """(gamma, chi) of the frame stage 1 works in (the measured one unless given)."""
        if self.a_ned is None or self.gamma_k is None or self.chi_k is None:
            return gamma, chi
        return self.gamma_k, self.chi_k

    def a_k(self, V: float, gamma: float, chi: float) -> tuple[float, float, float]:
        """Eq. 2's left-hand side ``[Vdot, V chidot cos(gamma), -V gammadot]`` (m/s^2) in :meth:`frame`."""
        if self.a_ned is None or self.gamma_k is None or self.chi_k is None:
            return (self.Vdot_des, V * self.chidot_des * math.cos(gamma), -V * self.gammadot_des)
        from ..frames import L_kg, matvec

        return matvec(L_kg(self.gamma_k, self.chi_k), self.a_ned)


@dataclass(frozen=True)
class MomentDemand:
    """Stage-2 input from the rotational dynamics loop (Eq. 4): l_c, m_c, n_c in N m, body axes."""

    l_c: float
    m_c: float
    n_c: float


@dataclass(frozen=True)
class FlightState:
    """Measured flight state: V (m/s), gamma, chi, alpha, beta, mu (rad), p, q, r (rad/s)."""

    V: float
    gamma: float
    chi: float
    alpha: float
    beta: float
    mu: float
    p: float = 0.0
    q: float = 0.0
    r: float = 0.0


@dataclass(frozen=True)
class EffectorState:
    """Effector positions or commands: thrusts in N, deflections in rad.

    delta_a, delta_e are the aileron and elevator channels (mixed onto the four
    surfaces by the plant).
    """

    T_L: float = 0.0
    T_R: float = 0.0
    T_F: float = 0.0
    delta_L: float = 0.0
    delta_R: float = 0.0
    delta_F: float = 0.0
    delta_a: float = 0.0
    delta_e: float = 0.0

    def as_tuple(self) -> tuple[float, ...]:
        return (self.T_L, self.T_R, self.T_F, self.delta_L, self.delta_R, self.delta_F, self.delta_a,
                self.delta_e)

    @staticmethod
    def from_sequence(v: tuple[float, ...] | list[float]) -> EffectorState:
        return EffectorState(*(float(x) for x in v))


@dataclass(frozen=True)
class Wrench:
    """Body-axis force (N) and moment about the centre of mass (N m)."""

    Tx: float
    Ty: float
    Tz: float
    l: float
    m: float
    n: float

    def as_tuple(self) -> tuple[float, ...]:
        return (self.Tx, self.Ty, self.Tz, self.l, self.m, self.n)


@dataclass(frozen=True)
class SolveInfo:
    """Diagnostics of one stage solve (solve_time in s).

    ``fallback`` is True when the solve failed or returned a non-finite point and
    the stage emitted its last feasible command instead.
    """

    backend: str
    success: bool
    status: str
    iterations: int
    solve_time: float
    fallback: bool


@dataclass(frozen=True)
class Stage1Result:
    """Stage 1 output: commanded wind angles (rad) and body-axis thrust (N), Eq. 7 s.t. Eq. 2."""

    alpha_c: float
    beta_c: float
    mu_c: float
    Tx_c: float
    Ty_c: float
    Tz_c: float
    weights: tuple[float, ...]
    memberships: tuple[float, ...]
    out_of_range: tuple[str, ...]
    fan_active: bool
    residual: float
    info: SolveInfo


def wrench_miss(achieved: Wrench, demand: Wrench, forces: bool | None = None) -> float:
    """Largest component of ``achieved - demand`` in magnitude: among the forces (N, ``forces=True``),
    the moments (N m, ``False``) or all six (None)."""
    pick = slice(0, 6) if forces is None else (slice(0, 3) if forces else slice(3, 6))
    return max(abs(a - b) for a, b in zip(achieved.as_tuple()[pick], demand.as_tuple()[pick], strict=True))


@dataclass(frozen=True)
class Stage2Result:
    """Stage 2 output: effector commands and what they achieve (Eq. 14/15, 17-20)."""

    commands: EffectorState
    demand: Wrench
    achieved: Wrench
    saturated: tuple[bool, ...]
    moment_range: tuple[float, float, float, float]
    weights: tuple[float, ...]
    out_of_range: tuple[str, ...]
    fan_active: bool
    info: SolveInfo

    @property
    def any_saturated(self) -> bool:
        return any(self.saturated)

    def miss(self, forces: bool | None = None) -> float:
        """Largest difference between the achieved and the demanded wrench: of its forces (N,
        ``forces=True``), of its moments (N m, ``False``) or of either (None)."""
        return wrench_miss(self.achieved, self.demand, forces)


@dataclass(frozen=True)
class AllocationResult:
    """One control cycle of the two-stage allocator."""

    stage1: Stage1Result
    stage2: Stage2Result

    @property
    def commands(self) -> EffectorState:
        return self.stage2.commands


def field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


__all__ = [
    "EFFECTOR_NAMES", "TranslationalDemand", "MomentDemand", "FlightState", "EffectorState", "Wrench",
    "SolveInfo", "Stage1Result", "Stage2Result", "AllocationResult", "field_names", "wrench_miss",
]
