"""An ideal allocator and an in-process closed loop for testing the NDI controller alone.

The ideal allocator stands in for both allocation stages: it chooses the wind
angles by a simple documented rule, computes the body thrust vector that
satisfies Eq. 2 *exactly* at those angles, and hands the controller's moment
demand ``l_c, m_c, n_c`` over unchanged.  The closed loop then applies, to the
rigid body of :func:`microraptor.plant.rigid_body_derivative`, the aerodynamic
force and airframe moments of :class:`~microraptor.aero.FullEnvelopeAero` at the
actual state plus that thrust vector and those moments (held over each control
period), plus the scenario's disturbance force.  There are no actuators and no
effector limits: what remains is the controller's own behaviour.

Wind-angle rule (``[ideal_allocator]`` in ``data/controller.toml``), with the
specific force ``f_k = L_kg (a_des - g)`` the thrust and aerodynamics must give
(flight-path frame of the controller) and the speed blend
``s = clip((V - V_lo) / (V_hi - V_lo), 0, 1)``:

* ``beta_c = 0``;
* ``mu_c = s * clip(atan2(f_y, -f_z), +-mu_max)``: bank the lift towards the
  demanded normal force (coordinated turn), level at low speed;
* ``alpha_c = s * alpha_L + (1 - s) * (theta_low - gamma)``: ``alpha_L`` gives the
  lift ``m (f_y sin mu_c - f_z cos mu_c)`` at the current speed, limited to
  ``[alpha_min, alpha_max]``; at low speed the pitch attitude is held at
  ``theta_low`` (0: strategy-1-like flat hover; about 85 deg: strategy-2-like,
  alpha near 90 deg).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import frames
from .aero import AeroModel, FullEnvelopeAero
from .data_tables import flat_of, read_data_table, records_from_flat
from .errors import ParameterError
from .ndi import (
    FlightState,
    NDIController,
    ReferenceState,
    commanded_attitude,
    path_frame,
)
from .ops import MATH
from .params import VehicleParams, default_params
from .plant import outputs as plant_outputs
from .plant import rigid_body_derivative
from .scenario import Scenario

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class IdealAllocatorConfig:
    """Tuning of the wind-angle rule (SI: rad, m/s)."""

    alpha_min: float
    alpha_max: float
    V_lo: float
    V_hi: float
    mu_max: float
    theta_low: float


@dataclass(frozen=True)
class _Wrap:
    ideal_allocator: IdealAllocatorConfig


_GROUPS = {"ideal_allocator": IdealAllocatorConfig}


@lru_cache(maxsize=1)
def default_ideal_config() -> IdealAllocatorConfig:
    flat = {p.name: p.value for p in read_data_table("controller.toml", tuple(_GROUPS))}
    return ideal_config_from_flat(flat)


def ideal_config_from_flat(flat: Mapping[str, float]) -> IdealAllocatorConfig:
    cfg: IdealAllocatorConfig = records_from_flat(_GROUPS, flat, "ideal allocator")["ideal_allocator"]
    if not (cfg.alpha_min < cfg.alpha_max and 0.0 <= cfg.V_lo < cfg.V_hi and cfg.mu_max > 0.0):
        raise ParameterError("ideal allocator needs alpha_min < alpha_max, 0 <= V_lo < V_hi, mu_max > 0")
    return cfg


def ideal_config_replace(cfg: IdealAllocatorConfig, overrides: Mapping[str, float]) -> IdealAllocatorConfig:
    flat = flat_of(_Wrap(cfg), _GROUPS)
    for k, v in overrides.items():
        if k not in flat:
            raise ParameterError(f"unknown ideal allocator parameter '{k}'")
        flat[k] = float(v)
    return ideal_config_from_flat(flat)


@dataclass(frozen=True)
class IdealAllocation:
    """Wind-angle command (rad) and Eq. 2 body thrust (N) of the ideal allocator."""

    alpha_c: float
    beta_c: float
    mu_c: float
    T_body: Vec3


def _alpha_for_cl(aero: FullEnvelopeAero, CL: float, lo: float, hi: float) -> float:
    """alpha (rad) in [lo, hi] with CL(alpha) = CL (CL increasing there), by bisection."""
    def cl(a: float) -> float:
        return aero.coefficients(a, 0.0)[2]

    if CL <= cl(lo):
        return lo
    if CL >= cl(hi):
        return hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if cl(mid) < CL:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def wind_angle_rule(a_des: Vec3, V: float, gamma_k: float, chi_k: float, vp: VehicleParams,
                    aero: FullEnvelopeAero, cfg: IdealAllocatorConfig) -> Vec3:
    """``(alpha_c, beta_c, mu_c)`` (rad) of the rule in the module docstring."""
    g = vp.environment.g
    f = frames.matvec(frames.L_kg(gamma_k, chi_k), (a_des[0], a_des[1], a_des[2] - g))
    s = min(max((V - cfg.V_lo) / (cfg.V_hi - cfg.V_lo), 0.0), 1.0)
    mu_t = math.atan2(f[1], -f[2]) if (f[1] != 0.0 or f[2] != 0.0) else 0.0
    mu_c = s * min(max(mu_t, -cfg.mu_max), cfg.mu_max)
    alpha_low = cfg.theta_low - gamma_k
    if s > 0.0:
        qS = 0.5 * vp.environment.rho * V * V * vp.geometry.S
        lift = vp.mass.m * (f[1] * math.sin(mu_c) - f[2] * math.cos(mu_c))
        alpha_L = _alpha_for_cl(aero, lift / qS, cfg.alpha_min, cfg.alpha_max)
        alpha_c = s * alpha_L + (1.0 - s) * alpha_low
    else:
        alpha_c = alpha_low
    return (alpha_c, 0.0, mu_c)


def eq2_thrust(a_des: Vec3, alpha_c: float, beta_c: float, mu_c: float, V: float, gamma_k: float,
               chi_k: float, vp: VehicleParams, aero: AeroModel) -> Vec3:
    """Body thrust (T_x, T_y, T_z) in N that satisfies Eq. 2 exactly.

    ``m L_kg a_des = L_kb T + L_ka [-D, C, -L](alpha_c, beta_c) + m L_kg [0, 0, g]``,
    solved for T with ``L_kb`` orthonormal.
    """
    m, g = vp.mass.m, vp.environment.g
    Lkg = frames.L_kg(gamma_k, chi_k)
    a_k = frames.matvec(Lkg, a_des)
    g_k = frames.matvec(Lkg, (0.0, 0.0, g))
    D, C, L = aero.forces(V, alpha_c, beta_c)
    aero_k = frames.matvec(frames.L_ka(mu_c), (-D, C, -L))
    rhs = tuple(m * a_k[i] - aero_k[i] - m * g_k[i] for i in range(3))
    return frames.matvec(frames.transpose(frames.L_kb(alpha_c, beta_c, mu_c)), rhs)  # type: ignore[return-value]


class IdealAllocator:
    """Stage 1 + stage 2 replaced by the rule above and an exact Eq. 2 solve."""

    def __init__(self, config: IdealAllocatorConfig | None = None, params: VehicleParams | None = None,
                 aero: FullEnvelopeAero | None = None) -> None:
        self.config = config if config is not None else default_ideal_config()
        self.params = params if params is not None else default_params()
        self.aero = aero if aero is not None else FullEnvelopeAero(
            self.params.aero, self.params.geometry, self.params.environment)

    def allocate(self, a_des: Vec3, gamma_k: float, chi_k: float, V: float) -> IdealAllocation:
        al, be, mu = wind_angle_rule(a_des, V, gamma_k, chi_k, self.params, self.aero, self.config)
        T = eq2_thrust(a_des, al, be, mu, V, gamma_k, chi_k, self.params, self.aero)
        return IdealAllocation(al, be, mu, T)


# --------------------------------------------------------------------------- closed loop
RECORD_NAMES = ("x", "y", "z", "vx", "vy", "vz", "V", "gamma", "chi", "alpha", "beta", "mu", "phi",
                "theta", "psi", "p", "q", "r", "x_c", "y_c", "z_c", "Vdot_des", "chidot_des",
                "gammadot_des", "p_c", "q_c", "r_c", "l_c", "m_c", "n_c", "alpha_c", "beta_c", "mu_c",
                "Tx_c", "Ty_c", "Tz_c", "F_xd", "F_yd", "F_zd")


@dataclass(frozen=True)
class ClosedLoopResult:
    """Time histories of an ideal-allocator run: ``data[:, k]`` is ``RECORD_NAMES[k]``."""

    t: np.ndarray
    data: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, RECORD_NAMES.index(name)]

    @property
    def position_error(self) -> np.ndarray:
        """|p - p_ref| (m) at every sample."""
        d = self.data
        i = RECORD_NAMES.index
        e = d[:, [i("x"), i("y"), i("z")]] - d[:, [i("x_c"), i("y_c"), i("z_c")]]
        return np.sqrt(np.sum(e * e, axis=1))

    @property
    def rms_error(self) -> float:
        return float(np.sqrt(np.mean(self.position_error ** 2)))

    @property
    def max_error(self) -> float:
        return float(np.max(self.position_error))

    @property
    def all_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.data)))


def _body_force_moment(x: list[float], T: Vec3, M_c: Vec3, d: Vec3, aero: AeroModel) -> tuple[Vec3, Vec3]:
    L_gb = frames.quat_to_dcm(x[6:10])
    u, v, w = frames.matvec(frames.transpose(L_gb), x[3:6])
    V, al, be = frames.wind_angles(u, v, w)
    D, C, L = aero.forces(V, al, be)
    Fa = frames.matvec(frames.L_ba(al, be), (-D, C, -L))
    lA, mA, nA = aero.airframe_moments(V, al, be, x[10], x[11], x[12])
    F = (Fa[0] + T[0] + d[0], Fa[1] + T[1] + d[1], Fa[2] + T[2] + d[2])
    return F, (lA + M_c[0], mA + M_c[1], nA + M_c[2])


def initial_state(scenario: Scenario, controller: NDIController, allocator: IdealAllocator) -> list[float]:
    """Rigid-body state (13) on the reference at t = 0, trimmed to the allocator's attitude, zero rates."""
    r = scenario.reference(0.0)
    V, gamma, chi = frames.path_angles(*r.vel)
    s = FlightState(*r.pos, *r.vel, V, gamma, chi, 0.0, 0.0, 0.0, 0.0, 0.0, chi, 0.0, 0.0, 0.0)
    outer = controller.step_outer(ReferenceState(r.pos, r.vel, r.acc), s)
    controller.reset()
    gk, ck = path_frame(V, gamma, chi, chi, controller.config.low_speed)
    al = allocator.allocate(outer.a_des, gk, ck, V)
    L_bg = commanded_attitude(gk, ck, al.alpha_c, al.beta_c, al.mu_c)
    q = frames.euler_to_quat(*frames.dcm_to_euler(frames.transpose(L_bg)))
    return [*r.pos, *r.vel, *q, 0.0, 0.0, 0.0]


def simulate_ideal(scenario: Scenario, controller: NDIController | None = None,
                   allocator: IdealAllocator | None = None, duration: float | None = None,
                   n_sub: int = 2) -> ClosedLoopResult:
    """Run the NDI controller with the ideal allocator on the rigid body, in process.

    One control period ``controller.dt`` per step, in the order scenario ->
    controller outer loops -> ideal allocator -> controller inner loops -> rigid
    body (``n_sub`` RK4 substeps with thrust, moment demand and disturbance held).
    """
    ctrl = controller if controller is not None else NDIController()
    alloc = allocator if allocator is not None else IdealAllocator(params=ctrl.params)
    vp, aero, dt = ctrl.params, ctrl.aero, ctrl.dt
    T_end = scenario.duration if duration is None else duration
    n = int(round(T_end / dt))
    x = initial_state(scenario, ctrl, alloc)
    zeros = [0.0] * 10
    h = dt / n_sub
    out = np.empty((n + 1, len(RECORD_NAMES)))
    ts = np.arange(n + 1) * dt
    for k in range(n + 1):
        t = k * dt
        y = plant_outputs(x, zeros, MATH)
        s = FlightState(*y[:18])
        r = scenario.reference(t)
        ref = ReferenceState(r.pos, r.vel, r.acc)
        outer = ctrl.step_outer(ref, s)
        gk, ck = path_frame(s.V, s.gamma, s.chi, s.psi, ctrl.config.low_speed)
        al = alloc.allocate(outer.a_des, gk, ck, s.V)
        inner = ctrl.step_inner(s, al.alpha_c, al.beta_c, al.mu_c)
        d = scenario.disturbance_force(t)
        out[k] = (*y[:18], *r.pos, outer.Vdot_des, outer.chidot_des, outer.gammadot_des,
                  inner.p_c, inner.q_c, inner.r_c, inner.l_c, inner.m_c, inner.n_c,
                  al.alpha_c, al.beta_c, al.mu_c, *al.T_body, *d)
        if k == n:
            break
        M_c = (inner.l_c, inner.m_c, inner.n_c)

        def f(xs: list[float], T: Vec3 = al.T_body, M_c: Vec3 = M_c, d: Vec3 = d) -> list[float]:
            F, M = _body_force_moment(xs, T, M_c, d, aero)
            return rigid_body_derivative(xs, F, M, vp)

        for _ in range(n_sub):
            k1 = f(x)
            k2 = f([a + 0.5 * h * b for a, b in zip(x, k1, strict=True)])
            k3 = f([a + 0.5 * h * b for a, b in zip(x, k2, strict=True)])
            k4 = f([a + h * b for a, b in zip(x, k3, strict=True)])
            x = [a + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
                 for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
            qn = math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
            x[6:10] = [qi / qn for qi in x[6:10]]
        if not all(math.isfinite(v) for v in x):
            out[k + 1:] = np.nan
            break
    return ClosedLoopResult(ts, out)


__all__ = [
    "IdealAllocatorConfig", "default_ideal_config", "ideal_config_replace", "IdealAllocation",
    "IdealAllocator", "wind_angle_rule", "eq2_thrust", "ClosedLoopResult", "RECORD_NAMES",
    "initial_state", "simulate_ideal",
]
