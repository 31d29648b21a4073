"""Steady straight-flight trim of the plant (wings level, symmetric effectors).

Given an NED velocity, find the pitch attitude theta, the common engine thrust
T (= T_L = T_R), the common nozzle angle delta (= delta_L = delta_R), the fan
thrust T_F and the elevator delta_e that make the linear acceleration and the
pitching moment zero.  Five unknowns meet three equations; the remaining
freedom is spent, in the spirit of the paper's strategy 1, on a small pitch
attitude, small nozzle deflections, small fan thrust and a small angle of attack (SLSQP with the equalities as
constraints).  Lateral forces and moments vanish by symmetry.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from . import frames
from .errors import MicroraptorError
from .params import VehicleParams, default_params
from .plant import NA, PlantState, body_wrench, default_aero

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


def _reproducible(z: np.ndarray, residual: Callable[[np.ndarray], np.ndarray],
                  bounds: list[tuple[float, float]]) -> tuple[np.ndarray, float]:
    """The trim to the last bit whatever the optimiser's round-off.

    SLSQP's last digits depend on the machine's floating-point state (they were
    seen to differ between two processes), and the closed loop amplifies any
    difference in the initial state.  So the optimiser's free choice (nozzle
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
        J = np.empty((3, 3))
        for k, i in enumerate(_SOLVED):
            dz = np.zeros_like(z)
            dz[i] = 1e-7 * max(1.0, abs(z[i]))
            J[:, k] = (residual(z + dz) - residual(z - dz)) / (2 * dz[i])
        step = np.linalg.lstsq(J, -r, rcond=1e-12)[0]  # delta_e has no authority in hover
        for k, i in enumerate(_SOLVED):
            z[i] += step[k]
    return z, float(np.max(np.abs(residual(z))))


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

    def state(z: np.ndarray) -> tuple[list[float], list[float]]:
        theta, T, delta, T_F, de = z
        q = frames.euler_to_quat(0.0, theta, psi)
        x = [*position, vn, ve, vd, *q, 0.0, 0.0, 0.0]
        return x, _actuators(T, delta, T_F, de)

    def residual(z: np.ndarray) -> np.ndarray:
        x, a = state(z)
        F, M = body_wrench(x, a, (0.0, 0.0, 0.0), vp, aero)
        L_gb = frames.quat_to_dcm(x[6:10])
        Fn = frames.matvec(L_gb, F)
        return np.array([Fn[0] / mg, (Fn[2] + mg) / mg, M[1] / (mg * vp.geometry.d_xt)])

    def cost(z: np.ndarray) -> float:
        theta, T, delta, T_F, de = z
        alpha = theta - gamma
        return float(_W[0] * theta**2 + _W[1] * alpha**2 + _W[2] * delta**2 + _W[3] * T_F**2
                     + _W[4] * de**2 + _W[5] * T**2)

    T_F_lo = f.T_idle if fan_on else 0.0
    T_F_hi = f.T_max if fan_on else 0.0
    bounds = [(-math.pi / 2, math.pi / 2), (e.T_min, e.T_max), (e.delta_min, e.delta_max),
              (T_F_lo, T_F_hi), (-s.channel_max, s.channel_max)]
    best = None
    for z0 in ([gamma, mg / 4, -math.pi / 4, max(T_F_lo, min(mg / 2, T_F_hi)), 0.0],
               [gamma + 0.05, 5.0, 0.0, T_F_lo, 0.0]):
        res = minimize(cost, np.array(z0), method="SLSQP", bounds=bounds,
                       constraints=[{"type": "eq", "fun": residual}],
                       options={"ftol": 1e-12, "maxiter": 300})
        r = float(np.max(np.abs(residual(res.x))))
        if best is None or r < best[1]:
            best = (res.x, r)
    assert best is not None
    z, r = _reproducible(best[0], residual, bounds)
    if r > 1e-6:
        raise MicroraptorError(f"no trim found at v_ned = {v_ned} m/s (residual {r:.3g})")
    x, a = state(z)
    theta, T, delta, T_F, de = (float(v) for v in z)
    cmds = (T, T, T_F, delta, delta, 0.0, 0.0, de, 1.0 if fan_on else 0.0)
    return Trim(PlantState(x, a), cmds, theta, r)
