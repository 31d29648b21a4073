"""Allocator FMU: the two-stage progressive optimal control allocation (pure core ``microraptor.allocation``).

Stage 1 (Eq. 7 subject to Eq. 2, SQP) turns ``Vdot_des, chidot_des, gammadot_des``
into ``alpha_c, beta_c, mu_c`` and the body thrust ``Tx_c, Ty_c, Tz_c``; stage 2
(Eq. 18 subject to Eq. 14/15 and the Eq. 17 moment range) turns that thrust and
``l_c, m_c, n_c`` into the eight effector commands, with the Eq. 19 position and
rate clamp against the previous command and the Eq. 20 hand-off of the residual
moments to the aileron and elevator channels.  The weights come from the SC-AHP
(Eq. 8-13) with the expert-system task schedule and the self-correction.

Parameters: the vehicle data, every judgement matrix (upper triangle,
``strategy.<task>.<matrix>.aij``), correction factor, self-correction range and
rule, expert-system threshold and stage-2 option of the allocation data, the
choice of ``alpha_balance`` and of the solver back end.  The two weight strategies
of the paper are the SSV files ``ssp/allocator_strategy1.ssv`` and
``ssp/allocator_strategy2.ssv``; the defaults are strategy 1.

Timing: each ``fmi2DoStep(t, h)`` runs both stages on the inputs at t, with the
communication step h as the control period, and publishes the outputs at t + h
(no direct feedthrough): the controller's inner loops see ``alpha_c, beta_c,
mu_c`` one step late.  A failed solve never stops the FMU: the last feasible
command is emitted and ``stage1_fallback`` / ``stage2_fallback`` are set.
With its default inputs (level flight at 20 m/s and alpha = 1.7 deg, a small
speed-up demand, a nose-up moment) stage 1 keeps alpha_c near alpha (its
wind-angle change term) and asks for about 14 N of upward thrust; stage 2 runs
the lift fan up, swings the nozzles down at their rate limit and puts the
elevator against the fan's pitching moment.  Over the 2 s of the default
experiment alpha_c rises and lift takes over part of the thrust.
"""

from __future__ import annotations

import dataclasses
import math

# isort: off
# The FMI glue first: it checks the host's packages before the core imports any of them.
from .microraptor_fmi.base import MicroraptorSlave as Fmi2Slave
from .microraptor_fmi.base import ParamSpec
# isort: on
from .microraptor import signals
from .microraptor.allocation import (
    EffectorState,
    FlightState,
    MomentDemand,
    TranslationalDemand,
    TwoStageAllocator,
)
from .microraptor.allocation.allocator import solver_choice
from .microraptor.allocation.config import config_with_flat, default_config, flat_table
from .microraptor.params import default_params, param_table
from .pythonfmu.default_experiment import DefaultExperiment

DEFAULT_INPUTS = {
    "Vdot_des": 0.2, "m_c": 0.3, "V": 20.0, "alpha": 0.03,
    "T_L": 5.0, "T_R": 5.0, "T_F": 0.5,
}
DEFAULT_STEP = 0.01  # s, control period of the outputs published at initialisation
BALANCE = ("minus_gamma", "zero")

_IN = signals.ALLOCATOR_INPUTS
_OUT = signals.STAGE1_OUTPUTS + signals.ALLOCATOR_COMMANDS + signals.ALLOCATOR_DIAGNOSTICS
_OUT_NAMES = [s.name for s in _OUT]
_STATE = ("V", "gamma", "chi", "alpha", "beta", "mu", "p", "q", "r")
_EFFECTORS = [s.name for s in signals.PLANT_EFFECTOR_OUTPUTS]
_CONTROL = (
    ParamSpec("alpha_balance", 0, "1", "alpha_balance of Eq. 7: 0 = -gamma (zero pitch), 1 = zero",
              type="Integer", min=0, max=1),
    ParamSpec("solver_backend", 0, "1",
              "0 = CasADi sqpmethod + qrqp as compiled C where available (default), 1 = scipy SLSQP, "
              "2 = CasADi sqpmethod interpreted", type="Integer", min=0, max=2),
)


def allocation_outputs(r1, r2) -> dict[str, float | int | bool]:  # noqa: ANN001 - core records
    """The FMU's output values of one cycle (names of ``_OUT``)."""
    c = r2.commands
    a = r2.achieved
    mask = sum(1 << i for i, s in enumerate(r2.saturated) if s)
    return {
        "alpha_c": r1.alpha_c, "beta_c": r1.beta_c, "mu_c": r1.mu_c,
        "Tx_c": r1.Tx_c, "Ty_c": r1.Ty_c, "Tz_c": r1.Tz_c,
        "T_L_cmd": c.T_L, "T_R_cmd": c.T_R, "T_F_cmd": c.T_F, "delta_L_cmd": c.delta_L,
        "delta_R_cmd": c.delta_R, "delta_F_cmd": c.delta_F, "delta_a_cmd": c.delta_a,
        "delta_e_cmd": c.delta_e,
        "stage1_success": bool(r1.info.success), "stage1_fallback": bool(r1.info.fallback),
        "stage1_iterations": int(r1.info.iterations), "stage1_solve_time": float(r1.info.solve_time),
        "stage2_success": bool(r2.info.success), "stage2_fallback": bool(r2.info.fallback),
        "stage2_iterations": int(r2.info.iterations), "stage2_solve_time": float(r2.info.solve_time),
        "fan_model_on": bool(r2.fan_active), "saturation_mask": int(mask),
        "Tx_ach": a.Tx, "Ty_ach": a.Ty, "Tz_ach": a.Tz, "l_ach": a.l, "m_ach": a.m, "n_ach": a.n,
    }


class Allocator(Fmi2Slave):
    """Two-stage progressive optimal control allocation of the Microraptor (Eq. 5-20)."""

    fmu_name = "Allocator"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = __doc__.split("\n\n")[0]
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=DEFAULT_STEP)
        inputs = tuple(dataclasses.replace(s, start=DEFAULT_INPUTS.get(s.name, s.start)) for s in _IN)
        self.register_signals(inputs, "input")
        self.register_signals(_OUT, "output")
        self.register_parameters(_CONTROL)
        self.register_parameters(ParamSpec(p.name, p.value, p.unit, f"allocation: {p.description}")
                                 for p in flat_table(default_config()))
        self.register_parameters(ParamSpec(p.name, p.value, p.unit, f"vehicle data ({p.source})")
                                 for p in param_table())
        self.alloc: TwoStageAllocator | None = None

    def _make(self) -> TwoStageAllocator:
        vp = default_params().replace({p.name: self.value(p.name) for p in param_table()})
        base = default_config()
        cfg = config_with_flat(base, {p.name: self.value(p.name) for p in flat_table(base)})
        backend, cfg = solver_choice(cfg, int(self.value("solver_backend")))
        alloc = TwoStageAllocator(params=vp, config=cfg, backend=backend,
                                  alpha_balance=BALANCE[int(self.value("alpha_balance"))])
        self.log(f"{self.fmu_name}: allocation solvers: {alloc.solver_summary()}")
        return alloc

    def _evaluate(self, alloc: TwoStageAllocator, dt: float) -> None:
        v = self._values
        state = FlightState(*(float(v[n]) for n in _STATE))
        measured = EffectorState(*(float(v[n]) for n in _EFFECTORS))
        demand = TranslationalDemand(float(v["Vdot_des"]), float(v["chidot_des"]), float(v["gammadot_des"]),
                                     (float(v["ax_des"]), float(v["ay_des"]), float(v["az_des"])),
                                     float(v["gamma_k"]), float(v["chi_k"]))
        moments = MomentDemand(float(v["l_c"]), float(v["m_c"]), float(v["n_c"]))
        r = alloc.step(demand, moments, state, bool(v["fan_on"]), measured, dt)
        out = allocation_outputs(r.stage1, r.stage2)
        self.set_outputs(_OUT_NAMES, [out[n] for n in _OUT_NAMES])

    def initialize(self) -> None:
        self.alloc = self._make()
        self._evaluate(self.alloc, DEFAULT_STEP)  # outputs at t0 answer the initial inputs
        self.alloc.reset()

    def step(self, t: float, h: float) -> None:
        assert self.alloc is not None, "do_step before initialisation"
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"communication step h = {h} must be positive")
        self._evaluate(self.alloc, h)

    def release(self) -> None:
        self.alloc = None
