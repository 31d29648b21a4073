"""The two-stage progressive optimal control allocator (paper Sections 4-5), one call per cycle.

A control cycle is split in two halves because the controller's inner loops sit
between them (docs/readings.md, section 8):

1. :meth:`TwoStageAllocator.stage1` takes the translational demand
   (Vdot_des, chidot_des, gammadot_des), the measured state, the fan enable and
   the actual effector positions, and returns alpha_c, beta_c, mu_c, Tx, Ty, Tz;
2. :meth:`TwoStageAllocator.stage2` takes l_c, m_c, n_c and returns the eight
   effector commands.

:meth:`TwoStageAllocator.step` does both with the moments given up front.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from ..aero import AeroFactory, default_aero
from ..errors import InputError
from ..params import VehicleParams, default_params
from ._common import EXACT_TOL
from .config import AllocationConfig, default_config
from .limits import FanSwitch, Window, effector_windows
from .records import (
    AllocationResult,
    EffectorState,
    FlightState,
    MomentDemand,
    Stage1Result,
    Stage2Result,
    TranslationalDemand,
)
from .stage1 import Stage1Allocator
from .stage2 import Stage2Allocator

# The FMU parameter ``solver_backend``: index -> (back end, CasADi codegen mode).
SOLVER_BACKENDS = (("casadi", "auto"), ("slsqp", "auto"), ("casadi", "never"))


def solver_choice(config: AllocationConfig, index: int) -> tuple[str, AllocationConfig]:
    """Back end name and config of ``solver_backend = index`` (0 CasADi, compiled where it can be;
    1 SLSQP; 2 CasADi interpreted)."""
    if not 0 <= index < len(SOLVER_BACKENDS):
        raise InputError(f"solver_backend = {index}: expected 0 (CasADi), 1 (SLSQP) or 2 (CasADi interpreted)")
    backend, codegen = SOLVER_BACKENDS[index]
    return backend, replace(config, casadi_options={**config.casadi_options, "codegen": codegen})


@dataclass
class TwoStageAllocator:
    """Stage 1 + stage 2 + the constraint strategy, with their state between cycles.

    Parameters
    ----------
    params : vehicle data (SI).
    config : allocation tuning data.
    strategy : weight strategy name (``"strategy1"``, ``"strategy2"``; default from the data).
    backend : ``"casadi"`` (sqpmethod + qrqp, default) or ``"slsqp"`` (scipy).
    alpha_balance : ``"minus_gamma"`` (default) or ``"zero"``.
    """

    params: VehicleParams = field(default_factory=default_params)
    config: AllocationConfig = field(default_factory=default_config)
    strategy: str | None = None
    backend: str = "casadi"
    alpha_balance: str | None = None
    aero_factory: AeroFactory = default_aero

    def __post_init__(self) -> None:
        self.s1 = Stage1Allocator(self.params, self.config, self.strategy, self.backend,
                                  self.alpha_balance, self.aero_factory)
        self.s2 = Stage2Allocator(self.params, self.config, self.strategy, self.backend, self.aero_factory)
        c = self.config.stage2
        self.fan = FanSwitch(c.fan_on_threshold, c.fan_off_threshold, c.fan_engage_hold)
        self._engines_short = False  # the last cycle's Eq. 15 answer missed its demand
        self._pending: tuple[Stage1Result, FlightState, EffectorState, float, tuple[Window, ...]] | None = None

    def reset(self) -> None:
        """Forget every previous command, warm start and self-correction."""
        self.s1.reset()
        self.s2.reset()
        self.fan.active, self.fan.held = False, 0.0
        self._engines_short = False
        self._pending = None

    def solver_summary(self) -> str:
        """One line naming each stage's solver and, for compiled ones, the library file."""
        parts = []
        for label, be in (("stage 1", self.s1.solver), ("stage 2", self.s2.solver_on),
                          ("stage 2 fan off", self.s2.solver_off)):
            lib = getattr(be, "library", None)
            kind = f"{be.name} compiled ({lib.name})" if lib is not None else (
                f"{be.name} interpreted" if be.name == "casadi" else be.name)
            parts.append(f"{label}: {kind}")
        return "; ".join(parts)

    def set_params(self, params: VehicleParams) -> None:
        self.params = params
        self.s1.set_params(params)
        self.s2.set_params(params)

    def stage1(self, demand: TranslationalDemand, state: FlightState, fan_enable: bool,
               measured: EffectorState, dt: float) -> Stage1Result:
        """First half of a cycle: the fan-model switch (hysteresis, and the engines' last miss) and
        the stage-1 solve."""
        _check_dt(dt)
        active = self.fan.update(bool(fan_enable), measured.T_F, self._engines_short, dt)
        # the nozzles reach this cycle what stage 2's Eq. 19 windows about its last command allow
        prev = self.s2.previous or measured
        wins = effector_windows(self.params, prev.as_tuple(), dt, active, self.config.stage2.fan_floor)
        r1 = self.s1.solve(_finite_demand(demand), _finite_state(state), active, dt,
                           nozzle_reach=max(wins[3].hi, wins[4].hi))
        self._pending = (r1, state, measured, dt, wins)  # stage 2's windows too: the same command, dt and model
        return r1

    def stage2(self, moments: MomentDemand) -> Stage2Result:
        """Second half of a cycle: the stage-2 solve with the forces of the last :meth:`stage1`."""
        if self._pending is None:
            raise InputError("TwoStageAllocator.stage2 called before stage1 in this cycle")
        r1, state, measured, dt, wins = self._pending
        self._pending = None
        r2 = self.s2.solve((r1.Tx_c, r1.Ty_c, r1.Tz_c), moments, state.V, r1.fan_active, measured, dt,
                           r1.memberships, windows=wins)
        self._engines_short = not r2.fan_active and r2.miss() > EXACT_TOL
        return r2

    def step(self, demand: TranslationalDemand, moments: MomentDemand, state: FlightState,
             fan_enable: bool, measured: EffectorState, dt: float) -> AllocationResult:
        """One whole control cycle (stage 1 then stage 2)."""
        r1 = self.stage1(demand, state, fan_enable, measured, dt)
        return AllocationResult(r1, self.stage2(moments))


def _check_dt(dt: float) -> None:
    if not (math.isfinite(dt) and dt > 0.0):
        raise InputError(f"allocator control period dt = {dt} must be a positive number")


def _f(v: float) -> float:
    return float(v) if math.isfinite(v) else 0.0


def _finite_demand(d: TranslationalDemand) -> TranslationalDemand:
    a = None if d.a_ned is None else (_f(d.a_ned[0]), _f(d.a_ned[1]), _f(d.a_ned[2]))
    return TranslationalDemand(_f(d.Vdot_des), _f(d.chidot_des), _f(d.gammadot_des), a,
                               None if d.gamma_k is None else _f(d.gamma_k),
                               None if d.chi_k is None else _f(d.chi_k))


def _finite_state(s: FlightState) -> FlightState:
    return FlightState(max(_f(s.V), 0.0), _f(s.gamma), _f(s.chi), _f(s.alpha), _f(s.beta), _f(s.mu),
                       _f(s.p), _f(s.q), _f(s.r))


__all__ = ["TwoStageAllocator"]
