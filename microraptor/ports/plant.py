"""The Plant's port: its initial-condition and integration parameters, and its state at t0."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from .. import frames
from ..params import VehicleParams
from ..plant import CMD_NAMES, PlantState
from ..signals import Signal
from ..trim import trim
from .vehicle import vehicle_checks_function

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

PLANT_INITIAL_DEFAULTS = {s.name: s.start for s in PLANT_INITIAL}
"""The defaults of :data:`PLANT_INITIAL` by name."""


def plant_initial_state(values: Mapping[str, Any], vp: VehicleParams,
                        commands: Iterable[float] = ()) -> tuple[PlantState, dict[str, float] | None]:
    """The plant's state at t0 from its parameters, and the trim's commands (``None`` untrimmed).

    Trimmed, the state is straight flight at (vx0, vy0, vz0); untrimmed, it is the attitude
    (phi0, theta0, psi0) with the effectors at ``commands`` (the first six of :data:`~.plant.CMD_NAMES`).
    Either way the body rates are (p0, q0, r0).
    """
    v = {**PLANT_INITIAL_DEFAULTS, **values}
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


def plant_functions() -> list[Any]:
    """The plant's laws as CasADi functions, for the native plant (the C of these same expressions).

    ``plant_step_1`` (one substep, packed as :func:`~.plant.build_step_function`; the Python
    plant's n-substep step is this one unrolled, the same operations), ``plant_outputs``,
    ``trim`` (:func:`~.trim.trim_function`), ``plant_attitude`` (the untrimmed start's
    quaternion) and ``vehicle_checks`` (:func:`~.params.vehicle_checks`, 1 where violated).
    """
    import casadi as ca

    from ..ops import casadi_ops
    from ..plant import NA, NX, build_step_function, outputs
    from ..trim import trim_function

    ops = casadi_ops()
    X, A = ca.SX.sym("x", NX), ca.SX.sym("a", NA)
    y = outputs([X[i] for i in range(NX)], [A[i] for i in range(NA)], ops)
    E = ca.SX.sym("euler", 3)
    q = frames.euler_to_quat(E[0], E[1], E[2], ops)
    return [
        build_step_function(1),
        ca.Function("plant_outputs", [X, A], [ca.vertcat(*y)]),
        trim_function(),
        ca.Function("plant_attitude", [E], [ca.vertcat(*q)]),
        vehicle_checks_function(),
    ]
