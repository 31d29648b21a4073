"""Steady straight-flight trim of the plant (wings level, symmetric effectors).

Given an NED velocity, find the pitch attitude theta, the common engine thrust
T (= T_L = T_R), the common nozzle angle delta (= delta_L = delta_R), the fan
thrust T_F and the elevator delta_e that make the linear acceleration and the
pitching moment zero.  Five unknowns meet three equations; the remaining
freedom is spent, in the spirit of the paper's strategy 1, on a small pitch
attitude, small nozzle deflections, small fan thrust and a small angle of attack (CasADi's
sqpmethod with the equalities as constraints, on the plant's own force and moment
expressions).  Lateral forces and moments vanish by symmetry.

The trim is the same to the last bit in every process: CasADi's virtual machine and its
QP solver use no BLAS, and the polish below works in plain floats.  (SciPy's SLSQP and
NumPy's LAPACK do not: their last bits follow the BLAS thread count of the host process.)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import frames
from .aero import default_aero
from .errors import MicroraptorError
from .ops import MATH, casadi_ops
from .params import VehicleParams, default_params
from .plant import NA, PlantState, body_wrench
from .sqpmethod import sqpmethod_options

# Penalties on the trim freedom (strategy-1 spirit: small attitude first):
# theta, alpha (rad^-2), delta (rad^-2), T_F (N^-2), delta_e (rad^-2), T (N^-2)
_W = (2.0, 0.2, 0.02, 2e-3, 1.0, 1e-4)
_TOL = 1e-9


@dataclass(frozen=True)
class Trim:
    """Trimmed state and the effector commands that hold it (SI)."""

    state: PlantState
    commands: tuple[float, ...]  # T_L, T_R, T_F, d_L, d_R, d_F, d_a, d_e, fan_on
    theta: float
    residual: float


def _actuators(T: float, delta: float, T_F: float, de: float) -> list[float]:
    a = [0.0] * NA
    a[0] = a[1] = T
    a[2] = T_F
    a[3] = a[4] = delta
    a[6], a[7], a[8], a[9] = de, de, -de, -de  # mix_surfaces(0, de)
    return a


_FREE = (2, 3)  # delta, T_F: the optimiser's choice
_SOLVED = (0, 1, 4)  # theta, T, delta_e: fixed by the three equalities
_GRID = 1e-6  # rad, N: the optimiser's free choice is rounded to this


def _newton_step(columns: list[list[float]], rhs: list[float]) -> list[float]:
    """Least-squares ``J s = rhs`` for the columns of ``J``, in plain floats.

    A column with no authority (delta_e in hover) gets no step; the others solve the
    normal equations by Gaussian elimination with partial pivoting.  Not LAPACK: its
    last bits depend on the BLAS thread count of the host process (OpenBLAS takes
    other kernels with one thread than with several), and the trim must not.
    """
    scale = max(abs(v) for col in columns for v in col)
    keep = [k for k, col in enumerate(columns) if max(abs(v) for v in col) > 1e-12 * scale]
    n = len(keep)
    a = [[sum(x * y for x, y in zip(columns[i], columns[j], strict=True)) for j in keep]
         + [sum(x * y for x, y in zip(columns[i], rhs, strict=True))] for i in keep]
    for c in range(n):
        p = max(range(c, n), key=lambda i: abs(a[i][c]))
        a[c], a[p] = a[p], a[c]
        for i in range(c + 1, n):
            f = a[i][c] / a[c][c]
            a[i] = [x - f * y for x, y in zip(a[i], a[c], strict=True)]
    x = [0.0] * n
    for c in reversed(range(n)):
        x[c] = (a[c][n] - sum(a[c][j] * x[j] for j in range(c + 1, n))) / a[c][c]
    step = [0.0] * len(columns)
    for k, v in zip(keep, x, strict=True):
        step[k] = v
    return step


def _reproducible(z: np.ndarray, residual: Callable[[np.ndarray], np.ndarray],
                  bounds: list[tuple[float, float]]) -> tuple[np.ndarray, float]:
    """The trim to the last bit whatever the optimiser's round-off.

    The optimiser stops within its tolerance, not at one point, and the closed loop
    amplifies any difference in the initial state.  So the optimiser's free choice (nozzle
    angle, fan thrust) is rounded to a grid and the three equalities are then
    solved for (theta, T, delta_e) by Newton's method to round-off.
    """
    z = np.array(z, dtype=float)
    for i in _FREE:
        lo, hi = bounds[i]
        z[i] = min(max(round(z[i] / _GRID) * _GRID, lo), hi)
    for _ in range(20):
        r = residual(z)
        if float(np.max(np.abs(r))) < 1e-15:
            break
        columns = []
        for i in _SOLVED:
            dz = np.zeros_like(z)
            dz[i] = 1e-7 * max(1.0, abs(z[i]))
            columns.append([float(v) for v in (residual(z + dz) - residual(z - dz)) / (2 * dz[i])])
        for i, s in zip(_SOLVED, _newton_step(columns, [-float(v) for v in r]), strict=True):
            z[i] += s
    return z, float(np.max(np.abs(residual(z))))


def _solver(equalities: Callable[..., list[Any]], gamma: float) -> Any:
    """sqpmethod + qrqp (exact Hessian) on the trim's cost and equalities."""
    import casadi as ca

    z = ca.SX.sym("z", 5)
    theta, T, delta, T_F, de = (z[i] for i in range(5))
    cost = (_W[0] * theta**2 + _W[1] * (theta - gamma) ** 2 + _W[2] * delta**2 + _W[3] * T_F**2
            + _W[4] * de**2 + _W[5] * T**2)
    opts = sqpmethod_options({"max_iter": 300, "tol_pr": 1e-12, "tol_du": 1e-12})
    return ca.nlpsol("trim", "sqpmethod", {"x": z, "f": cost, "g": ca.vertcat(*equalities(z, casadi_ops()))}, opts)


def trim(v_ned: tuple[float, float, float], position: tuple[float, float, float] = (0.0, 0.0, 0.0),
         params: VehicleParams | None = None, fan_on: bool = True) -> Trim:
    """Trim for straight flight at NED velocity ``v_ned`` (m/s); raises if none is found."""
    vp = params or default_params()
    aero = default_aero(vp)
    vn, ve, vd = v_ned
    _, gamma, chi = frames.path_angles(vn, ve, vd)
    psi = chi if math.hypot(vn, ve) > 1e-9 else 0.0
    e, f, s = vp.engines, vp.fan, vp.surfaces
    mg = vp.mass.m * vp.environment.g

    def state(z: Sequence[Any], ops: Any = MATH) -> tuple[list[Any], list[Any]]:
        theta, T, delta, T_F, de = (z[i] for i in range(5))
        q = frames.euler_to_quat(0.0, theta, psi, ops)
        x = [*position, vn, ve, vd, *q, 0.0, 0.0, 0.0]
        return x, _actuators(T, delta, T_F, de)

    def equalities(z: Sequence[Any], ops: Any = MATH) -> list[Any]:
        x, a = state(z, ops)
        F, M = body_wrench(x, a, (0.0, 0.0, 0.0), vp, aero, ops)
        Fn = frames.matvec(frames.quat_to_dcm(x[6:10]), F)
        return [Fn[0] / mg, (Fn[2] + mg) / mg, M[1] / (mg * vp.geometry.d_xt)]

    def residual(z: np.ndarray) -> np.ndarray:
        return np.array(equalities([float(v) for v in z]))

    T_F_lo = f.T_idle if fan_on else 0.0
    T_F_hi = f.T_max if fan_on else 0.0
    bounds = [(-math.pi / 2, math.pi / 2), (e.T_min, e.T_max), (e.delta_min, e.delta_max),
              (T_F_lo, T_F_hi), (-s.channel_max, s.channel_max)]
    solve = _solver(equalities, gamma)
    best = None
    for z0 in ([gamma, mg / 4, -math.pi / 4, max(T_F_lo, min(mg / 2, T_F_hi)), 0.0],
               [gamma + 0.05, 5.0, 0.0, T_F_lo, 0.0]):
        sol = solve(x0=z0, lbx=[b[0] for b in bounds], ubx=[b[1] for b in bounds], lbg=0.0, ubg=0.0)
        z = np.array(sol["x"], dtype=float).ravel()
        r = float(np.max(np.abs(residual(z))))
        if best is None or r < best[1]:
            best = (z, r)
    assert best is not None
    z, r = _reproducible(best[0], residual, bounds)
    if r > 1e-6:
        raise MicroraptorError(f"no trim found at v_ned = {v_ned} m/s (residual {r:.3g})")
    x, a = state(z)
    theta, T, delta, T_F, de = (float(v) for v in z)
    cmds = (T, T, T_F, delta, delta, 0.0, 0.0, de, 1.0 if fan_on else 0.0)
    return Trim(PlantState(x, a), cmds, theta, r)
