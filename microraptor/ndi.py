"""Nonlinear dynamic inversion (NDI) flight controller: the paper's four cascaded loops.

From outer to inner (paper Section 3, Fig. 6), each loop inverts its own
kinematics or dynamics and imposes first-order error dynamics ``e' = -K e``,
so each loop's closed-loop time constant is ``1 / K``:

===============================  ===========================  ===================  ==========
loop                             law                          default gain (1/s)   tau (s)
===============================  ===========================  ===================  ==========
1 translational kinematics       v_c = v_ref + K_pos e_p      0.2 (x, y, z)        5.0
2 translational dynamics         Eq. 1, Eq. 2 left-hand side  0.8 (V, chi, gamma)  1.25
3 rotational kinematics          attitude error -> p_c q_c r_c 3.0 (body x, y, z)  0.33
4 rotational dynamics            Eq. 3 and Eq. 4              10 (p, q, r)         0.10
===============================  ===========================  ===================  ==========

The gains (``data/controller.toml``) keep a factor 3.3-4 between successive loops
(docs/readings.md, section 4: 3-5): the singular-perturbation (time-scale separation)
argument of the paper, under which each inner loop looks instantaneous to the
loop around it.  The bandwidth of a loop is its gain (rad/s at the -3 dB point of
``K / (s + K)``): 0.2, 0.8, 3 and 10 rad/s, all well below the 100 Hz control
rate (the zero-order hold adds about dt/2 = 5 ms of delay, 5 % of the fastest
time constant).

Robust reading at low speed (docs/readings.md):

* Loop 2 works on the NED acceleration ``a_des = a_ff + L_gk K_vel L_kg (v_c - v)``
  with ``K_vel = diag(K_V, K_chi, K_gamma)`` in the flight-path frame (the
  linearisation of Eq. 1 is exactly this, since ``V (chi_c - chi) cos(gamma)`` is
  the cross-track and ``-V (gamma_c - gamma)`` the normal velocity error).  The
  left-hand side of Eq. 2 is then ``[Vdot, V chidot cos(gamma), -V gammadot] =
  L_kg a_des``; ``chidot_des`` and ``gammadot_des`` divide by ``max(V cos(gamma),
  V_min)`` and ``max(V, V_min)``, so nothing blows up at V = 0.  ``a_des`` (NED) is
  also returned: it is the exact Eq. 2 left-hand side at every speed.
* Loop 3 builds the commanded attitude ``L_bg,c = L_ba(alpha_c, beta_c)
  L_ak(mu_c) L_kg(gamma_k, chi_k)`` and closes an attitude-error loop on the
  rotation between the measured and the commanded body frames: no 1/V anywhere.
  The flight-path frame ``(gamma_k, chi_k)`` is the measured one above
  ``V_heading_hi`` and blends to ``(0, psi)`` (heading) below ``V_heading_lo``.
* Loop 4 is Eq. 3-4 exactly: ``[l, m, n]_c = I pdot_des + w x (I w) - [l_A, m_A,
  n_A]`` with the airframe moments of the shared aerodynamic model, and
  ``pdot_des`` scaled per axis for the airframe rate damping that acts during
  the zero-order hold (:func:`zoh_damping_factors`; ``rate.zoh_comp = 0`` turns it off).

An optional acceleration disturbance observer (an addition to the paper; on by
default, ``dob.enabled = 0`` gives the paper's plain Eq. 1) compares the achieved
NED acceleration (finite difference of the measured velocity) with the previous
demand and subtracts the filtered difference from the next demand.

:class:`NDIController` holds the little state there is (:data:`MEMORY_NAMES`) and runs a cycle
as one graph (:meth:`NDIController.cycle`, what the FMU runs), or in two halves on floats:
:meth:`NDIController.step_outer` (loops 1-2, the demand to stage 1) and
:meth:`NDIController.step_inner` (loops 3-4, from stage 1's ``alpha_c, beta_c, mu_c``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from . import codegen as _codegen
from . import frames
from .aero import AeroModel, FullEnvelopeAero
from .errors import InputError, ParameterError
from .ndi_config import (
    ControllerConfig,
    LowSpeed,
    PositionGains,
    RateGains,
    VelocityGains,
    default_config,
    symbolic_config,
)
from .ops import MATH
from .params import VehicleParams, default_params

Vec3 = tuple[float, float, float]


# --------------------------------------------------------------------------- records
@dataclass(frozen=True)
class ReferenceState:
    """Reference path point: NED position (m), velocity (m/s), acceleration (m/s^2)."""

    pos: Vec3
    vel: Vec3
    acc: Vec3

    @staticmethod
    def from_mapping(d: Mapping[str, float]) -> ReferenceState:
        """From the scenario outputs ``x_c .. az_c``."""
        return ReferenceState((d["x_c"], d["y_c"], d["z_c"]), (d["vx_c"], d["vy_c"], d["vz_c"]),
                              (d["ax_c"], d["ay_c"], d["az_c"]))


@dataclass(frozen=True)
class FlightState:
    """Measured plant state (the plant outputs; SI, NED earth and FRD body)."""

    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    V: float
    gamma: float
    chi: float
    alpha: float
    beta: float
    mu: float
    phi: float
    theta: float
    psi: float
    p: float
    q: float
    r: float

    @staticmethod
    def from_mapping(d: Mapping[str, float]) -> FlightState:
        """From a mapping with (at least) the plant state output names."""
        return FlightState(*(float(d[f.name]) for f in fields(FlightState)))

    def check_finite(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise InputError(f"controller input '{f.name}' = {v} is not finite")


@dataclass(frozen=True)
class OuterCommand:
    """Loops 1-2 output: the demand to stage 1.

    ``Vdot_des`` (m/s^2), ``chidot_des``, ``gammadot_des`` (rad/s): Eq. 1 in the
    measured flight-path frame.  ``a_des``: the same demand as NED kinematic
    acceleration (m/s^2, gravity excluded), valid at every speed.  ``v_c``: NED
    velocity command of loop 1 (m/s).  ``d_hat``: observer estimate (m/s^2, NED).
    """

    Vdot_des: float
    chidot_des: float
    gammadot_des: float
    a_des: Vec3
    v_c: Vec3
    d_hat: Vec3
    gamma_k: float = 0.0
    chi_k: float = 0.0


@dataclass(frozen=True)
class InnerCommand:
    """Loops 3-4 output: body rates command (rad/s) and moment demand (N m) to stage 2.

    ``att_err``: attitude error rotation vector (rad, body axes), commanded
    relative to measured.  ``pdot_des``: Eq. 3 (rad/s^2).
    """

    p_c: float
    q_c: float
    r_c: float
    l_c: float
    m_c: float
    n_c: float
    att_err: Vec3
    pdot_des: Vec3


# --------------------------------------------------------------------------- pure loop laws
# Each law takes ``ops`` (:mod:`.ops`): on floats it is the reference, on CasADi symbols it
# builds the graph that the controller FMU and its native twin run (:func:`cycle_function`).
# A branch is an ``ops.if_else`` whose two sides are both evaluated, so every division is
# guarded where its side is not taken.
def _sat(x: Any, lim: Any, ops: Any = MATH) -> Any:
    return ops.if_else(x > lim, lim, ops.if_else(x < -lim, -lim, x))


def _wrap(a: Any, ops: Any = MATH) -> Any:
    """``(a + pi) % 2 pi - pi`` as Python computes it: C's fmod, moved into [0, 2 pi)."""
    m = ops.fmod(a + math.pi, 2.0 * math.pi)
    return ops.if_else(m < 0.0, m + 2.0 * math.pi, m) - math.pi


def position_loop(ref: ReferenceState, pos: Sequence[Any], vel: Sequence[Any],
                  g: PositionGains) -> tuple[Vec3, Vec3]:
    """Loop 1 (translational kinematics), NED.

    Returns the velocity command ``v_c = v_ref + K (p_ref - p)`` (m/s) and its
    time derivative ``a_ff = a_ref + K (v_ref - v)`` (m/s^2), the feed-forward of loop 2.
    """
    K = (g.K_x, g.K_y, g.K_z)
    v_c = tuple(ref.vel[i] + K[i] * (ref.pos[i] - pos[i]) for i in range(3))
    a_ff = tuple(ref.acc[i] + K[i] * (ref.vel[i] - vel[i]) for i in range(3))
    return v_c, a_ff  # type: ignore[return-value]


def path_frame(V: Any, gamma: Any, chi: Any, psi: Any, ls: LowSpeed, ops: Any = MATH) -> tuple[Any, Any]:
    """Flight-path angles (gamma_k, chi_k) (rad) the attitude command is built on.

    The course chi is ill defined when the *horizontal* speed V cos(gamma) is
    small (hover, and also a vertical climb at any speed), gamma when V itself
    is: each is blended linearly, continuous in the speeds, from the measured
    value to its fallback (chi to ``psi``, the held course or heading; gamma to
    0): gamma between ``V_heading_hi`` and ``V_heading_lo`` of V, chi between
    ``V_course_hi`` and ``V_course_lo`` of V cos(gamma).  The course band is the
    wider one: at a few m/s a side gust turns the measured course by tens of
    degrees, and an attitude command that followed it would ask for yawing
    moments far beyond the hover yaw authority.  The allocator's stage 1
    receives this frame with the demand, so both sides read alpha_c, beta_c,
    mu_c in one frame.
    """

    def weight(speed: Any, lo: Any, hi: Any) -> Any:
        return ops.fmin(ops.fmax((speed - lo) / (hi - lo), 0.0), 1.0)

    wg = weight(V, ls.V_heading_lo, ls.V_heading_hi)
    wc = weight(V * ops.cos(gamma), ls.V_course_lo, ls.V_course_hi)
    return wg * gamma, ops.if_else(wc >= 1.0, chi, psi + wc * _wrap(chi - psi, ops))


def translational_dynamics(v_c: Sequence[Any], a_ff: Sequence[Any], vel: Sequence[Any],
                           gamma: Any, chi: Any, g: VelocityGains, ops: Any = MATH) -> Vec3:
    """Loop 2 (Eq. 1, robust form): desired NED acceleration (m/s^2).

    ``a_des = a_ff + L_gk diag(K_V, K_chi, K_gamma) L_kg (v_c - v)``, the velocity
    error resolved in the flight-path frame of (gamma, chi) (rad).
    """
    L = frames.L_kg(gamma, chi, ops)
    ev = frames.matvec(L, (v_c[0] - vel[0], v_c[1] - vel[1], v_c[2] - vel[2]))
    fb = frames.matvec(frames.transpose(L), (g.K_V * ev[0], g.K_chi * ev[1], g.K_gamma * ev[2]))
    return (a_ff[0] + fb[0], a_ff[1] + fb[1], a_ff[2] + fb[2])


def path_rates(a_des: Sequence[Any], V: Any, gamma: Any, chi: Any, V_min: Any, ops: Any = MATH) -> Vec3:
    """Eq. 2 left-hand side solved for (Vdot_des, chidot_des, gammadot_des).

    ``[Vdot, V chidot cos(gamma), -V gammadot] = L_kg a_des``; the divisors are
    kept at or above ``V_min`` (m/s) so the rates stay finite at V = 0.
    """
    a_k = frames.matvec(frames.L_kg(gamma, chi, ops), a_des)
    Vh = ops.fmax(V * ops.cos(gamma), V_min)
    return (a_k[0], a_k[1] / Vh, -a_k[2] / ops.fmax(V, V_min))


def commanded_attitude(gamma_k: Any, chi_k: Any, alpha_c: Any, beta_c: Any, mu_c: Any,
                       ops: Any = MATH) -> frames.Mat:
    """Commanded earth-to-body matrix ``L_bg = L_ba(alpha_c, beta_c) L_ak(mu_c) L_kg(gamma_k, chi_k)``."""
    return frames.matmul(frames.L_ba(alpha_c, beta_c, ops),
                         frames.matmul(frames.L_ak(mu_c, ops), frames.L_kg(gamma_k, chi_k, ops)))


def _select(cond: Any, a: Sequence[Any], b: Sequence[Any], ops: Any) -> tuple[Any, ...]:
    return tuple(ops.if_else(cond, x, y) for x, y in zip(a, b, strict=True))


def rotation_vector(M: frames.Mat, ops: Any = MATH) -> Vec3:
    """Rotation vector (rad) of a passive rotation matrix M (frame a to frame b).

    For ``M = Rx(e)`` it is ``(e, 0, 0)``; exact log map, angle in [0, pi].
    """
    v = (0.5 * (M[1][2] - M[2][1]), 0.5 * (M[2][0] - M[0][2]), 0.5 * (M[0][1] - M[1][0]))
    s = ops.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    c = 0.5 * (M[0][0] + M[1][1] + M[2][2] - 1.0)
    # Half-turn: axis from the symmetric part about the largest diagonal entry (rare; any
    # consistent axis will do).
    d = [M[i][i] for i in range(3)]
    turns = []
    for i in range(3):
        ai = ops.sqrt(ops.fmax(0.5 * (d[i] + 1.0), 0.0))
        den = ops.if_else(ai > 0.0, 2.0 * ai, 1.0)
        axis = [ai if j == i else ops.if_else(ai > 0.0, 0.5 * (M[i][j] + M[j][i]) / den, 0.0) for j in range(3)]
        turns.append((math.pi * axis[0], math.pi * axis[1], math.pi * axis[2]))
    half = _select((d[0] >= d[1]) * (d[0] >= d[2]), turns[0], _select(d[1] >= d[2], turns[1], turns[2], ops), ops)
    small = s < 1e-12
    k = ops.atan2(s, c) / ops.if_else(small, 1.0, s)
    return _select(small, _select(c > 0.0, v, half, ops), (k * v[0], k * v[1], k * v[2]), ops)  # type: ignore[return-value]


def attitude_error(L_bg_c: frames.Mat, L_bg: frames.Mat, ops: Any = MATH) -> Vec3:
    """Rotation vector (rad, measured body axes) taking the measured body frame to the commanded one."""
    return rotation_vector(frames.matmul(L_bg_c, frames.transpose(L_bg)), ops)


def rate_loop(omega_c: Sequence[Any], omega: Sequence[Any], g: RateGains) -> Vec3:
    """Eq. 3: desired body angular acceleration (rad/s^2)."""
    return (g.K_p * (omega_c[0] - omega[0]), g.K_q * (omega_c[1] - omega[1]),
            g.K_r * (omega_c[2] - omega[2]))


def moment_demand(pdot_des: Sequence[Any], omega: Sequence[Any], V: Any, alpha: Any,
                  beta: Any, vp: VehicleParams, aero: AeroModel, ops: Any = MATH) -> Vec3:
    """Eq. 4: ``[l_c, m_c, n_c] = I pdot_des + w x (I w) - [l_A, m_A, n_A]`` (N m, body axes)."""
    I = vp.inertia
    Iw = frames.matvec(I, omega)
    gyro = frames.cross(omega, Iw)
    Ia = frames.matvec(I, pdot_des)
    lA, mA, nA = aero.airframe_moments(V, alpha, beta, omega[0], omega[1], omega[2], ops)
    return (Ia[0] + gyro[0] - lA, Ia[1] + gyro[1] - mA, Ia[2] + gyro[2] - nA)


def zoh_damping_factors(omega: Sequence[Any], V: Any, alpha: Any, beta: Any, vp: VehicleParams,
                        aero: AeroModel, dt: Any, ops: Any = MATH) -> Vec3:
    """Per-axis gain that makes a moment held over ``dt`` give the rate increment ``pdot_des dt``.

    Within one control period the airframe damping keeps acting on the changing
    rate, ``w_i' = u_i + lambda_i (w_i - w_i,k)`` with ``lambda_i = (dM_A,i / dw_i) /
    I_ii`` (1/s, from central differences of the aero model), so a held demand
    ``u_i`` only achieves ``u_i (exp(lambda_i dt) - 1) / lambda_i`` per period.  The
    factor ``lambda_i dt / (exp(lambda_i dt) - 1)`` (1 for lambda_i = 0) undoes that:
    at 20 m/s the roll damping is about -20 /s, faster than the rate loop, and
    without it the roll-rate time constant would be about 30 % long.
    """
    inertia = (vp.mass.Ixx, vp.mass.Iyy, vp.mass.Izz)
    eps = 1e-3
    out = []
    for i in range(3):
        wp, wm = list(omega), list(omega)
        wp[i] += eps
        wm[i] -= eps
        dM = (aero.airframe_moments(V, alpha, beta, *wp, ops)[i] - aero.airframe_moments(V, alpha, beta, *wm, ops)[i])
        x = dM / (2.0 * eps) / inertia[i] * dt
        small = ops.fabs(x) < 1e-9
        out.append(ops.if_else(small, 1.0, x / ops.if_else(small, 1.0, ops.expm1(x))))
    return (out[0], out[1], out[2])


# --------------------------------------------------------------------------- one cycle, state in and out
MEMORY_NAMES = ("has_attitude", *(f"L_c_prev{i}{j}" for i in range(3) for j in range(3)),
                "has_previous", "vx_prev", "vy_prev", "vz_prev", "ax_prev", "ay_prev", "az_prev",
                "dx_hat", "dy_hat", "dz_hat", "has_course", "chi_hold")
"""The controller's state between cycles: the previous commanded attitude (for the rate
feed-forward), the previous velocity and demand with the observer's estimate, and the held
course of the flight-path frame; each ``has_*`` is 1 once its part has been set."""
_L, _VA, _D, _CHI = 1, 11, 17, 20
CYCLE_INPUTS = ("x_c", "y_c", "z_c", "vx_c", "vy_c", "vz_c", "ax_c", "ay_c", "az_c",
                *(f.name for f in fields(FlightState)), "alpha_c", "beta_c", "mu_c")
"""The inputs of one cycle, in :func:`cycle_function`'s order (after the memory): the
reference, the measured state and stage 1's wind angles."""
CYCLE_OUTPUTS = ("Vdot_des", "chidot_des", "gammadot_des", "p_c", "q_c", "r_c", "l_c", "m_c", "n_c",
                 "ax_des", "ay_des", "az_des", "gamma_k", "chi_k")
"""What one cycle gives (:func:`cycle_function`'s ``y``): the demands of both stages and the frame."""


def initial_memory() -> list[float]:
    """The state of a controller that has run no cycle."""
    return [0.0] * len(MEMORY_NAMES)


def _frame(memory: Sequence[Any], s: FlightState, ls: LowSpeed, ops: Any) -> tuple[Any, Any]:
    """The flight-path frame (gamma_k, chi_k) of this cycle (rad), see :func:`path_frame`.

    The fallback course is the frame's own course of the previous cycle (the heading psi on
    the first), so at low horizontal speed the frame holds its course instead of following
    psi, which is itself ill defined when the body stands near vertical (strategy 2 near
    hover pitches up to ~85 deg).
    """
    hold = ops.if_else(memory[_CHI] > 0.5, memory[_CHI + 1], s.psi)
    return path_frame(s.V, s.gamma, s.chi, hold, ls, ops)


def _limit_norm(v: Sequence[Any], limit: Any, ops: Any) -> list[Any]:
    """``v`` scaled down to the Euclidean norm ``limit`` where it is longer."""
    n = ops.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])  # products: CasADi's squares (** is pow())
    return [ops.if_else(n > limit, x * limit / ops.if_else(n > limit, n, 1.0), x) for x in v]


def outer_loops(memory: Sequence[Any], ref: ReferenceState, s: FlightState, cfg: ControllerConfig, dt: Any,
                ops: Any = MATH) -> tuple[OuterCommand, list[Any]]:
    """Loops 1-2: reference and measured state to the stage-1 demand; the memory after."""
    mem = list(memory)
    pos, vel = (s.x, s.y, s.z), (s.vx, s.vy, s.vz)
    v_c, a_ff = position_loop(ref, pos, vel, cfg.position)
    gk, ck = _frame(mem, s, cfg.low_speed, ops)
    mem[_CHI], mem[_CHI + 1] = 1.0, ck
    a_nom = translational_dynamics(v_c, a_ff, vel, gk, ck, cfg.velocity, ops)
    # The observer: the achieved acceleration (finite difference of the velocity) against the
    # previous demand, filtered; it waits for a previous cycle, and stays zero when disabled.
    ob = cfg.dob
    k = 1.0 - ops.exp(-dt / ob.tau)
    d0, v_prev, a_prev = mem[_D:_D + 3], mem[_VA:_VA + 3], mem[_VA + 3:_VA + 6]
    d = _limit_norm([d0[i] + k * ((vel[i] - v_prev[i]) / dt - a_prev[i] - d0[i]) for i in range(3)], ob.a_max, ops)
    on = ob.enabled > 0.5
    d_hat = _select(on * (mem[_VA - 1] > 0.5), d, d0, ops)
    mem[_D:_D + 3] = d_hat
    d_hat = _select(on, d_hat, (0.0, 0.0, 0.0), ops)
    a_des = _limit_norm([a_nom[i] - d_hat[i] for i in range(3)], cfg.limits.a_max, ops)
    mem[_VA - 1], mem[_VA:_VA + 3], mem[_VA + 3:_VA + 6] = 1.0, vel, a_des
    Vdot, chidot, gammadot = path_rates(a_des, s.V, s.gamma, s.chi, cfg.low_speed.V_min, ops)
    return OuterCommand(Vdot, chidot, gammadot, tuple(a_des), v_c, d_hat, gk, ck), mem  # type: ignore[arg-type]


def rate_dynamics(s: FlightState, omega_c: Sequence[Any], g: RateGains, vp: VehicleParams, aero: AeroModel,
                  dt: Any, ops: Any = MATH) -> tuple[Vec3, Vec3]:
    """Loop 4 alone: Eq. 3 (with the sampled-data damping correction) and Eq. 4.

    Returns ``pdot_des`` (rad/s^2) and ``(l_c, m_c, n_c)`` (N m, body axes).
    """
    omega = (s.p, s.q, s.r)
    pdot = rate_loop(omega_c, omega, g)
    k = zoh_damping_factors(omega, s.V, s.alpha, s.beta, vp, aero, dt, ops)
    pdot = _select(g.zoh_comp > 0.5, (pdot[0] * k[0], pdot[1] * k[1], pdot[2] * k[2]), pdot, ops)  # type: ignore[assignment]
    return pdot, moment_demand(pdot, omega, s.V, s.alpha, s.beta, vp, aero, ops)


def inner_loops(memory: Sequence[Any], s: FlightState, alpha_c: Any, beta_c: Any, mu_c: Any,
                cfg: ControllerConfig, vp: VehicleParams, aero: AeroModel, dt: Any,
                ops: Any = MATH) -> tuple[InnerCommand, list[Any]]:
    """Loops 3-4: stage 1's wind-angle command to body-rate command and moment demand; the memory after."""
    mem = list(memory)
    att = cfg.attitude
    gk, ck = _frame(mem, s, cfg.low_speed, ops)
    L_c = commanded_attitude(gk, ck, alpha_c, beta_c, mu_c, ops)
    L_b = frames.euler_to_dcm(s.phi, s.theta, s.psi, ops)
    e = attitude_error(L_c, L_b, ops)
    # rate feed-forward: the angular velocity of the commanded frame since the last cycle,
    # commanded axes -> measured body axes
    L_prev = [mem[_L + 3 * i:_L + 3 * i + 3] for i in range(3)]
    w = rotation_vector(frames.matmul(L_c, frames.transpose(L_prev)), ops)
    w = tuple(_sat(wi / dt, att.rate_ff_max, ops) for wi in w)  # type: ignore[assignment]
    ff = frames.matvec(frames.transpose(frames.matmul(L_c, frames.transpose(L_b))), w)
    ff = _select((att.rate_ff > 0.5) * (mem[_L - 1] > 0.5), ff, (0.0, 0.0, 0.0), ops)  # type: ignore[assignment]
    mem[_L - 1], mem[_L:_L + 9] = 1.0, [L_c[i][j] for i in range(3) for j in range(3)]
    K = (att.K_x, att.K_y, att.K_z)
    omega_c = tuple(_sat(ff[i] + K[i] * e[i], att.omega_max, ops) for i in range(3))
    pdot, (l_c, m_c, n_c) = rate_dynamics(s, omega_c, cfg.rate, vp, aero, dt, ops)
    return InnerCommand(omega_c[0], omega_c[1], omega_c[2], l_c, m_c, n_c, e, pdot), mem


def cycle(memory: Sequence[Any], ref: ReferenceState, s: FlightState, alpha_c: Any, beta_c: Any, mu_c: Any,
          cfg: ControllerConfig, vp: VehicleParams, aero: AeroModel, dt: Any,
          ops: Any = MATH) -> tuple[list[Any], list[Any]]:
    """One control cycle, both halves on ``(alpha_c, beta_c, mu_c)``: :data:`CYCLE_OUTPUTS` and the memory after."""
    outer, mem = outer_loops(memory, ref, s, cfg, dt, ops)
    inner, mem = inner_loops(mem, s, alpha_c, beta_c, mu_c, cfg, vp, aero, dt, ops)
    y = [outer.Vdot_des, outer.chidot_des, outer.gammadot_des, inner.p_c, inner.q_c, inner.r_c,
         inner.l_c, inner.m_c, inner.n_c, *outer.a_des, outer.gamma_k, outer.chi_k]
    return y, mem


# --------------------------------------------------------------------------- stateful controller
class NDIController:
    """The four cascaded NDI loops with their small state (:data:`MEMORY_NAMES`).

    Parameters
    ----------
    config : controller tuning (default ``data/controller.toml``).
    params : vehicle data (inertia, aero) used by the inversion of Eq. 4.
    aero : aerodynamic model for ``l_A, m_A, n_A`` (default: the shared full-envelope model).
    dt : control period (s); default ``config.timing.dt``.
    codegen : how :meth:`cycle` runs the cycle's graph (:mod:`.codegen` modes: ``"auto"`` compiled
        where a library is found or can be compiled, else CasADi's interpreter; ``"never"``
        interpreted); with another aero model than the default, the float laws.

    :meth:`cycle` is what the FMU runs; :meth:`step_outer` and :meth:`step_inner` are the same
    laws on floats, in two halves (for an allocation in between).
    """

    def __init__(self, config: ControllerConfig | None = None, params: VehicleParams | None = None,
                 aero: AeroModel | None = None, dt: float | None = None, codegen: str | None = None) -> None:
        self.config = config if config is not None else default_config()
        self.params = params if params is not None else default_params()
        self._default_aero = aero is None
        self.aero = aero if aero is not None else FullEnvelopeAero(
            self.params.aero, self.params.geometry, self.params.environment)
        self.dt = float(dt) if dt is not None else self.config.timing.dt
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"controller period dt = {self.dt} must be a positive number")
        self.codegen = codegen if codegen is not None else _codegen.default_mode()
        self._graph: Any = None
        self._p = [*self.config.to_flat().values(), *self.params.to_flat().values()]
        self.reset()

    def reset(self) -> None:
        """Forget the previous commanded attitude, the observer state and the held course."""
        self.memory: list[Any] = initial_memory()

    def frame(self, s: FlightState) -> tuple[float, float]:
        """The flight-path frame (gamma_k, chi_k) of this cycle (rad), see :func:`path_frame`."""
        return _frame(self.memory, s, self.config.low_speed, MATH)

    # ---- loops 1 and 2
    def step_outer(self, ref: ReferenceState, s: FlightState) -> OuterCommand:
        """Loops 1-2: reference and measured state to the stage-1 demand."""
        _check_inputs(ref, s)
        outer, self.memory = outer_loops(self.memory, ref, s, self.config, self.dt)
        return outer

    # ---- loops 3 and 4
    def step_inner(self, s: FlightState, alpha_c: float, beta_c: float, mu_c: float) -> InnerCommand:
        """Loops 3-4: stage 1's wind-angle command to body-rate command and moment demand."""
        _check_inputs(None, s, alpha_c, beta_c, mu_c)
        inner, self.memory = inner_loops(self.memory, s, alpha_c, beta_c, mu_c, self.config, self.params,
                                         self.aero, self.dt)
        return inner

    def rate_dynamics(self, s: FlightState, omega_c: Sequence[float]) -> tuple[Vec3, Vec3]:
        """Loop 4 alone (:func:`rate_dynamics` with this controller's tuning, vehicle and period)."""
        return rate_dynamics(s, omega_c, self.config.rate, self.params, self.aero, self.dt)

    def step(self, ref: ReferenceState, s: FlightState, alpha_c: float, beta_c: float,
             mu_c: float) -> tuple[OuterCommand, InnerCommand]:
        """Both halves with a given ``(alpha_c, beta_c, mu_c)`` (e.g. last step's stage-1 output)."""
        return self.step_outer(ref, s), self.step_inner(s, alpha_c, beta_c, mu_c)

    def cycle(self, ref: ReferenceState, s: FlightState, alpha_c: float, beta_c: float,
              mu_c: float) -> list[float]:
        """One cycle as :meth:`step` computes it, through the graph of :func:`cycle_function`: :data:`CYCLE_OUTPUTS`."""
        _check_inputs(ref, s, alpha_c, beta_c, mu_c)
        if not self._default_aero:
            y, self.memory = cycle(self.memory, ref, s, alpha_c, beta_c, mu_c, self.config, self.params,
                                   self.aero, self.dt)
            return [float(v) for v in y]
        if self._graph is None:
            self._graph = _cycle_graph(self.codegen)
        z = self._graph.z
        z[:] = [*self.memory, *ref.pos, *ref.vel, *ref.acc, *(getattr(s, f.name) for f in fields(FlightState)),
                alpha_c, beta_c, mu_c, self.dt, *self._p]
        self._graph.trigger()
        out = self._graph.res.tolist()
        self.memory = out[len(CYCLE_OUTPUTS):]
        return out[:len(CYCLE_OUTPUTS)]


def _check_inputs(ref: ReferenceState | None, s: FlightState, *angles: float) -> None:
    s.check_finite()
    for name, vec in (() if ref is None else (("pos", ref.pos), ("vel", ref.vel), ("acc", ref.acc))):
        if not all(math.isfinite(v) for v in vec):
            raise InputError(f"controller reference {name} = {vec} is not finite")
    for name, v in zip(("alpha_c", "beta_c", "mu_c"), angles, strict=False):
        if not math.isfinite(v):
            raise InputError(f"controller input '{name}' = {v} is not finite")


def cycle_function() -> Any:
    """:func:`cycle` as one CasADi function of packed ``z = (memory, inputs, dt, tuning, vehicle)`` to
    ``(y, memory)`` packed, default aero model: inputs :data:`CYCLE_INPUTS`, tuning and vehicle in ``to_flat`` order.
    """
    import casadi as ca

    from .ops import casadi_ops
    from .plant import symbolic_params

    ops = casadi_ops()
    cfg, csyms = symbolic_config(lambda name: ca.SX.sym(name))
    vp, psyms = symbolic_params(lambda name: ca.SX.sym(name))
    MEM, REF = ca.SX.sym("memory", len(MEMORY_NAMES)), ca.SX.sym("ref", 9)
    S, ANG, DT = ca.SX.sym("state", len(fields(FlightState))), ca.SX.sym("angles", 3), ca.SX.sym("dt")
    ref = ReferenceState(*(tuple(REF[3 * i + j] for j in range(3)) for i in range(3)))
    s = FlightState(*(S[i] for i in range(S.numel())))
    aero = FullEnvelopeAero(vp.aero, vp.geometry, vp.environment)
    y, mem = cycle([MEM[i] for i in range(MEM.numel())], ref, s, ANG[0], ANG[1], ANG[2], cfg, vp, aero, DT, ops)
    Z = ca.vertcat(MEM, REF, S, ANG, DT, *csyms, *psyms)
    return ca.Function("controller_cycle", [Z], [ca.vertcat(*y, *mem)], ["z"], ["y_memory"])


def cycle_library(compile_into: Any = None) -> Any:
    """Library file of :func:`cycle_function` (found, or compiled; :mod:`.codegen`)."""
    name = "controller_cycle"
    lib = _codegen.library_name(name, _codegen.package_fingerprint() + name)
    return _codegen.find_or_compile(lib, lambda: _codegen.generate_c(cycle_function()), compile_into, name)


class _Graph:
    """The cycle's function bound once to its packed input and output arrays."""

    def __init__(self, fn: Any) -> None:
        (self.z,), (self.res,), self.buf, self.trigger = _codegen.bind(fn)


_GRAPHS: dict[str, _Graph] = {}


def _cycle_graph(mode: str) -> _Graph:
    """The cycle's function, compiled under ``mode`` or interpreted, shared by the process (it holds no state)."""
    g = _GRAPHS.get(mode)
    if g is None:
        fn = _codegen.compiled_or_none(mode, "controller cycle",
                                       lambda: _codegen.load("controller_cycle", cycle_library()))
        g = _GRAPHS[mode] = _Graph(fn if fn is not None else cycle_function())
    return g


def outputs_dict(outer: OuterCommand, inner: InnerCommand) -> dict[str, float]:
    """The controller's public outputs (names of ``signals.CONTROLLER_OUTPUTS``)."""
    return {
        "Vdot_des": outer.Vdot_des, "chidot_des": outer.chidot_des, "gammadot_des": outer.gammadot_des,
        "p_c": inner.p_c, "q_c": inner.q_c, "r_c": inner.r_c,
        "l_c": inner.l_c, "m_c": inner.m_c, "n_c": inner.n_c,
    }


__all__ = [
    "ReferenceState", "FlightState", "OuterCommand", "InnerCommand", "NDIController",
    "position_loop", "path_frame", "translational_dynamics", "path_rates", "commanded_attitude",
    "rotation_vector", "attitude_error", "rate_loop", "moment_demand", "outputs_dict",
    "MEMORY_NAMES", "CYCLE_INPUTS", "CYCLE_OUTPUTS", "initial_memory", "outer_loops", "inner_loops",
    "rate_dynamics", "cycle", "cycle_function", "cycle_library",
]
