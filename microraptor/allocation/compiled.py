"""The two-stage allocator run as its compiled cycle: :class:`TwoStageAllocator`'s interface, one
call of generated C a stage (:mod:`.cycle`).

Where the cycle can be compiled (a C compiler, or a library already built) and the configuration
is one the graphs hold (CasADi's sqpmethod, no SLSQP rescue), :func:`~..ports.allocator.make_allocator`
gives this allocator; elsewhere the float one, whose answers are the same cycle by cycle (tested).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import codegen as _codegen
from ..errors import InputError, MicroraptorError
from ..params import VehicleParams, default_params
from ._problems import STAGE1_X
from .config import AllocationConfig, default_config, flat_table
from .cycle import MEMORY, STAGE1_OUTPUTS, STAGE2_OUTPUTS, STATUS, cycle_libraries
from .records import (
    EFFECTOR_NAMES,
    AllocationResult,
    EffectorState,
    FlightState,
    MomentDemand,
    SolveInfo,
    Stage1Result,
    Stage2Result,
    TranslationalDemand,
    Wrench,
)


class _Half:
    """One half's function bound to its arrays: memory, inputs, tuning, vehicle -> outputs, memory."""

    def __init__(self, fn: Any) -> None:
        self.fn = fn
        (self.memory, self.inputs, self.tuning, self.vehicle), (self.outputs, self.memory_next), self.buf, \
            self.trigger = _codegen.bind(fn)

    def __call__(self) -> float:
        t0 = time.perf_counter()
        self.trigger()
        elapsed = time.perf_counter() - t0
        if self.buf.ret() != 0:
            raise MicroraptorError(f"the compiled {self.fn.name()} failed (status {self.buf.ret()})")
        return elapsed


@dataclass
class CompiledAllocator:
    """:class:`~.allocator.TwoStageAllocator` as the compiled cycle (same parameters, same results)."""

    params: VehicleParams = field(default_factory=default_params)
    config: AllocationConfig = field(default_factory=default_config)
    strategy: str | None = None
    alpha_balance: str | None = None
    backend: str = "casadi"

    def __post_init__(self) -> None:
        libs = cycle_libraries(self.config, self.strategy)
        f1, f2 = (_codegen.load(name, lib) for name, lib in zip(("allocation_stage1", "allocation_stage2"), libs,
                                                                  strict=True))
        self.libraries = libs
        self._h1, self._h2 = _Half(f1), _Half(f2)
        balance = self.alpha_balance or self.config.stage1.alpha_balance
        tuning = [p.value for p in flat_table(self.config, self.strategy)] + [0.0 if balance == "minus_gamma" else 1.0]
        for h in (self._h1, self._h2):
            h.tuning[:] = tuning
        self.set_params(self.params)
        self.reset()

    def reset(self) -> None:
        """Forget every previous command, warm start and self-correction (all-zero memory)."""
        self._memory = np.zeros(MEMORY.length)
        self._pending = False

    def set_params(self, params: VehicleParams) -> None:
        self.params = params
        v = list(params.to_flat().values())
        for h in (self._h1, self._h2):
            h.vehicle[:] = v

    def solver_summary(self) -> str:
        return "allocation cycle compiled (" + ", ".join(p.name for p in self.libraries) + ")"

    def stage1(self, demand: TranslationalDemand, state: FlightState, fan_enable: bool,
               measured: EffectorState, dt: float) -> Stage1Result:
        if not (math.isfinite(dt) and dt > 0.0):
            raise InputError(f"allocator control period dt = {dt} must be a positive number")
        if demand.a_ned is None or demand.gamma_k is None or demand.chi_k is None:
            raise InputError("the compiled allocation cycle takes the demand with its NED acceleration and frame")
        h = self._h1
        h.memory[:] = self._memory
        h.inputs[:] = [demand.Vdot_des, demand.chidot_des, demand.gammadot_des, *demand.a_ned, demand.gamma_k,
                       demand.chi_k, state.V, state.gamma, state.chi, state.alpha, state.beta, state.mu, state.p,
                       state.q, state.r, 1.0 if fan_enable else 0.0, *measured.as_tuple(), dt]
        elapsed = h()
        self._memory[:] = h.memory_next
        self._pending = True
        o = STAGE1_OUTPUTS.unpack(h.outputs)  # floats already
        bad = tuple(n for n, f in zip(STAGE1_X, o["out_of_range"], strict=True) if f > 0.5)
        return Stage1Result(*o["command"], tuple(o["weights"]), tuple(o["memberships"]), bad,
                            o["fan_active"][0] > 0.5, o["residual"][0], _info(self.backend, o, elapsed))

    def stage2(self, moments: MomentDemand) -> Stage2Result:
        if not self._pending:
            raise InputError("CompiledAllocator.stage2 called before stage1 in this cycle")
        h = self._h2
        h.memory[:] = self._memory
        h.inputs[:] = [moments.l_c, moments.m_c, moments.n_c]
        elapsed = h()
        self._memory[:] = h.memory_next
        self._pending = False
        o = STAGE2_OUTPUTS.unpack(h.outputs)  # floats already
        bad = tuple(n for n, f in zip(EFFECTOR_NAMES[:6], o["out_of_range"], strict=True) if f > 0.5)
        return Stage2Result(EffectorState(*o["commands"]), Wrench(*o["demand"]), Wrench(*o["achieved"]),
                            tuple(v > 0.5 for v in o["saturated"]), tuple(o["moment_range"]), tuple(o["weights"]),
                            bad, o["fan_active"][0] > 0.5, _info(self.backend, o, elapsed))

    def step(self, demand: TranslationalDemand, moments: MomentDemand, state: FlightState,
             fan_enable: bool, measured: EffectorState, dt: float) -> AllocationResult:
        """One whole control cycle (stage 1 then stage 2)."""
        return AllocationResult(self.stage1(demand, state, fan_enable, measured, dt), self.stage2(moments))


def _info(backend: str, o: dict[str, list[float]], elapsed: float) -> SolveInfo:
    """A half's solve diagnostics from its outputs (``elapsed``: the half's call, s)."""
    return SolveInfo(backend, bool(o["success"][0] > 0.5), STATUS[int(o["status"][0])], int(o["iterations"][0]),
                     elapsed, bool(o["fallback"][0] > 0.5))


__all__ = ["CompiledAllocator"]
