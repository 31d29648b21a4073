"""6-DOF plant: rigid body over a flat earth, aerodynamics, effectors, actuators.

State ``x`` (13): NED position (m), NED velocity (m/s), attitude quaternion
(scalar first, body to NED), body rates p, q, r (rad/s).  The quaternion keeps
the state well defined at any attitude, including alpha or theta of 90 deg.

Actuator state ``a`` (10): T_L, T_R, T_F (N), delta_L, delta_R, delta_F (rad),
and the four surface deflections FL, FR, RL, RR (rad).

Commands ``u`` (9): T_L, T_R, T_F (N), delta_L, delta_R, delta_F, delta_a,
delta_e (rad), fan_on (0 or 1).  Disturbance ``d`` (3): F_xd, F_yd, F_zd (N),
body axes (Eq. 22).

One substep of length h first advances the actuators exactly (first-order lag
as its exact exponential, then the rate limit h * rate, then the position
limit), then integrates the rigid body with classical RK4 while the actuators
are held at the mean of their positions at the two ends of the substep (a
second-order hold; a convex combination, so still inside every limit).  So
rate and position limits hold for every command sequence, by construction.

The same expressions are evaluated on floats (``MATH``, the reference) or
compiled once into a CasADi function (the fast path, see :class:`Plant`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

from . import codegen as _codegen
from . import frames
from .aero import AeroFactory, AeroModel, default_aero, mix_surfaces, unmix_surfaces
from .errors import InputError, ParameterError
from .ops import MATH, casadi_ops
from .params import VehicleParams, default_params
from .propulsion import effector_wrench

STATE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "q0", "q1", "q2", "q3", "p", "q", "r")
ACT_NAMES = ("T_L", "T_R", "T_F", "delta_L", "delta_R", "delta_F", "s_FL", "s_FR", "s_RL", "s_RR")
CMD_NAMES = ("T_L_cmd", "T_R_cmd", "T_F_cmd", "delta_L_cmd", "delta_R_cmd", "delta_F_cmd",
             "delta_a_cmd", "delta_e_cmd", "fan_on")
DIST_NAMES = ("F_xd", "F_yd", "F_zd")
OUTPUT_NAMES = ("x", "y", "z", "vx", "vy", "vz", "V", "gamma", "chi", "alpha", "beta", "mu",
                "phi", "theta", "psi", "p", "q", "r", "T_L", "T_R", "T_F", "delta_L", "delta_R",
                "delta_F", "delta_a", "delta_e")

NX, NA, NU, ND = len(STATE_NAMES), len(ACT_NAMES), len(CMD_NAMES), len(DIST_NAMES)

def _rate_lag(x: Any, target: Any, k_lag: Any, max_step: Any, ops: Any) -> Any:
    """One exact first-order-lag step (gain ``k_lag`` = 1 - exp(-h/tau)) with a rate clamp."""
    return x + ops.clip(k_lag * (target - x), -max_step, max_step)


def actuator_update(a: Sequence[Any], u: Sequence[Any], h: Any, vp: VehicleParams, ops: Any = MATH) -> list[Any]:
    """Advance the actuator state by h seconds under command ``u`` (rate and position limits exact)."""
    e, f, s = vp.engines, vp.fan, vp.surfaces
    fan_on = ops.clip(u[8], 0.0, 1.0)
    k_T = 1.0 - ops.exp(-h / e.tau_T)
    k_F = 1.0 - ops.exp(-h / f.tau_T)
    k_S = 1.0 - ops.exp(-h / s.tau)
    big = 1e30
    out = list(a)
    out[0] = _rate_lag(a[0], ops.clip(u[0], e.T_min, e.T_max), k_T, big, ops)
    out[1] = _rate_lag(a[1], ops.clip(u[1], e.T_min, e.T_max), k_T, big, ops)
    out[2] = _rate_lag(a[2], fan_on * ops.clip(u[2], f.T_idle, f.T_max), k_F, big, ops)
    d_step = e.delta_rate * h
    out[3] = ops.clip(_rate_lag(a[3], ops.clip(u[3], e.delta_min, e.delta_max), 1.0, d_step, ops),
                      e.delta_min, e.delta_max)
    out[4] = ops.clip(_rate_lag(a[4], ops.clip(u[4], e.delta_min, e.delta_max), 1.0, d_step, ops),
                      e.delta_min, e.delta_max)
    out[5] = ops.clip(_rate_lag(a[5], fan_on * ops.clip(u[5], -f.vane_max, f.vane_max), 1.0,
                                f.vane_rate * h, ops), -f.vane_max, f.vane_max)
    for i, cmd in enumerate(mix_surfaces(u[6], u[7])):
        target = ops.clip(cmd, -s.delta_max, s.delta_max)
        out[6 + i] = ops.clip(_rate_lag(a[6 + i], target, k_S, s.rate * h, ops), -s.delta_max, s.delta_max)
    return out


def body_wrench(x: Sequence[Any], a: Sequence[Any], d: Sequence[Any], vp: VehicleParams,
                aero: AeroModel, ops: Any = MATH) -> tuple[frames.Vec, frames.Vec]:
    """Total body-axis force (N) and moment about the CG (N m), gravity excluded."""
    L_gb = frames.quat_to_dcm(x[6:10])
    u_b, v_b, w_b = frames.matvec(frames.transpose(L_gb), x[3:6])  # still air
    V, alpha, beta = frames.wind_angles(u_b, v_b, w_b, ops)
    p, q, r = x[10], x[11], x[12]
    D, C, L = aero.forces(V, alpha, beta, ops)
    Fa = frames.matvec(frames.L_ba(alpha, beta, ops), (-D, C, -L))
    lA, mA, nA = aero.airframe_moments(V, alpha, beta, p, q, r, ops)
    da, de = unmix_surfaces(a[6], a[7], a[8], a[9])
    ls, ms, ns = aero.surface_moments(V, da, de, ops)
    Tx, Ty, Tz, lT, mT, nT = effector_wrench(a[0], a[1], a[2], a[3], a[4], a[5], vp.geometry, ops)
    F = (Fa[0] + Tx + d[0], Fa[1] + Ty + d[1], Fa[2] + Tz + d[2])
    M = (lA + ls + lT, mA + ms + mT, nA + ns + nT)
    return F, M


def rigid_body_derivative(x: Sequence[Any], F: Sequence[Any], M: Sequence[Any], vp: VehicleParams) -> list[Any]:
    """dx/dt of the 13-state rigid body under body force F (N) and moment M (N m)."""
    ms = vp.mass
    L_gb = frames.quat_to_dcm(x[6:10])
    a_ned = frames.matvec(L_gb, F)
    g = vp.environment.g
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    p, q, r = x[10], x[11], x[12]
    dq = (
        0.5 * (-q1 * p - q2 * q - q3 * r),
        0.5 * (q0 * p + q2 * r - q3 * q),
        0.5 * (q0 * q - q1 * r + q3 * p),
        0.5 * (q0 * r + q1 * q - q2 * p),
    )
    I = vp.inertia
    w = (p, q, r)
    h = frames.matvec(I, w)
    gyro = frames.cross(w, h)
    rhs = (M[0] - gyro[0], M[1] - gyro[1], M[2] - gyro[2])
    # Inverse of the symmetric Ixz-coupled inertia (closed form).
    det = ms.Ixx * ms.Izz - ms.Ixz * ms.Ixz
    dp = (ms.Izz * rhs[0] - ms.Ixz * rhs[2]) / det
    dqr = rhs[1] / ms.Iyy
    dr = (ms.Ixx * rhs[2] - ms.Ixz * rhs[0]) / det
    return [x[3], x[4], x[5], a_ned[0] / ms.m, a_ned[1] / ms.m, a_ned[2] / ms.m + g,
            dq[0], dq[1], dq[2], dq[3], dp, dqr, dr]


def _rk4(f: Callable[[Sequence[Any]], list[Any]], x: Sequence[Any], h: Any) -> list[Any]:
    k1 = f(x)
    k2 = f([xi + 0.5 * h * ki for xi, ki in zip(x, k1, strict=False)])
    k3 = f([xi + 0.5 * h * ki for xi, ki in zip(x, k2, strict=False)])
    k4 = f([xi + h * ki for xi, ki in zip(x, k3, strict=False)])
    return [xi + h / 6.0 * (a + 2 * b + 2 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=False)]


def substep(x: Sequence[Any], a: Sequence[Any], u: Sequence[Any], d: Sequence[Any], h: Any,
            vp: VehicleParams, aero: AeroModel, ops: Any = MATH) -> tuple[list[Any], list[Any]]:
    """Advance plant state and actuator state by one integration substep h (s)."""
    a_new = actuator_update(a, u, h, vp, ops)
    a_mid = [0.5 * (ai + bi) for ai, bi in zip(a, a_new, strict=False)]

    def f(xs: Sequence[Any]) -> list[Any]:
        F, M = body_wrench(xs, a_mid, d, vp, aero, ops)
        return rigid_body_derivative(xs, F, M, vp)

    xn = _rk4(f, x, h)
    qn = ops.sqrt(xn[6] * xn[6] + xn[7] * xn[7] + xn[8] * xn[8] + xn[9] * xn[9])  # products, as CasADi squares
    for i in range(6, 10):
        xn[i] = xn[i] / qn
    return xn, a_new


def outputs(x: Sequence[Any], a: Sequence[Any], ops: Any = MATH) -> list[Any]:
    """Plant outputs in the order of :data:`OUTPUT_NAMES` (SI, NED / body FRD)."""
    L_gb = frames.quat_to_dcm(x[6:10])
    u_b, v_b, w_b = frames.matvec(frames.transpose(L_gb), x[3:6])
    V, alpha, beta = frames.wind_angles(u_b, v_b, w_b, ops)
    _, gamma, chi = frames.path_angles(x[3], x[4], x[5], ops)
    mu = frames.bank_angle(L_gb, alpha, beta, gamma, chi, ops)
    phi, theta, psi = frames.dcm_to_euler(L_gb, ops)
    da, de = unmix_surfaces(a[6], a[7], a[8], a[9])
    return [x[0], x[1], x[2], x[3], x[4], x[5], V, gamma, chi, alpha, beta, mu, phi, theta, psi,
            x[10], x[11], x[12], a[0], a[1], a[2], a[3], a[4], a[5], da, de]


def symbolic_params(sym_factory: Callable[[str], Any]) -> tuple[VehicleParams, list[Any]]:
    """A VehicleParams whose fields are symbols, and the symbol list in ``to_flat`` order."""
    ref = default_params()
    groups: dict[str, Any] = {}
    syms: list[Any] = []
    for f in fields(ref):
        rec = getattr(ref, f.name)
        kw = {}
        for g in fields(rec):
            s = sym_factory(f"{f.name}.{g.name}")
            kw[g.name] = s
            syms.append(s)
        groups[f.name] = type(rec)(**kw)
    return VehicleParams(**groups), syms


@dataclass
class PlantState:
    """Rigid-body state (13) and actuator state (10)."""

    x: list[float]
    a: list[float]

    def copy(self) -> PlantState:
        return PlantState(list(self.x), list(self.a))


@dataclass
class Plant:
    """Stateful plant: fixed-step integration of one communication step.

    Parameters
    ----------
    params : vehicle data (SI)
    h_max : largest integration substep (s); a step of length dt uses
        ``ceil(dt / h_max)`` equal substeps.
    backend : ``"casadi"`` (compiled, fast) or ``"math"`` (pure Python reference).
    aero_factory : builds the aerodynamic model from the parameters.
    codegen : with ``backend="casadi"`` and the default aero model, run the step as
        generated, compiled C (``"auto"``: where a library is found or can be compiled,
        :mod:`microraptor.codegen`; ``"always"``; ``"never"``: CasADi's interpreter).
        Default: ``MICRORAPTOR_CODEGEN`` or ``"auto"``.
    """

    params: VehicleParams = field(default_factory=default_params)
    h_max: float = 0.002
    backend: str = "casadi"
    aero_factory: AeroFactory = default_aero
    state: PlantState = field(default_factory=lambda: PlantState([0.0] * 6 + [1.0, 0, 0, 0] + [0.0] * 3,
                                                                   [0.0] * NA))
    codegen: str = field(default_factory=lambda: _codegen.default_mode())
    _fns: dict[int, Any] = field(default_factory=dict, repr=False)
    _y: list[float] = field(default_factory=list, repr=False)
    _y_of: tuple[list[float], list[float]] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.h_max) and self.h_max > 0):
            raise ParameterError(f"plant substep h_max = {self.h_max} must be a positive number")
        if self.backend not in ("casadi", "math"):
            raise ParameterError(f"plant backend '{self.backend}' is not 'casadi' or 'math'")
        if self.codegen not in _codegen.MODES:
            raise ParameterError(f"plant codegen '{self.codegen}' is not one of {_codegen.MODES}")
        self._aero = self.aero_factory(self.params)
        self._pvec = list(self.params.to_flat().values())

    def set_params(self, params: VehicleParams) -> None:
        self.params = params
        self._aero = self.aero_factory(params)
        self._pvec = list(params.to_flat().values())

    def nsub(self, dt: float) -> int:
        return max(1, int(math.ceil(dt / self.h_max - 1e-9)))

    def _compiled(self, n: int) -> _StepBuffer:
        buf = self._fns.get(n)
        if buf is None:
            mode = self.codegen if self.aero_factory is default_aero else "never"
            key = (n, self.aero_factory, mode)
            buf = _STEP_CACHE.get(key)
            if buf is None:
                fn = _codegen.compiled_or_none(
                    mode, f"plant step ({n} substeps)",
                    lambda: _codegen.load(f"plant_step_{n}", plant_step_library(n)))
                buf = _STEP_CACHE[key] = _StepBuffer(fn if fn is not None
                                                     else build_step_function(n, self.aero_factory))
            self._fns[n] = buf
        return buf

    def step(self, u: Sequence[float], d: Sequence[float], dt: float) -> None:
        """Advance the plant by dt (s) under commands ``u`` and disturbance ``d`` (both held)."""
        if not (math.isfinite(dt) and dt > 0):
            raise InputError(f"plant step size dt = {dt} must be a positive number")
        n = self.nsub(dt)
        h = dt / n
        if self.backend == "casadi":
            self.state.x, self.state.a, self._y = self._compiled(n).run(
                self.state.x, self.state.a, u, d, h, self._pvec)
            self._y_of = (self.state.x, self.state.a)
            return
        else:
            x, a = self.state.x, self.state.a
            for _ in range(n):
                x, a = substep(x, a, u, d, h, self.params, self._aero, MATH)
            self.state.x, self.state.a = [float(v) for v in x], [float(v) for v in a]

    def outputs(self) -> list[float]:
        """Outputs of :data:`OUTPUT_NAMES` for the current state (cached from the compiled step)."""
        if self._y_of is not None and self._y_of[0] is self.state.x and self._y_of[1] is self.state.a:
            return list(self._y)
        return [float(v) for v in outputs(self.state.x, self.state.a, MATH)]

    def output_dict(self) -> dict[str, float]:
        return dict(zip(OUTPUT_NAMES, self.outputs(), strict=False))


# Compiled steps shared by every Plant of the process, per (substeps, aero model factory, codegen):
# building one takes about 0.4 s, and a buffer holds no state between calls.
_STEP_CACHE: dict[tuple[Any, ...], _StepBuffer] = {}


class _StepBuffer:
    """Calls a packed CasADi step function through its zero-copy buffer interface.

    Packing every input into one vector and every output into another, and
    binding them once to NumPy arrays, takes the per-call cost from about
    140 us (six DM conversions) to the evaluation itself.
    """

    def __init__(self, fn: Any) -> None:
        self.fn = fn
        (self.z,), (self.res,), self.buf, self.trigger = _codegen.bind(fn)

    def run(self, x: Sequence[float], a: Sequence[float], u: Sequence[float], d: Sequence[float],
            h: float, p: Sequence[float]) -> tuple[list[float], list[float], list[float]]:
        z = self.z
        i = 0
        for block in (x, a, u, d, (h,), p):
            z[i:i + len(block)] = block
            i += len(block)
        self.trigger()
        out = self.res.tolist()
        return out[:NX], out[NX:NX + NA], out[NX + NA:]


def plant_step_library(n: int, compile_into: Any = None) -> Any:
    """Library file of the default-aero step of n substeps (found, or compiled; :mod:`.codegen`).

    Keyed by the package's sources and data, so the symbolic step is built only to compile it.
    """
    name = f"plant_step_{n}"
    lib = _codegen.library_name(name, _codegen.package_fingerprint() + name)
    return _codegen.find_or_compile(lib, lambda: _codegen.generate_c(build_step_function(n)), compile_into, name)


def build_step_function(n: int, aero_factory: AeroFactory = default_aero) -> Any:
    """CasADi function ``z -> (x+, a+, y+)`` of n unrolled substeps of length h.

    ``z`` packs ``(x, a, u, d, h, p)`` with ``p`` the vehicle data in
    :meth:`VehicleParams.to_flat` order, so one compiled function serves every
    parameter set.
    """
    import casadi as ca

    ops = casadi_ops()
    vp, psyms = symbolic_params(lambda name: ca.SX.sym(name))
    aero = aero_factory(vp)
    X, A = ca.SX.sym("x", NX), ca.SX.sym("a", NA)
    U, D, H = ca.SX.sym("u", NU), ca.SX.sym("d", ND), ca.SX.sym("h")
    x = [X[i] for i in range(NX)]
    a = [A[i] for i in range(NA)]
    u = [U[i] for i in range(NU)]
    d = [D[i] for i in range(ND)]
    for _ in range(n):
        x, a = substep(x, a, u, d, H, vp, aero, ops)
    Z = ca.vertcat(X, A, U, D, H, *psyms)
    y = outputs(x, a, ops)
    return ca.Function(f"plant_step_{n}", [Z], [ca.vertcat(*x, *a, *y)], ["z"], ["xay_next"])
