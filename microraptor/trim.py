"""Steady straight-flight trim of the plant (wings level, symmetric effectors).

Given an NED velocity, find the pitch attitude theta, the common engine thrust
T (= T_L = T_R), the common nozzle angle delta (= delta_L = delta_R), the fan
thrust T_F and the elevator delta_e that make the linear acceleration and the
pitching moment zero.  Five unknowns meet three equations; the remaining
freedom is spent, in the spirit of the paper's strategy 1, on a small pitch
attitude, small nozzle deflections, small fan thrust and a small angle of attack (CasADi's
sqpmethod with the equalities as constraints, on the plant's own force and moment
expressions).  Lateral forces and moments vanish by symmetry.

The whole trim, both optimiser starts and the polish, is one CasADi function of the
velocity, position, fan switch and vehicle data (:func:`trim_function`): the Python
plant evaluates it, and the native plant runs its generated C.  It is the same to the
last bit in every process: CasADi's virtual machine and its QP solver use no BLAS.
(SciPy's SLSQP and NumPy's LAPACK do not: their last bits follow the BLAS thread count
of the host process.)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from . import frames
from .aero import default_aero
from .errors import MicroraptorError
from .ops import casadi_ops
from .params import VehicleParams, default_params
from .plant import NA, PlantState, body_wrench, symbolic_params
from .sqpmethod import sqpmethod_options

# Penalties on the trim freedom (strategy-1 spirit: small attitude first):
# theta, alpha (rad^-2), delta (rad^-2), T_F (N^-2), delta_e (rad^-2), T (N^-2)
_W = (2.0, 0.2, 0.02, 2e-3, 1.0, 1e-4)
_FREE = (2, 3)  # delta, T_F: the optimiser's choice
_SOLVED = (0, 1, 4)  # theta, T, delta_e: fixed by the three equalities
_GRID = 1e-6  # rad, N: the optimiser's free choice is rounded to this
_NEWTON_ITERATIONS = 20
RESIDUAL_LIMIT = 1e-6
"""A trim whose largest scaled residual exceeds this is refused."""
EXCESS_LIMIT = 1e-9
"""A trim beyond the bounds of attitude or effectors by more than this (rad, N) is refused."""


@dataclass(frozen=True)
class Trim:
    """Trimmed state and the effector commands that hold it (SI)."""

    state: PlantState
    commands: tuple[float, ...]  # T_L, T_R, T_F, d_L, d_R, d_F, d_a, d_e, fan_on
    theta: float
    residual: float


def _actuators(T: Any, delta: Any, T_F: Any, de: Any) -> list[Any]:
    a: list[Any] = [0.0] * NA
    a[0] = a[1] = T
    a[2] = T_F
    a[3] = a[4] = delta
    a[6], a[7], a[8], a[9] = de, de, -de, -de  # mix_surfaces(0, de)
    return a


def _state(z: Sequence[Any], v_ned: Sequence[Any], position: Sequence[Any], psi: Any,
           ops: Any) -> tuple[list[Any], list[Any]]:
    theta, T, delta, T_F, de = (z[i] for i in range(5))
    q = frames.euler_to_quat(0.0, theta, psi, ops)
    return [*position, *v_ned, *q, 0.0, 0.0, 0.0], _actuators(T, delta, T_F, de)


def _equalities(z: Sequence[Any], v_ned: Sequence[Any], psi: Any, vp: VehicleParams, ops: Any) -> list[Any]:
    """North and down force and pitching moment, scaled: zero in trim."""
    x, a = _state(z, v_ned, (0.0, 0.0, 0.0), psi, ops)
    F, M = body_wrench(x, a, (0.0, 0.0, 0.0), vp, default_aero(vp), ops)
    Fn = frames.matvec(frames.quat_to_dcm(x[6:10]), F)
    mg = vp.mass.m * vp.environment.g
    return [Fn[0] / mg, (Fn[2] + mg) / mg, M[1] / (mg * vp.geometry.d_xt)]


def _max_abs(values: Sequence[Any], ops: Any) -> Any:
    out = ops.fabs(values[0])
    for v in values[1:]:
        out = ops.fmax(out, ops.fabs(v))
    return out


def _newton_step(columns: list[list[Any]], rhs: list[Any], ops: Any) -> list[Any]:
    """Least-squares ``J s = rhs`` for the columns of ``J``, by its normal equations.

    A column with no authority (delta_e in hover) gets no step: its row and column of the
    normal equations become those of the identity, its right-hand side zero.  Gaussian
    elimination with partial pivoting (compare and swap, so it is a graph too); not LAPACK,
    whose last bits depend on the BLAS thread count of the host process.
    """
    n = len(columns)
    scale = _max_abs([v for col in columns for v in col], ops)
    keep = [_max_abs(col, ops) > 1e-12 * scale for col in columns]

    def dot(u: Sequence[Any], w: Sequence[Any]) -> Any:
        total = u[0] * w[0]
        for x, y in zip(u[1:], w[1:], strict=True):
            total = total + x * y
        return total

    a = [[ops.if_else(keep[i] * keep[j], dot(columns[i], columns[j]), 1.0 if i == j else 0.0) for j in range(n)]
         + [ops.if_else(keep[i], dot(columns[i], rhs), 0.0)] for i in range(n)]
    for c in range(n):
        for i in range(c + 1, n):
            swap = ops.fabs(a[i][c]) > ops.fabs(a[c][c])
            a[c], a[i] = ([ops.if_else(swap, y, x) for x, y in zip(a[c], a[i], strict=True)],
                          [ops.if_else(swap, x, y) for x, y in zip(a[c], a[i], strict=True)])
        for i in range(c + 1, n):
            f = a[i][c] / a[c][c]
            a[i] = [x - f * y for x, y in zip(a[i], a[c], strict=True)]
    s: list[Any] = [0.0] * n
    for c in reversed(range(n)):
        acc = a[c][n]
        for j in range(c + 1, n):
            acc = acc - a[c][j] * s[j]
        s[c] = acc / a[c][c]
    return s


def _polish(z: list[Any], residual: Callable[[list[Any]], list[Any]], bounds: list[tuple[Any, Any]],
            ops: Any) -> tuple[list[Any], Any]:
    """The trim to the last bit whatever the optimiser's round-off.

    The optimiser stops within its tolerance, not at one point, and the closed loop
    amplifies any difference in the initial state.  So the optimiser's free choice (nozzle
    angle, fan thrust) is rounded to a grid and the three equalities are then solved for
    (theta, T, delta_e) by Newton's method to round-off (a fixed number of iterations,
    each a no-op once the residual is below 1e-15).
    """
    z = list(z)
    for i in _FREE:
        lo, hi = bounds[i]
        z[i] = ops.clip(ops.floor(z[i] / _GRID + 0.5) * _GRID, lo, hi)
    for _ in range(_NEWTON_ITERATIONS):
        r = residual(z)
        converged = _max_abs(r, ops) < 1e-15
        columns = []
        for i in _SOLVED:
            dz = 1e-7 * ops.fmax(1.0, ops.fabs(z[i]))
            up, down = list(z), list(z)
            up[i], down[i] = z[i] + dz, z[i] - dz
            columns.append([(p - m) / (2 * dz) for p, m in zip(residual(up), residual(down), strict=True)])
        step = _newton_step(columns, [-v for v in r], ops)
        for i, s in zip(_SOLVED, step, strict=True):
            z[i] = ops.if_else(converged, z[i], z[i] + s)
    return z, _max_abs(residual(z), ops)


@lru_cache(maxsize=1)
def trim_function() -> Any:
    """The trim as one CasADi function ``(v_ned[3], position[3], fan_on, p) -> (x, a, commands, theta, residual,
    excess)``.

    ``p`` is the vehicle data in :meth:`VehicleParams.to_flat` order; ``fan_on`` (0 or 1)
    lets the trim use the lift fan.  Two optimiser starts, the better kept, then the polish.
    ``residual`` is the largest scaled force or moment left, ``excess`` how far the solution
    lies beyond the bounds of attitude and effectors (0 inside).
    """
    import casadi as ca

    ops = casadi_ops()
    vp_s, psyms = symbolic_params(lambda name: ca.SX.sym(name))
    Z, VS, PSI, GAMMA = ca.SX.sym("z", 5), ca.SX.sym("v_ned", 3), ca.SX.sym("psi"), ca.SX.sym("gamma")
    PS = ca.vertcat(*psyms)
    zs = [Z[i] for i in range(5)]
    eqs = ca.vertcat(*_equalities(zs, [VS[i] for i in range(3)], PSI, vp_s, ops))
    residual_fn = ca.Function("trim_residual", [Z, VS, PSI, PS], [eqs])
    theta, T, delta, T_F, de = zs
    cost = (_W[0] * theta**2 + _W[1] * (theta - GAMMA) ** 2 + _W[2] * delta**2 + _W[3] * T_F**2
            + _W[4] * de**2 + _W[5] * T**2)
    opts = sqpmethod_options({"max_iter": 300, "tol_pr": 1e-12, "tol_du": 1e-12})
    nlp_p = ca.vertcat(VS, PSI, GAMMA, PS)
    solver = ca.nlpsol("trim_sqp", "sqpmethod", {"x": Z, "p": nlp_p, "f": cost, "g": eqs}, opts)
    # At rest the air velocity is zero and the wind angles' derivatives are 0/0: the hover's
    # problem has the velocity as the constant zero, so its derivatives are those of no airflow.
    still = ca.vertcat(*_equalities(zs, [0.0, 0.0, 0.0], 0.0, vp_s, ops))
    hover_solver = ca.nlpsol("trim_sqp_hover", "sqpmethod", {"x": Z, "p": nlp_p, "f": cost, "g": still}, opts)

    V, POS, FAN, P = ca.MX.sym("v_ned", 3), ca.MX.sym("position", 3), ca.MX.sym("fan_on"), ca.MX.sym("p", len(psyms))
    index = iter(range(len(psyms)))
    vp, _ = symbolic_params(lambda name: P[next(index)])
    vn, ve, vd = V[0], V[1], V[2]
    _, gamma, chi = frames.path_angles(vn, ve, vd, ops)
    psi = ops.if_else(ops.sqrt(vn * vn + ve * ve) > 1e-9, chi, 0.0)
    e, f, s = vp.engines, vp.fan, vp.surfaces
    mg = vp.mass.m * vp.environment.g
    fan_on = FAN > 0.5
    at_rest = (vn == 0.0) * (ve == 0.0) * (vd == 0.0)
    T_F_lo, T_F_hi = ops.if_else(fan_on, f.T_idle, 0.0), ops.if_else(fan_on, f.T_max, 0.0)
    bounds = [(-math.pi / 2, math.pi / 2), (e.T_min, e.T_max), (e.delta_min, e.delta_max),
              (T_F_lo, T_F_hi), (-s.channel_max, s.channel_max)]

    def residual(z: list[Any]) -> list[Any]:
        r = residual_fn(ca.vertcat(*z), V, psi, P)
        return [r[i] for i in range(3)]

    best: tuple[list[Any], Any] | None = None
    for z0 in ([gamma, mg / 4, -math.pi / 4, ops.clip(mg / 2, T_F_lo, T_F_hi), 0.0],
               [gamma + 0.05, 5.0, 0.0, T_F_lo, 0.0]):
        args = {"x0": ca.vertcat(*z0), "p": ca.vertcat(V, psi, gamma, P), "lbg": 0.0, "ubg": 0.0,
                "lbx": ca.vertcat(*(b[0] for b in bounds)), "ubx": ca.vertcat(*(b[1] for b in bounds))}
        zsol = ca.if_else(at_rest, hover_solver(**args)["x"], solver(**args)["x"], True)
        z = [zsol[i] for i in range(5)]
        r = _max_abs(residual(z), ops)
        if best is None:
            best = (z, r)
        else:  # the later start only where strictly better
            better = r < best[1]
            best = ([ops.if_else(better, a, b) for a, b in zip(z, best[0], strict=True)],
                    ops.if_else(better, r, best[1]))
    assert best is not None
    z, r = _polish(best[0], residual, bounds, ops)
    x, a = _state(z, [vn, ve, vd], [POS[0], POS[1], POS[2]], psi, ops)
    cmds = [z[1], z[1], z[3], z[2], z[2], 0.0, 0.0, z[4], ops.if_else(fan_on, 1.0, 0.0)]
    excess = 0.0  # the polish solves for theta, T and delta_e without their bounds: how far beyond
    for zi, (lo, hi) in zip(z, bounds, strict=True):
        excess = ops.fmax(excess, ops.fmax(lo - zi, zi - hi))
    return ca.Function("trim", [V, POS, FAN, P],
                       [ca.vertcat(*x), ca.vertcat(*a), ca.vertcat(*cmds), z[0], r, excess],
                       ["v_ned", "position", "fan_on", "p"], ["x", "a", "commands", "theta", "residual", "excess"])


def trim(v_ned: tuple[float, float, float], position: tuple[float, float, float] = (0.0, 0.0, 0.0),
         params: VehicleParams | None = None, fan_on: bool = True) -> Trim:
    """Trim for straight flight at NED velocity ``v_ned`` (m/s); raises if none is found."""
    vp = params or default_params()
    out = trim_function()(list(v_ned), list(position), 1.0 if fan_on else 0.0, list(vp.to_flat().values()))
    x, a, cmds = ([float(v) for v in o.full().ravel()] for o in out[:3])
    theta, r, excess = float(out[3]), float(out[4]), float(out[5])
    if not (r <= RESIDUAL_LIMIT and excess <= EXCESS_LIMIT):
        vn, ve, vd = v_ned
        raise MicroraptorError(f"no trim found at v_ned = ({vn:g}, {ve:g}, {vd:g}) m/s within the limits of "
                               f"attitude and effectors (residual {r:.3g}, beyond them by {excess:.3g})")
    return Trim(PlantState(x, a), tuple(cmds), theta, r)
