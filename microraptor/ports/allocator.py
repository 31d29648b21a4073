"""The Allocator's port: its allocation data and choices, its inputs to the two stages, its outputs."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .. import signals
from ..allocation import (
    AllocationResult,
    EffectorState,
    FlightState,
    MomentDemand,
    TranslationalDemand,
    TwoStageAllocator,
)
from ..allocation.allocator import solver_choice
from ..allocation.compiled import CompiledAllocator
from ..allocation.config import config_with_flat
from ..allocation.config import default_config as default_allocation_config
from ..allocation.stage2 import CONVEXIFIED
from ..codegen import compiled_or_none
from ..signals import Signal
from .vehicle import not_vehicle, vehicle, vehicle_checks_function

ALLOCATOR_INIT_STEP = 0.01
"""Control period (s) of the allocator's outputs at initialisation, before any communication step."""

ALPHA_BALANCE = ("minus_gamma", "zero")
"""The ``alpha_balance`` parameter's values: 0 = -gamma (zero pitch attitude), 1 = zero."""

ALLOCATOR_CONTROL = (
    Signal("alpha_balance", "1", "alpha_balance of Eq. 7: 0 = -gamma (zero pitch), 1 = zero", "Integer", 0),
    Signal("solver_backend", "1", "0 = CasADi sqpmethod + qrqp as compiled C where available (default), "
           "1 = scipy SLSQP, 2 = CasADi sqpmethod interpreted", "Integer", 0),
)
"""The allocator's two Integer parameters besides the allocation data and the vehicle data."""

ALLOCATOR_OUTPUTS = signals.STAGE1_OUTPUTS + signals.ALLOCATOR_COMMANDS + signals.ALLOCATOR_DIAGNOSTICS
_ALLOC_STATE = ("V", "gamma", "chi", "alpha", "beta", "mu", "p", "q", "r")
_EFFECTORS = tuple(s.name for s in signals.PLANT_EFFECTOR_OUTPUTS)
CYCLE_INPUTS = ("Vdot_des", "chidot_des", "gammadot_des", "ax_des", "ay_des", "az_des", "gamma_k", "chi_k",
                *_ALLOC_STATE, "fan_on", *_EFFECTORS)
"""The allocator's inputs to stage 1 of its cycle, in the order of :data:`~.allocation.cycle.STAGE1_INPUTS`
(the control period follows); stage 2 takes ``l_c, m_c, n_c``."""


def make_allocator(values: Mapping[str, Any]) -> TwoStageAllocator | CompiledAllocator:
    """The two-stage allocator of the allocation data, vehicle data and choices in ``values``.

    With the CasADi back end (and no SLSQP rescue configured) it is the compiled allocation cycle,
    where it can be compiled or found; else the float allocator over the chosen solvers (the same
    answers, cycle by cycle).  A name of none of them is refused (:class:`~.errors.ParameterError`).
    """
    cfg = config_with_flat(default_allocation_config(), not_vehicle(values, (s.name for s in ALLOCATOR_CONTROL)))
    backend, cfg = solver_choice(cfg, int(values.get("solver_backend", 0)))
    vp, balance = vehicle(values), ALPHA_BALANCE[int(values.get("alpha_balance", 0))]
    if backend == "casadi" and cfg.stage2.rescue_backend in ("", CONVEXIFIED):
        compiled = compiled_or_none(str(cfg.casadi_options.get("codegen", "auto")), "allocation cycle",
                                    lambda: CompiledAllocator(params=vp, config=cfg, alpha_balance=balance))
        if compiled is not None:
            return compiled
    return TwoStageAllocator(params=vp, config=cfg, backend=backend, alpha_balance=balance)


def allocator_functions() -> list[Any]:
    """The allocator's laws as CasADi functions, for the native allocator (the C of these same expressions).

    ``allocation_stage1`` and ``allocation_stage2`` (:func:`~.allocation.cycle.cycle_functions` of the
    default data: tuning in :func:`~.allocation.config.flat_table` order, then ``alpha_balance``),
    ``allocation_checks`` (the tuning to 1 where :func:`~.allocation.config.allocation_checks`
    refuses it) and ``vehicle_checks``.
    """
    import casadi as ca

    from ..allocation.config import allocation_checks, config_of_flat, flat_table
    from ..allocation.cycle import cycle_functions
    from ..ops import checks_function

    cfg = default_allocation_config()
    f1, f2, _ = cycle_functions(cfg)
    syms = {p.name: ca.SX.sym(p.name) for p in flat_table(cfg)}
    symbolic = config_of_flat(cfg, syms.__getitem__)
    return [f1, f2, checks_function("allocation_checks", allocation_checks(symbolic), list(syms.values())),
            vehicle_checks_function()]


def allocator_step(alloc: TwoStageAllocator | CompiledAllocator, inputs: Mapping[str, Any], dt: float
                   ) -> AllocationResult:
    """One allocation cycle of period ``dt`` on the allocator's inputs."""
    state = FlightState(*(float(inputs[n]) for n in _ALLOC_STATE))
    measured = EffectorState(*(float(inputs[n]) for n in _EFFECTORS))
    demand = TranslationalDemand(float(inputs["Vdot_des"]), float(inputs["chidot_des"]),
                                 float(inputs["gammadot_des"]),
                                 (float(inputs["ax_des"]), float(inputs["ay_des"]), float(inputs["az_des"])),
                                 float(inputs["gamma_k"]), float(inputs["chi_k"]))
    moments = MomentDemand(float(inputs["l_c"]), float(inputs["m_c"]), float(inputs["n_c"]))
    return alloc.step(demand, moments, state, bool(inputs["fan_on"]), measured, dt)


def allocator_outputs(result: AllocationResult) -> dict[str, float | int | bool]:
    """The allocator's outputs of one cycle by name (:data:`ALLOCATOR_OUTPUTS`)."""
    r1, r2 = result.stage1, result.stage2
    c, a = r2.commands, r2.achieved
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
        "stage2_force_miss": r2.miss(forces=True), "stage2_moment_miss": r2.miss(forces=False),
    }


