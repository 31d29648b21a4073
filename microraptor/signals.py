"""The one table of every FMU's public signals (name, type, unit, frame, meaning).

FMU variables, SSD connectors and result columns are all generated from these
tables, so a name or a unit is written once.  Names are the FMUs' public interface
(docs/readings.md, section 8): do not rename them.  Units are SI (angles in rad).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

SigType = Literal["Real", "Integer", "Boolean"]


@dataclass(frozen=True)
class Signal:
    name: str
    unit: str
    description: str
    type: SigType = "Real"
    start: float = 0.0


# Largest magnitude an input of each unit can plausibly carry (SI).  An FMU refuses an
# input beyond it as it refuses NaN or infinity: such a value (1e300 N of thrust, 1e4 rad
# of nozzle angle) is a broken upstream signal, not a command to saturate.  The bounds are
# orders of magnitude beyond anything the vehicle or its references reach (31 m/s, 25.5 N,
# a 1-hour flight stays within 1e6 m), so they never touch a sane run.
PLAUSIBLE_MAGNITUDE: dict[str, float] = {
    "m": 1.0e8,
    "m/s": 1.0e4,
    "m/s2": 1.0e5,
    "rad": 1.0e3,
    "rad/s": 1.0e4,
    "N": 1.0e6,
    "N.m": 1.0e6,
    "s": 1.0e9,
    "1": 1.0e9,
}


def plausible_magnitude(signal: Signal) -> float | None:
    """The largest ``|value|`` an input ``signal`` may carry (None: no bound for its unit)."""
    return PLAUSIBLE_MAGNITUDE.get(signal.unit)


def _s(name: str, unit: str, desc: str, type: SigType = "Real", start: float = 0.0) -> Signal:
    return Signal(name, unit, desc, type, start)


# --- plant -----------------------------------------------------------------
PLANT_INPUTS: tuple[Signal, ...] = (
    _s("T_L_cmd", "N", "left engine thrust command"),
    _s("T_R_cmd", "N", "right engine thrust command"),
    _s("T_F_cmd", "N", "lift fan thrust command"),
    _s("delta_L_cmd", "rad", "left nozzle deflection command (<0 swings down)"),
    _s("delta_R_cmd", "rad", "right nozzle deflection command (<0 swings down)"),
    _s("delta_F_cmd", "rad", "lift fan vane deflection command (>0 tilts fan thrust to +y body)"),
    _s("delta_a_cmd", "rad", "aileron channel command (mixed onto four surfaces)"),
    _s("delta_e_cmd", "rad", "elevator channel command (mixed onto four surfaces)"),
    _s("fan_on", "1", "lift fan enable", "Boolean", 1.0),
    _s("F_xd", "N", "disturbance force along x, body FRD axes"),
    _s("F_yd", "N", "disturbance force along y, body FRD axes"),
    _s("F_zd", "N", "disturbance force along z, body FRD axes"),
)

PLANT_STATE_OUTPUTS: tuple[Signal, ...] = (
    _s("x", "m", "position north, NED earth frame"),
    _s("y", "m", "position east, NED earth frame"),
    _s("z", "m", "position down, NED earth frame"),
    _s("vx", "m/s", "velocity north, NED earth frame"),
    _s("vy", "m/s", "velocity east, NED earth frame"),
    _s("vz", "m/s", "velocity down, NED earth frame"),
    _s("V", "m/s", "airspeed (still air: inertial speed)"),
    _s("gamma", "rad", "flight-path angle (positive climbing)"),
    _s("chi", "rad", "kinematic azimuth (course) angle from north"),
    _s("alpha", "rad", "angle of attack, atan2(w, u), full circle"),
    _s("beta", "rad", "sideslip angle, atan2(v, sqrt(u^2 + w^2))"),
    _s("mu", "rad", "kinematic roll (bank) angle about the velocity vector"),
    _s("phi", "rad", "roll Euler angle (3-2-1)"),
    _s("theta", "rad", "pitch Euler angle (3-2-1)"),
    _s("psi", "rad", "yaw Euler angle (3-2-1)"),
    _s("p", "rad/s", "roll rate, body FRD"),
    _s("q", "rad/s", "pitch rate, body FRD"),
    _s("r", "rad/s", "yaw rate, body FRD"),
)

PLANT_EFFECTOR_OUTPUTS: tuple[Signal, ...] = (
    _s("T_L", "N", "left engine thrust (actual)"),
    _s("T_R", "N", "right engine thrust (actual)"),
    _s("T_F", "N", "lift fan thrust (actual)"),
    _s("delta_L", "rad", "left nozzle deflection (actual)"),
    _s("delta_R", "rad", "right nozzle deflection (actual)"),
    _s("delta_F", "rad", "lift fan vane deflection (actual)"),
    _s("delta_a", "rad", "effective aileron deflection of the four surfaces (actual)"),
    _s("delta_e", "rad", "effective elevator deflection of the four surfaces (actual)"),
)

PLANT_OUTPUTS = PLANT_STATE_OUTPUTS + PLANT_EFFECTOR_OUTPUTS

# --- scenario --------------------------------------------------------------
SCENARIO_OUTPUTS: tuple[Signal, ...] = (
    _s("x_c", "m", "reference position north, NED"),
    _s("y_c", "m", "reference position east, NED"),
    _s("z_c", "m", "reference position down, NED"),
    _s("vx_c", "m/s", "reference velocity north, NED"),
    _s("vy_c", "m/s", "reference velocity east, NED"),
    _s("vz_c", "m/s", "reference velocity down, NED"),
    _s("ax_c", "m/s2", "reference acceleration north, NED (feed-forward)"),
    _s("ay_c", "m/s2", "reference acceleration east, NED (feed-forward)"),
    _s("az_c", "m/s2", "reference acceleration down, NED (feed-forward)"),
    _s("fan_on", "1", "lift fan enable schedule", "Boolean", 1.0),
    _s("F_xd", "N", "disturbance force along x, body FRD (Eq. 22)"),
    _s("F_yd", "N", "disturbance force along y, body FRD (Eq. 22)"),
    _s("F_zd", "N", "disturbance force along z, body FRD (Eq. 22)"),
)

REFERENCE = SCENARIO_OUTPUTS[:9]

# --- controller ------------------------------------------------------------
CONTROLLER_OUTPUTS: tuple[Signal, ...] = (
    _s("Vdot_des", "m/s2", "desired rate of change of speed (Eq. 1/2, to stage 1)"),
    _s("chidot_des", "rad/s", "desired course rate (Eq. 1/2, to stage 1)"),
    _s("gammadot_des", "rad/s", "desired flight-path-angle rate (Eq. 1/2, to stage 1)"),
    _s("p_c", "rad/s", "commanded roll rate, body"),
    _s("q_c", "rad/s", "commanded pitch rate, body"),
    _s("r_c", "rad/s", "commanded yaw rate, body"),
    _s("l_c", "N.m", "commanded rolling moment, body (Eq. 4, to stage 2)"),
    _s("m_c", "N.m", "commanded pitching moment, body (Eq. 4, to stage 2)"),
    _s("n_c", "N.m", "commanded yawing moment, body (Eq. 4, to stage 2)"),
)

# Extra controller outputs: the stage-1 demand as NED kinematic acceleration (gravity
# excluded).  L_kg(gamma, chi) applied to it is the exact left-hand side of Eq. 2 at every
# speed, including V < V_min where chidot_des and gammadot_des are regularised.
CONTROLLER_DIAGNOSTICS: tuple[Signal, ...] = (
    _s("ax_des", "m/s2", "desired acceleration north, NED, gravity excluded (Eq. 2 left-hand side)"),
    _s("ay_des", "m/s2", "desired acceleration east, NED, gravity excluded (Eq. 2 left-hand side)"),
    _s("az_des", "m/s2", "desired acceleration down, NED, gravity excluded (Eq. 2 left-hand side)"),
    _s("gamma_k", "rad", "flight-path angle of the frame the attitude command is built on (= gamma in flight)"),
    _s("chi_k", "rad", "course of the frame the attitude command is built on (= chi in flight, heading near hover)"),
)

STAGE1_OUTPUTS: tuple[Signal, ...] = (
    _s("alpha_c", "rad", "commanded angle of attack (stage 1)"),
    _s("beta_c", "rad", "commanded sideslip (stage 1)"),
    _s("mu_c", "rad", "commanded kinematic roll angle (stage 1)"),
    _s("Tx_c", "N", "commanded thrust force along x body (stage 1)"),
    _s("Ty_c", "N", "commanded thrust force along y body (stage 1)"),
    _s("Tz_c", "N", "commanded thrust force along z body (stage 1)"),
)

CONTROLLER_INPUTS: tuple[Signal, ...] = REFERENCE + PLANT_STATE_OUTPUTS + STAGE1_OUTPUTS[:3]

# --- allocator -------------------------------------------------------------
ALLOCATOR_INPUTS: tuple[Signal, ...] = (
    CONTROLLER_OUTPUTS[:3] + CONTROLLER_OUTPUTS[6:] + PLANT_STATE_OUTPUTS[6:]
    + PLANT_EFFECTOR_OUTPUTS + (SCENARIO_OUTPUTS[9],) + CONTROLLER_DIAGNOSTICS
)

ALLOCATOR_COMMANDS: tuple[Signal, ...] = PLANT_INPUTS[:8]

# Per-stage solver diagnostics and what the commands achieve (allocator outputs).
ALLOCATOR_DIAGNOSTICS: tuple[Signal, ...] = (
    _s("stage1_success", "1", "stage-1 answer exact (solver converged, Eq. 2 met)", "Boolean"),
    _s("stage1_fallback", "1", "stage-1 output is the last feasible one (solve failed)", "Boolean"),
    _s("stage1_iterations", "1", "stage-1 SQP iterations", "Integer"),
    _s("stage1_solve_time", "s", "stage-1 solve wall time"),
    _s("stage2_success", "1", "stage-2 demand met (solver converged, achieved wrench within 1e-7)", "Boolean"),
    _s("stage2_fallback", "1", "stage-2 commands are the last feasible ones (solve failed)", "Boolean"),
    _s("stage2_iterations", "1", "stage-2 SQP iterations (all restarts)", "Integer"),
    _s("stage2_solve_time", "s", "stage-2 solve wall time"),
    _s("fan_model_on", "1", "stage 2 uses Eq. 14 (fan on) rather than Eq. 15", "Boolean"),
    _s("saturation_mask", "1", "bit i set: command i of T_L..delta_e on its position/rate limit", "Integer"),
    _s("Tx_ach", "N", "thrust force along x body achieved by the commands"),
    _s("Ty_ach", "N", "thrust force along y body achieved by the commands"),
    _s("Tz_ach", "N", "thrust force along z body achieved by the commands"),
    _s("l_ach", "N.m", "rolling moment achieved by the commands (thrust vector + surfaces), body"),
    _s("m_ach", "N.m", "pitching moment achieved by the commands (thrust vector + surfaces), body"),
    _s("n_ach", "N.m", "yawing moment achieved by the commands (thrust vector + surfaces), body"),
    _s("stage2_force_miss", "N", "largest |achieved - demanded| of the stage-2 force components (0: met)"),
    _s("stage2_moment_miss", "N.m", "largest |achieved - demanded| of the stage-2 moment components (0: met)"),
)


def by_name(table: tuple[Signal, ...]) -> dict[str, Signal]:
    return {s.name: s for s in table}
