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

:class:`NDIController` holds the little state there is (previous commanded
attitude for the rate feed-forward, the observer) and can be called in two
halves: :meth:`NDIController.step_outer` (loops 1-2, giving ``Vdot_des,
chidot_des, gammadot_des`` for stage 1) and :meth:`NDIController.step_inner`
(loops 3-4, from stage 1's ``alpha_c, beta_c, mu_c`` to ``p_c, q_c, r_c, l_c,
m_c, n_c`` for stage 2).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from functools import lru_cache

from . import frames
from .aero import AeroModel, FullEnvelopeAero
from .data_tables import ParamInfo, flat_of, read_data_table, records_from_flat
from .errors import InputError, ParameterError
from .params import VehicleParams, default_params

Vec3 = tuple[float, float, float]


# --------------------------------------------------------------------------- gains
@dataclass(frozen=True)
class Timing:
    dt: float


@dataclass(frozen=True)
class PositionGains:
    K_x: float
    K_y: float
    K_z: float


@dataclass(frozen=True)
class VelocityGains:
    K_V: float
    K_chi: float
    K_gamma: float


@dataclass(frozen=True)
class AttitudeGains:
    K_x: float
    K_y: float
    K_z: float
    rate_ff: float
    rate_ff_max: float
    omega_max: float


@dataclass(frozen=True)
class RateGains:
    K_p: float
    K_q: float
    K_r: float
    zoh_comp: float


@dataclass(frozen=True)
class LowSpeed:
    V_min: float
    V_heading_hi: float
    V_heading_lo: float
    V_course_hi: float
    V_course_lo: float


@dataclass(frozen=True)
class Observer:
    enabled: float
    tau: float
    a_max: float


@dataclass(frozen=True)
class Limits:
    a_max: float


_GROUPS: dict[str, type] = {
    "timing": Timing, "position": PositionGains, "velocity": VelocityGains, "attitude": AttitudeGains,
    "rate": RateGains, "low_speed": LowSpeed, "dob": Observer, "limits": Limits,
}

_POSITIVE = {
    "timing.dt", "position.K_x", "position.K_y", "position.K_z", "velocity.K_V", "velocity.K_chi",
    "velocity.K_gamma", "attitude.K_x", "attitude.K_y", "attitude.K_z", "attitude.rate_ff_max",
    "attitude.omega_max", "rate.K_p", "rate.K_q", "rate.K_r", "low_speed.V_min",
    "low_speed.V_heading_hi", "dob.tau", "limits.a_max",
}


@dataclass(frozen=True)
class ControllerConfig:
    """All controller tuning in SI units (gains in 1/s, angles in rad)."""

    timing: Timing
    position: PositionGains
    velocity: VelocityGains
    attitude: AttitudeGains
    rate: RateGains
    low_speed: LowSpeed
    dob: Observer
    limits: Limits

    def to_flat(self) -> dict[str, float]:
        """Flat ``{"group.key": SI value}`` mapping (the FMU parameter names)."""
        return flat_of(self, _GROUPS)

    def replace(self, overrides: Mapping[str, float]) -> ControllerConfig:
        """A copy with flat-named values (SI) replaced and checked."""
        flat = self.to_flat()
        for key, val in overrides.items():
            if key not in flat:
                raise ParameterError(f"unknown controller parameter '{key}'")
            flat[key] = float(val)
        return ControllerConfig.from_flat(flat)

    @staticmethod
    def from_flat(flat: Mapping[str, float]) -> ControllerConfig:
        cfg = ControllerConfig(**records_from_flat(_GROUPS, flat, "controller", _POSITIVE))
        ls = cfg.low_speed
        if not 0.0 <= ls.V_heading_lo < ls.V_heading_hi:
            raise ParameterError("low_speed.V_heading_lo must be in [0, low_speed.V_heading_hi)")
        if not 0.0 <= ls.V_course_lo < ls.V_course_hi:
            raise ParameterError("low_speed.V_course_lo must be in [0, low_speed.V_course_hi)")
        return cfg

    def time_constants(self) -> dict[str, Vec3]:
        """Designed closed-loop time constant 1/K (s) of each loop, per axis."""
        p, v, a, r = self.position, self.velocity, self.attitude, self.rate
        return {
            "position": (1 / p.K_x, 1 / p.K_y, 1 / p.K_z),
            "velocity": (1 / v.K_V, 1 / v.K_chi, 1 / v.K_gamma),
            "attitude": (1 / a.K_x, 1 / a.K_y, 1 / a.K_z),
            "rate": (1 / r.K_p, 1 / r.K_q, 1 / r.K_r),
        }


@lru_cache(maxsize=1)
def controller_param_table() -> tuple[ParamInfo, ...]:
    """Every controller parameter (SI value, unit, source), in file order."""
    return read_data_table("controller.toml", tuple(_GROUPS))


@lru_cache(maxsize=1)
def default_config() -> ControllerConfig:
    """The tuning of ``data/controller.toml``."""
    return ControllerConfig.from_flat({p.name: p.value for p in controller_param_table()})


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
def _sat(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def position_loop(ref: ReferenceState, pos: Sequence[float], vel: Sequence[float],
                  g: PositionGains) -> tuple[Vec3, Vec3]:
    """Loop 1 (translational kinematics), NED.

    Returns the velocity command ``v_c = v_ref + K (p_ref - p)`` (m/s) and its
    time derivative ``a_ff = a_ref + K (v_ref - v)`` (m/s^2), the feed-forward of loop 2.
    """
    K = (g.K_x, g.K_y, g.K_z)
    v_c = tuple(ref.vel[i] + K[i] * (ref.pos[i] - pos[i]) for i in range(3))
    a_ff = tuple(ref.acc[i] + K[i] * (ref.vel[i] - vel[i]) for i in range(3))
    return v_c, a_ff  # type: ignore[return-value]


def path_frame(V: float, gamma: float, chi: float, psi: float, ls: LowSpeed) -> tuple[float, float]:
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

    def weight(speed: float, lo: float, hi: float) -> float:
        return min(max((speed - lo) / (hi - lo), 0.0), 1.0)

    wg = weight(V, ls.V_heading_lo, ls.V_heading_hi)
    wc = weight(V * math.cos(gamma), ls.V_course_lo, ls.V_course_hi)
    return wg * gamma, chi if wc >= 1.0 else psi + wc * _wrap(chi - psi)


def translational_dynamics(v_c: Sequence[float], a_ff: Sequence[float], vel: Sequence[float],
                           gamma: float, chi: float, g: VelocityGains) -> Vec3:
    """Loop 2 (Eq. 1, robust form): desired NED acceleration (m/s^2).

    ``a_des = a_ff + L_gk diag(K_V, K_chi, K_gamma) L_kg (v_c - v)``, the velocity
    error resolved in the flight-path frame of (gamma, chi) (rad).
    """
    L = frames.L_kg(gamma, chi)
    ev = frames.matvec(L, (v_c[0] - vel[0], v_c[1] - vel[1], v_c[2] - vel[2]))
    fb = frames.matvec(frames.transpose(L), (g.K_V * ev[0], g.K_chi * ev[1], g.K_gamma * ev[2]))
    return (a_ff[0] + fb[0], a_ff[1] + fb[1], a_ff[2] + fb[2])


def path_rates(a_des: Sequence[float], V: float, gamma: float, chi: float, V_min: float) -> Vec3:
    """Eq. 2 left-hand side solved for (Vdot_des, chidot_des, gammadot_des).

    ``[Vdot, V chidot cos(gamma), -V gammadot] = L_kg a_des``; the divisors are
    kept at or above ``V_min`` (m/s) so the rates stay finite at V = 0.
    """
    a_k = frames.matvec(frames.L_kg(gamma, chi), a_des)
    Vh = max(V * math.cos(gamma), V_min)
    return (a_k[0], a_k[1] / Vh, -a_k[2] / max(V, V_min))


def commanded_attitude(gamma_k: float, chi_k: float, alpha_c: float, beta_c: float,
                       mu_c: float) -> frames.Mat:
    """Commanded earth-to-body matrix ``L_bg = L_ba(alpha_c, beta_c) L_ak(mu_c) L_kg(gamma_k, chi_k)``."""
    return frames.matmul(frames.L_ba(alpha_c, beta_c),
                         frames.matmul(frames.L_ak(mu_c), frames.L_kg(gamma_k, chi_k)))


def rotation_vector(M: frames.Mat) -> Vec3:
    """Rotation vector (rad) of a passive rotation matrix M (frame a to frame b).

    For ``M = Rx(e)`` it is ``(e, 0, 0)``; exact log map, angle in [0, pi].
    """
    v = (0.5 * (M[1][2] - M[2][1]), 0.5 * (M[2][0] - M[0][2]), 0.5 * (M[0][1] - M[1][0]))
    s = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    c = 0.5 * (M[0][0] + M[1][1] + M[2][2] - 1.0)
    if s < 1e-12:
        if c > 0.0:
            return v
        # Half-turn: axis from the symmetric part (rare; any consistent axis will do).
        d = [M[i][i] for i in range(3)]
        i = max(range(3), key=lambda k: d[k])
        axis = [0.0, 0.0, 0.0]
        axis[i] = math.sqrt(max(0.5 * (d[i] + 1.0), 0.0))
        for j in range(3):
            if j != i and axis[i] > 0.0:
                axis[j] = 0.5 * (M[i][j] + M[j][i]) / (2.0 * axis[i])
        return (math.pi * axis[0], math.pi * axis[1], math.pi * axis[2])
    k = math.atan2(s, c) / s
    return (k * v[0], k * v[1], k * v[2])


def attitude_error(L_bg_c: frames.Mat, L_bg: frames.Mat) -> Vec3:
    """Rotation vector (rad, measured body axes) taking the measured body frame to the commanded one."""
    return rotation_vector(frames.matmul(L_bg_c, frames.transpose(L_bg)))


def rate_loop(omega_c: Sequence[float], omega: Sequence[float], g: RateGains) -> Vec3:
    """Eq. 3: desired body angular acceleration (rad/s^2)."""
    return (g.K_p * (omega_c[0] - omega[0]), g.K_q * (omega_c[1] - omega[1]),
            g.K_r * (omega_c[2] - omega[2]))


def moment_demand(pdot_des: Sequence[float], omega: Sequence[float], V: float, alpha: float,
                  beta: float, vp: VehicleParams, aero: AeroModel) -> Vec3:
    """Eq. 4: ``[l_c, m_c, n_c] = I pdot_des + w x (I w) - [l_A, m_A, n_A]`` (N m, body axes)."""
    I = vp.inertia
    Iw = frames.matvec(I, omega)
    gyro = frames.cross(omega, Iw)
    Ia = frames.matvec(I, pdot_des)
    lA, mA, nA = aero.airframe_moments(V, alpha, beta, omega[0], omega[1], omega[2])
    return (Ia[0] + gyro[0] - lA, Ia[1] + gyro[1] - mA, Ia[2] + gyro[2] - nA)


def zoh_damping_factors(omega: Sequence[float], V: float, alpha: float, beta: float, vp: VehicleParams,
                        aero: AeroModel, dt: float) -> Vec3:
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
        dM = (aero.airframe_moments(V, alpha, beta, *wp)[i] - aero.airframe_moments(V, alpha, beta, *wm)[i])
        x = dM / (2.0 * eps) / inertia[i] * dt
        out.append(1.0 if abs(x) < 1e-9 else x / math.expm1(x))
    return (out[0], out[1], out[2])


# --------------------------------------------------------------------------- stateful controller
class NDIController:
    """The four cascaded NDI loops with their small state.

    Parameters
    ----------
    config : controller tuning (default ``data/controller.toml``).
    params : vehicle data (inertia, aero) used by the inversion of Eq. 4.
    aero : aerodynamic model for ``l_A, m_A, n_A`` (default: the shared full-envelope model).
    dt : control period (s); default ``config.timing.dt``.
    """

    def __init__(self, config: ControllerConfig | None = None, params: VehicleParams | None = None,
                 aero: AeroModel | None = None, dt: float | None = None) -> None:
        self.config = config if config is not None else default_config()
        self.params = params if params is not None else default_params()
        self.aero = aero if aero is not None else FullEnvelopeAero(
            self.params.aero, self.params.geometry, self.params.environment)
        self.dt = float(dt) if dt is not None else self.config.timing.dt
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"controller period dt = {self.dt} must be a positive number")
        self.reset()

    def reset(self) -> None:
        """Forget the previous commanded attitude and the observer state."""
        self._L_c_prev: frames.Mat | None = None
        self._v_prev: Vec3 | None = None
        self._a_prev: Vec3 | None = None
        self._d_hat: Vec3 = (0.0, 0.0, 0.0)
        self._chi_hold: float | None = None

    def frame(self, s: FlightState) -> tuple[float, float]:
        """The flight-path frame (gamma_k, chi_k) of this cycle (rad), see :func:`path_frame`.

        The fallback course is the frame's own course of the previous cycle (the
        heading psi on the first), so at low horizontal speed the frame holds its
        course instead of following psi, which is itself ill defined when the
        body stands near vertical (strategy 2 near hover pitches up to ~85 deg).
        """
        hold = s.psi if self._chi_hold is None else self._chi_hold
        return path_frame(s.V, s.gamma, s.chi, hold, self.config.low_speed)

    # ---- loops 1 and 2
    def step_outer(self, ref: ReferenceState, s: FlightState) -> OuterCommand:
        """Loops 1-2: reference and measured state to the stage-1 demand."""
        s.check_finite()
        for name, vec in (("pos", ref.pos), ("vel", ref.vel), ("acc", ref.acc)):
            if not all(math.isfinite(v) for v in vec):
                raise InputError(f"controller reference {name} = {vec} is not finite")
        cfg = self.config
        pos, vel = (s.x, s.y, s.z), (s.vx, s.vy, s.vz)
        v_c, a_ff = position_loop(ref, pos, vel, cfg.position)
        gk, ck = self.frame(s)
        self._chi_hold = ck
        a_nom = translational_dynamics(v_c, a_ff, vel, gk, ck, cfg.velocity)
        d_hat = self._observe(vel) if cfg.dob.enabled > 0.5 else (0.0, 0.0, 0.0)
        a_des = tuple(a_nom[i] - d_hat[i] for i in range(3))
        n = math.sqrt(a_des[0] ** 2 + a_des[1] ** 2 + a_des[2] ** 2)
        if n > cfg.limits.a_max:
            a_des = tuple(a * cfg.limits.a_max / n for a in a_des)
        self._v_prev, self._a_prev = vel, a_des  # type: ignore[assignment]
        Vdot, chidot, gammadot = path_rates(a_des, s.V, s.gamma, s.chi, cfg.low_speed.V_min)
        return OuterCommand(Vdot, chidot, gammadot, a_des, v_c, d_hat, gk, ck)  # type: ignore[arg-type]

    def _observe(self, vel: Vec3) -> Vec3:
        if self._v_prev is None or self._a_prev is None:
            return self._d_hat
        ob = self.config.dob
        k = 1.0 - math.exp(-self.dt / ob.tau)
        d0 = self._d_hat
        d = [d0[i] + k * ((vel[i] - self._v_prev[i]) / self.dt - self._a_prev[i] - d0[i]) for i in range(3)]
        n = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        if n > ob.a_max:
            d = [x * ob.a_max / n for x in d]
        self._d_hat = (d[0], d[1], d[2])
        return self._d_hat

    # ---- loops 3 and 4
    def step_inner(self, s: FlightState, alpha_c: float, beta_c: float, mu_c: float) -> InnerCommand:
        """Loops 3-4: stage 1's wind-angle command to body-rate command and moment demand."""
        s.check_finite()
        for name, v in (("alpha_c", alpha_c), ("beta_c", beta_c), ("mu_c", mu_c)):
            if not math.isfinite(v):
                raise InputError(f"controller input '{name}' = {v} is not finite")
        cfg = self.config
        att = cfg.attitude
        gk, ck = self.frame(s)
        L_c = commanded_attitude(gk, ck, alpha_c, beta_c, mu_c)
        L_b = frames.euler_to_dcm(s.phi, s.theta, s.psi)
        e = attitude_error(L_c, L_b)
        ff: Vec3 = (0.0, 0.0, 0.0)
        if att.rate_ff > 0.5 and self._L_c_prev is not None:
            w = rotation_vector(frames.matmul(L_c, frames.transpose(self._L_c_prev)))
            w = tuple(_sat(wi / self.dt, att.rate_ff_max) for wi in w)  # type: ignore[assignment]
            # angular velocity of the commanded frame, commanded axes -> measured body axes
            ff = frames.matvec(frames.transpose(frames.matmul(L_c, frames.transpose(L_b))), w)
        self._L_c_prev = L_c
        K = (att.K_x, att.K_y, att.K_z)
        omega_c = tuple(_sat(ff[i] + K[i] * e[i], att.omega_max) for i in range(3))
        pdot, (l_c, m_c, n_c) = self.rate_dynamics(s, omega_c)
        return InnerCommand(omega_c[0], omega_c[1], omega_c[2], l_c, m_c, n_c, e, pdot)

    def rate_dynamics(self, s: FlightState, omega_c: Sequence[float]) -> tuple[Vec3, Vec3]:
        """Loop 4 alone: Eq. 3 (with the sampled-data damping correction) and Eq. 4.

        Returns ``pdot_des`` (rad/s^2) and ``(l_c, m_c, n_c)`` (N m, body axes).
        """
        omega = (s.p, s.q, s.r)
        pdot = rate_loop(omega_c, omega, self.config.rate)
        if self.config.rate.zoh_comp > 0.5:
            k = zoh_damping_factors(omega, s.V, s.alpha, s.beta, self.params, self.aero, self.dt)
            pdot = (pdot[0] * k[0], pdot[1] * k[1], pdot[2] * k[2])
        return pdot, moment_demand(pdot, omega, s.V, s.alpha, s.beta, self.params, self.aero)

    def step(self, ref: ReferenceState, s: FlightState, alpha_c: float, beta_c: float,
             mu_c: float) -> tuple[OuterCommand, InnerCommand]:
        """Both halves with a given ``(alpha_c, beta_c, mu_c)`` (e.g. last step's stage-1 output)."""
        return self.step_outer(ref, s), self.step_inner(s, alpha_c, beta_c, mu_c)


def outputs_dict(outer: OuterCommand, inner: InnerCommand) -> dict[str, float]:
    """The controller's public outputs (names of ``signals.CONTROLLER_OUTPUTS``)."""
    return {
        "Vdot_des": outer.Vdot_des, "chidot_des": outer.chidot_des, "gammadot_des": outer.gammadot_des,
        "p_c": inner.p_c, "q_c": inner.q_c, "r_c": inner.r_c,
        "l_c": inner.l_c, "m_c": inner.m_c, "n_c": inner.n_c,
    }


__all__ = [
    "ControllerConfig", "default_config", "controller_param_table",
    "ReferenceState", "FlightState", "OuterCommand", "InnerCommand", "NDIController",
    "position_loop", "path_frame", "translational_dynamics", "path_rates", "commanded_attitude",
    "rotation_vector", "attitude_error", "rate_loop", "moment_demand", "outputs_dict",
]
