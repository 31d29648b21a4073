"""The FMUs' ports: how the signals of :mod:`.signals` map onto the core's records, once.

The Controller, Allocator and Plant FMUs and the in-process :class:`~.closed_loop.ReferenceLoop`
all make their units, feed them and read their outputs through these functions, so the FMU run
reproduces the reference loop bit for bit by construction: an input a wrapper reads, a parameter
default, the control period at initialisation or the balance names exist here only.

Values come as a mapping by signal or parameter name (an FMU's variables, or the reference loop's
dictionaries); a parameter left out of it takes its default.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from . import frames, signals
from .allocation import (
    AllocationResult,
    EffectorState,
    FlightState,
    MomentDemand,
    TranslationalDemand,
    TwoStageAllocator,
)
from .allocation.allocator import solver_choice
from .allocation.config import config_with_flat
from .allocation.config import default_config as default_allocation_config
from .ndi import FlightState as ControllerState
from .ndi import NDIController, ReferenceState
from .ndi import default_config as default_controller_config
from .params import VehicleParams, default_params, param_table
from .plant import CMD_NAMES, PlantState
from .signals import Signal
from .trim import trim


# --------------------------------------------------------------------------- vehicle
def vehicle(values: Mapping[str, Any]) -> VehicleParams:
    """The vehicle data of ``values`` (flat names of ``data/vehicle.toml``), the nominal vehicle elsewhere."""
    return default_params().replace({p.name: values[p.name] for p in param_table() if p.name in values})


def _not_vehicle(values: Mapping[str, Any], *also: Iterable[str]) -> dict[str, Any]:
    """``values`` but the vehicle data and the names ``also`` (what a unit's own tuning must know)."""
    skip = {p.name for p in param_table()}.union(*also)
    return {k: v for k, v in values.items() if k not in skip}


# --------------------------------------------------------------------------- controller
CONTROLLER_TUNING_EXCLUDED = frozenset({"timing.dt"})
"""Controller tuning that is not an FMU parameter: the control period is the communication step."""

CONTROLLER_DT_REL = 1e-12
"""The controller keeps its period for a communication step this close to it (relative)."""

CONTROLLER_OUTPUTS = signals.CONTROLLER_OUTPUTS + signals.CONTROLLER_DIAGNOSTICS
_PLANT_STATE = tuple(s.name for s in signals.PLANT_STATE_OUTPUTS)


def make_controller(values: Mapping[str, Any]) -> NDIController:
    """The NDI controller of the tuning and vehicle data in ``values``, at its default control period.

    A name of neither is refused (:class:`~.errors.ParameterError`).
    """
    dt = default_controller_config().timing.dt
    tuning = _not_vehicle(values, CONTROLLER_TUNING_EXCLUDED) | {"timing.dt": dt}
    return NDIController(default_controller_config().replace(tuning), vehicle(values), dt=dt)


def controller_step(ctrl: NDIController, inputs: Mapping[str, Any], h: float) -> dict[str, float]:
    """One control cycle of period ``h`` on the controller's inputs: its outputs (:data:`CONTROLLER_OUTPUTS`)."""
    if not math.isclose(ctrl.dt, h, rel_tol=CONTROLLER_DT_REL):
        ctrl.dt = h
    state = ControllerState(*(float(inputs[n]) for n in _PLANT_STATE))
    outer, inner = ctrl.step(ReferenceState.from_mapping(inputs), state,
                             inputs["alpha_c"], inputs["beta_c"], inputs["mu_c"])
    return {
        "Vdot_des": outer.Vdot_des, "chidot_des": outer.chidot_des, "gammadot_des": outer.gammadot_des,
        "p_c": inner.p_c, "q_c": inner.q_c, "r_c": inner.r_c, "l_c": inner.l_c, "m_c": inner.m_c, "n_c": inner.n_c,
        "ax_des": outer.a_des[0], "ay_des": outer.a_des[1], "az_des": outer.a_des[2],
        "gamma_k": outer.gamma_k, "chi_k": outer.chi_k,
    }


# --------------------------------------------------------------------------- allocator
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


def make_allocator(values: Mapping[str, Any]) -> TwoStageAllocator:
    """The two-stage allocator of the allocation data, vehicle data and choices in ``values``.

    A name of none of them is refused (:class:`~.errors.ParameterError`).
    """
    cfg = config_with_flat(default_allocation_config(), _not_vehicle(values, (s.name for s in ALLOCATOR_CONTROL)))
    backend, cfg = solver_choice(cfg, int(values.get("solver_backend", 0)))
    return TwoStageAllocator(params=vehicle(values), config=cfg, backend=backend,
                             alpha_balance=ALPHA_BALANCE[int(values.get("alpha_balance", 0))])


def allocator_step(alloc: TwoStageAllocator, inputs: Mapping[str, Any], dt: float) -> AllocationResult:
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
    }


# --------------------------------------------------------------------------- plant
PLANT_DEFAULT_V0 = (20.0, 0.0, 0.0)
"""Initial NED velocity (m/s) of the plant's defaults: cruise at 20 m/s."""

PLANT_H_MAX_RANGE = (1e-5, 0.1)
"""Admitted range (s) of the plant's largest integration substep ``h_max``."""

PLANT_INITIAL = (
    Signal("x0", "m", "initial position north, NED"),
    Signal("y0", "m", "initial position east, NED"),
    Signal("z0", "m", "initial position down, NED"),
    Signal("vx0", "m/s", "initial velocity north, NED", start=PLANT_DEFAULT_V0[0]),
    Signal("vy0", "m/s", "initial velocity east, NED", start=PLANT_DEFAULT_V0[1]),
    Signal("vz0", "m/s", "initial velocity down, NED", start=PLANT_DEFAULT_V0[2]),
    Signal("phi0", "rad", "initial roll angle (used when trim_initial is false)"),
    Signal("theta0", "rad", "initial pitch angle (used when trim_initial is false)"),
    Signal("psi0", "rad", "initial yaw angle (used when trim_initial is false)"),
    Signal("p0", "rad/s", "initial roll rate, body"),
    Signal("q0", "rad/s", "initial pitch rate, body"),
    Signal("r0", "rad/s", "initial yaw rate, body"),
    Signal("trim_initial", "1", "start trimmed in straight flight at (vx0, vy0, vz0)", "Boolean", 1.0),
    Signal("trim_fan_on", "1", "the initial trim may use the lift fan (set it as the scenario's fan is at t0)",
           "Boolean", 0.0),
    Signal("h_max", "s", "largest integration substep (RK4)", start=0.002),
)
"""The plant's initial-condition and integration parameters, with their defaults."""

_PLANT_INITIAL_DEFAULTS = {s.name: s.start for s in PLANT_INITIAL}


def plant_initial_state(values: Mapping[str, Any], vp: VehicleParams,
                        commands: Iterable[float] = ()) -> tuple[PlantState, dict[str, float] | None]:
    """The plant's state at t0 from its parameters, and the trim's commands (``None`` untrimmed).

    Trimmed, the state is straight flight at (vx0, vy0, vz0); untrimmed, it is the attitude
    (phi0, theta0, psi0) with the effectors at ``commands`` (the first six of :data:`~.plant.CMD_NAMES`).
    Either way the body rates are (p0, q0, r0).
    """
    v = {**_PLANT_INITIAL_DEFAULTS, **values}
    pos = (float(v["x0"]), float(v["y0"]), float(v["z0"]))
    vel = (float(v["vx0"]), float(v["vy0"]), float(v["vz0"]))
    held: dict[str, float] | None = None
    if v["trim_initial"]:
        fan_on = bool(v["trim_fan_on"])
        trimmed = trim(vel, pos, vp, fan_on=fan_on)
        state = trimmed.state
        held = dict(zip(CMD_NAMES, trimmed.commands, strict=False)) | {"fan_on": fan_on}
    else:
        q = frames.euler_to_quat(float(v["phi0"]), float(v["theta0"]), float(v["psi0"]))
        u = list(commands)
        state = PlantState([*pos, *vel, *q, 0.0, 0.0, 0.0], [*u[:6], 0.0, 0.0, 0.0, 0.0])
    state.x[10:13] = [float(v["p0"]), float(v["q0"]), float(v["r0"])]
    return state, held


__all__ = [
    "ALLOCATOR_CONTROL", "ALLOCATOR_INIT_STEP", "ALLOCATOR_OUTPUTS", "ALPHA_BALANCE", "CONTROLLER_DT_REL",
    "CONTROLLER_OUTPUTS", "CONTROLLER_TUNING_EXCLUDED", "PLANT_DEFAULT_V0", "PLANT_H_MAX_RANGE", "PLANT_INITIAL",
    "allocator_outputs", "allocator_step", "controller_step", "make_allocator", "make_controller",
    "plant_initial_state", "vehicle",
]
