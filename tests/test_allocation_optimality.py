"""The allocator's answers are optimal for the paper's problems as this file writes them, not as the solver's.

Comparing two back ends on one problem builder cannot see a wrong objective (both solve it).
Here Eq. 7 (stage 1) and Eq. 18 (stage 2) and their constraints, Eq. 2 and Eq. 14/15/17, are
written out below from the paper (with the project's documented readings: ``alpha_balance =
-gamma_k``, the thrust coupling cone and the vane's yaw balance, the nozzle-pairing term,
docs/readings.md section 5), and each returned point is checked

- against the first-order (KKT) conditions of that problem: gradients by central finite
  differences, the active inequalities and bounds read off the point, multipliers by least
  squares; stationarity must hold and every inequality multiplier must have the right sign;
- against a brute-force search over the problem's free directions (stage 1: the three wind
  angles, the thrust following from Eq. 2; stage 2 with the fan off: the one degree of freedom
  that the three equalities leave to four effectors), refined by a bounded 1-D or simplex search.

The weights, windows and moment ranges are the allocator's own inputs for the cycle (the AHP
and the limits are tested elsewhere); the cases are attainable by construction (no slack).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest
from scipy.optimize import minimize, minimize_scalar

from microraptor import frames
from microraptor.aero import FullEnvelopeAero
from microraptor.allocation import EffectorState, FlightState, MomentDemand, Stage1Allocator, Stage2Allocator
from microraptor.allocation import TranslationalDemand as Demand
from microraptor.allocation.config import default_config
from microraptor.allocation.limits import effector_windows
from microraptor.params import default_params
from microraptor.propulsion import effector_wrench

VP = default_params()
CFG2 = default_config().stage2
AERO = FullEnvelopeAero(VP.aero, VP.geometry, VP.environment)
GEO, M_KG, G = VP.geometry, VP.mass.m, VP.environment.g
Fn = Callable[[np.ndarray], float]


# --------------------------------------------------------------------------- first-order conditions
def gradient(f: Fn, x: np.ndarray) -> np.ndarray:
    g = np.zeros_like(x)
    for i in range(x.size):
        h = 1e-6 * (1.0 + abs(x[i]))
        e = np.zeros_like(x)
        e[i] = h
        g[i] = (f(x + e) - f(x - e)) / (2.0 * h)
    return g


def kkt_residual(f: Fn, eqs: Sequence[Fn], ineqs: Sequence[Fn], lb: np.ndarray, ub: np.ndarray,
                 x: np.ndarray, active_tol: float = 1e-7) -> tuple[float, float, np.ndarray]:
    """(stationarity residual / |grad f|, most negative inequality multiplier / |grad f|, multipliers).

    Inequalities are ``c(x) <= 0``; a bound is active within ``active_tol`` of it.
    """
    gf = gradient(f, x)
    cols, kinds = [gradient(h, x) for h in eqs], ["eq"] * len(eqs)
    for c in ineqs:
        if c(x) > -active_tol:
            cols.append(gradient(c, x))
            kinds.append("ineq")
    for j in range(x.size):
        e = np.zeros_like(x)
        if x[j] - lb[j] < active_tol * (1.0 + abs(lb[j])):
            e[j] = -1.0
        elif ub[j] - x[j] < active_tol * (1.0 + abs(ub[j])):
            e[j] = 1.0
        else:
            continue
        cols.append(e)
        kinds.append("ineq")
    A = np.array(cols).T if cols else np.zeros((x.size, 0))
    lam = np.linalg.lstsq(A, -gf, rcond=None)[0] if cols else np.zeros(0)
    scale = max(np.linalg.norm(gf), 1e-12)
    resid = np.linalg.norm(gf + A @ lam) / scale
    signs = [lam[k] for k, kind in enumerate(kinds) if kind == "ineq"]
    return resid, (min(signs) / scale if signs else 0.0), lam


# --------------------------------------------------------------------------- stage 1: Eq. 7 s.t. Eq. 2
S1_CASES = {
    "cruise, speeding up": (Demand(0.4, 0.0, 0.02), FlightState(20.0, 0.0, 0.0, 0.05, 0.0, 0.0, 0, 0, 0)),
    "turning at 15 m/s": (Demand(0.0, 0.25, 0.0), FlightState(15.0, 0.0, 0.3, 0.15, 0.0, 0.1, 0, 0, 0)),
    "transition climb": (Demand(0.5, 0.0, 0.05), FlightState(10.0, 0.05, 0.0, 0.3, 0.0, 0.0, 0, 0, 0)),
}


class Stage1Problem:
    """Eq. 7 and Eq. 2 of one cycle, written from the paper with the allocator's weights and bounds."""

    def __init__(self, s1: Stage1Allocator, demand: Demand, state: FlightState,
                 angles0: tuple[float, float, float], steady: bool = False) -> None:
        """``steady``: the fixed point of the cycles (alpha = alpha_0: no S1 term) with alpha_balance = 0."""
        self.V, self.gk, self.ck, *a_k = s1.eq2_parameters(demand, state)
        self.a_k = np.array(a_k)
        self.w = s1.weights(s1.memberships(demand, state)).copy()
        self.angles0 = np.array(angles0)
        self.alpha_bal = 0.0 if steady else -self.gk  # docs/readings.md: zero pitch attitude in the S2 term
        if steady:
            self.w[:3] = 0.0
        c1 = s1.config.stage1
        n, v = c1.coupling_angles
        self.tan_n, self.k_yaw, self.floor = math.tan(n), c1.yaw_balance, s1.config.stage2.fan_floor
        self.T2 = 2.0 * (s1.params.engines.T_max - c1.engine_reserve)  # N: the engines' planned forward thrust
        lb, ub = s1._bounds(True, self.gk, None, self.V)
        self.lb, self.ub = lb[:6], ub[:6]
        # the vane's reach: tan(vane) times the fan's lift beyond its floor, the fan carrying d_xt / (d_xt + d_xf)
        # of -Tz (Eq. 14's pitch row with no pitching moment) at the Tz that meets Eq. 2 at the start angles
        Tz0 = self.thrust_for(*angles0)[2]
        reach = math.tan(v) * max(-GEO.d_xt * Tz0 / (GEO.d_xt + GEO.d_xf) - c1.vane_lift_floor, 0.0)
        self.lb[4], self.ub[4] = max(self.lb[4], -reach), min(self.ub[4], reach)

    def J(self, x: np.ndarray) -> float:
        w, (a, b, m, Tx, Ty, Tz) = self.w, x
        d = x[:3] - self.angles0
        return float(w[0] * d[0] ** 2 + w[1] * d[1] ** 2 + w[2] * d[2] ** 2
                     + w[3] * (a - self.alpha_bal) ** 2 + w[4] * b ** 2 + w[5] * m ** 2
                     + w[6] * Tx ** 2 + w[7] * Ty ** 2 + w[8] * Tz ** 2)

    def _forces_but_thrust(self, a: float, b: float, m: float) -> np.ndarray:
        """Aerodynamic force and weight in the flight-path frame, less m a_k (N)."""
        D, C, L = AERO.forces(self.V, a, b)
        FA = frames.matvec(frames.L_ka(m), (-D, C, -L))
        W = frames.matvec(frames.L_kg(self.gk, self.ck), (0.0, 0.0, M_KG * G))
        return np.array(FA) + np.array(W) - M_KG * self.a_k

    def eq2(self, x: np.ndarray) -> np.ndarray:
        """Eq. 2 in the flight-path frame: thrust + aerodynamic force + weight = m a_k."""
        return np.array(frames.matvec(frames.L_kb(*x[:3]), x[3:])) + self._forces_but_thrust(*x[:3])

    def thrust_for(self, a: float, b: float, m: float) -> np.ndarray:
        """The body thrust that meets Eq. 2 at these wind angles (L_kb is a rotation)."""
        return np.array(frames.matvec(frames.transpose(frames.L_kb(a, b, m)), -self._forces_but_thrust(a, b, m)))

    def cone(self, x: np.ndarray) -> list[float]:
        """The nozzles' coupling (less the running fan's least lift) and the vane's yaw balance against
        the engines' forward thrust and their room to the planned thrust (each <= 0)."""
        Tx, Ty, Tz = x[3:]
        k = self.k_yaw
        return [Tz - self.tan_n * Tx + self.floor,
                k * GEO.d_xf * Ty - GEO.d_yt * Tx, -k * GEO.d_xf * Ty - GEO.d_yt * Tx,
                k * GEO.d_xf * Ty - GEO.d_yt * (self.T2 - Tx), -k * GEO.d_xf * Ty - GEO.d_yt * (self.T2 - Tx)]

    def feasible(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(x >= self.lb - tol) and np.all(x <= self.ub + tol) and max(self.cone(x)) <= tol)


def _solve_stage1(case: str) -> tuple[Stage1Problem, np.ndarray]:
    demand, state = S1_CASES[case]
    s1 = Stage1Allocator(strategy="strategy2")  # its S3 weights price Tz twice Tx
    angles0 = (state.alpha, state.beta, state.mu)
    sol = s1.solve_raw(demand, state, s1.weights(s1.memberships(demand, state)), angles0, True)
    assert sol.success
    assert np.sum(sol.x[6:]) < 1e-9  # attainable: no slack
    return Stage1Problem(s1, demand, state, angles0), np.asarray(sol.x[:6], float)


@pytest.mark.parametrize("case", list(S1_CASES))
def test_stage1_answer_meets_the_first_order_conditions_of_eq7(case: str) -> None:
    pb, x = _solve_stage1(case)
    assert abs(pb.w[6] - pb.w[8]) > 0.1 * max(pb.w[6], pb.w[8])  # Tx and Tz priced apart: a swap would show
    assert np.abs(pb.eq2(x)).max() < 1e-7
    eqs = [lambda z, i=i: float(pb.eq2(z)[i]) for i in range(3)]
    ineqs = [lambda z, i=i: float(pb.cone(z)[i]) for i in range(len(pb.cone(x)))]
    resid, worst_sign, _ = kkt_residual(pb.J, eqs, ineqs, pb.lb, pb.ub, x)
    assert resid < 1e-4, f"stationarity of Eq. 7's Lagrangian off by {resid:.2e} of |grad J|"
    assert worst_sign > -1e-6


@pytest.mark.parametrize("case", list(S1_CASES))
def test_stage1_answer_is_the_best_of_a_brute_force_search_over_the_wind_angles(case: str) -> None:
    pb, x = _solve_stage1(case)

    def J_of_angles(ang: np.ndarray) -> float:
        z = np.concatenate([ang, pb.thrust_for(*ang)])
        return pb.J(z) if pb.feasible(z) else math.inf

    grid = [np.linspace(x[i] - span, x[i] + span, 17) for i, span in enumerate((0.3, 0.15, 0.3))]
    points = np.array(np.meshgrid(*grid)).reshape(3, -1).T
    costs = np.array([J_of_angles(p) for p in points])
    best = (float(costs.min()), points[int(np.argmin(costs))])
    refined = minimize(J_of_angles, best[1], method="Nelder-Mead",
                       options={"xatol": 1e-9, "fatol": 1e-14, "maxiter": 4000})
    J_star = pb.J(x)
    assert J_star <= min(best[0], refined.fun) * (1.0 + 1e-6) + 1e-12
    assert refined.fun >= J_star * (1.0 - 1e-6) - 1e-12
    np.testing.assert_allclose(refined.x, x[:3], atol=2e-4)


# C7 (docs/readings.md): the steady optimum of stage 1 alone on the Eq. 21 path in level flight,
# as the readings print it (to the digits printed: half a unit of the last one)
C7 = {"strategy1": ((117.0, 0.16), (153.0, 15.1), (193.3, 0.46), (224.0, 14.7), (260.2, 0.12)),
      "strategy2": ((117.0, 0.16), (153.0, 37.7), (193.3, 84.6))}


def _printed_precision(printed: float) -> float:
    text = repr(printed)
    return 0.5 * 10.0 ** -(len(text.split(".")[1]) if "." in text else 0)


@pytest.mark.parametrize(("strategy", "t", "alpha_deg"), [(s, t, a) for s, rows in C7.items() for t, a in rows])
def test_c7_steady_optimum_against_a_derivation_of_eq7_alone(strategy: str, t: float, alpha_deg: float) -> None:
    """The steady optimum (``steady_optimum``) against Eq. 7 minimised here over alpha alone (beta = mu = 0
    by symmetry, the thrust from Eq. 2), and both against the readings' printed C7 value."""
    V = 15.0 * math.sin(t / 30.0 - 0.5 * math.pi) + 16.0  # Eq. 21 in level flight
    Vd = 0.5 * math.cos(t / 30.0 - 0.5 * math.pi)
    demand, state = Demand(Vd, 0.0, 0.0), FlightState(V, 0.0, 0.0, 0.0, 0.0, 0.0)
    s1 = Stage1Allocator(strategy=strategy, alpha_balance="zero")
    pb = Stage1Problem(s1, demand, state, (0.0, 0.0, 0.0), steady=True)

    def J_of_alpha(a: float) -> float:
        z = np.concatenate([[a, 0.0, 0.0], pb.thrust_for(a, 0.0, 0.0)])
        return pb.J(z) if pb.feasible(z) else math.inf

    grid = np.linspace(pb.lb[0], pb.ub[0], 3601)
    k = int(np.argmin([J_of_alpha(a) for a in grid]))
    ref = minimize_scalar(J_of_alpha, bounds=(grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]),
                          method="bounded", options={"xatol": 1e-10}).x
    code = s1.steady_optimum(demand, state).x[0]
    assert math.degrees(code) == pytest.approx(math.degrees(ref), abs=1e-3)  # the derivation's own error
    assert math.degrees(ref) == pytest.approx(alpha_deg, abs=_printed_precision(alpha_deg))


# --------------------------------------------------------------------------- stage 2: Eq. 18 s.t. Eq. 14/15, 17
PREV = {False: EffectorState(6.0, 6.0, 0.0, -0.3, -0.3, 0.0, 0.0, 0.0),
        True: EffectorState(12.0, 12.0, 20.0, -1.0, -1.0, 0.0, 0.0, 0.0)}
DT = 0.02
# (fan, V, where inside its Eq. 19 window each of T_L, T_R, T_F, d_L, d_R, d_F is, 0..1): the demand
# is the Eq. 14 wrench of those commands (surfaces at rest), so it is attainable by construction
S2_CASES = {
    "fan off, cruise": (False, 20.0, (0.45, 0.55, 0.0, 0.6, 0.4, 0.5)),
    "fan off, nozzles apart": (False, 14.0, (0.3, 0.7, 0.0, 0.2, 0.9, 0.5)),
    "fan on, transition": (True, 8.0, (0.5, 0.45, 0.5, 0.55, 0.45, 0.6)),
    "fan on, hover": (True, 0.5, (0.6, 0.6, 0.7, 0.3, 0.35, 0.45)),
    "fan on, fast transition": (True, 24.0, (0.55, 0.5, 0.3, 0.7, 0.65, 0.5)),  # surfaces leave m_T room
}


def _demand(fan: bool, where: Sequence[float]) -> tuple[tuple[float, float, float], MomentDemand]:
    wins = effector_windows(VP, PREV[fan].as_tuple(), DT, fan, CFG2.fan_floor)
    u = [w.lo + f * (w.hi - w.lo) for w, f in zip(wins[:6], where, strict=True)]
    Tx, Ty, Tz, l_T, m_T, n_T = effector_wrench(*u, GEO)
    return (Tx, Ty, Tz), MomentDemand(l_T, m_T, n_T)


class Stage2Problem:
    """Eq. 18 (with the pairing term) s.t. Eq. 14 or 15 and the Eq. 17 ranges, written out here."""

    def __init__(self, s2: Stage2Allocator, fan: bool, V: float, forces: tuple[float, float, float],
                 moments: MomentDemand, prev: EffectorState, dt: float, weights: Sequence[float],
                 moment_range: Sequence[float]) -> None:
        self.fan, self.forces, self.moments = fan, np.array(forces), moments
        self.w = np.array(weights)
        self.k_pair = s2.pairing(prev.as_tuple())
        self.ratio = VP.aero.Cn_da / VP.aero.Cl_da  # the aileron's yaw per roll (it takes l's residual)
        self.l_lo, self.l_hi, self.m_lo, self.m_hi = moment_range
        wins = effector_windows(VP, prev.as_tuple(), dt, fan, CFG2.fan_floor)
        self.idx = (0, 1, 2, 3, 4, 5) if fan else (0, 1, 3, 4)
        self.lb = np.array([wins[i].lo for i in self.idx])
        self.ub = np.array([wins[i].hi for i in self.idx])

    def full(self, x: np.ndarray) -> tuple[float, float, float, float, float, float]:
        """(T_L, T_R, T_F, d_L, d_R, d_F) of the problem's variables."""
        return tuple(x) if self.fan else (x[0], x[1], 0.0, x[2], x[3], 0.0)  # type: ignore[return-value]

    def J(self, x: np.ndarray) -> float:
        TL, TR, TF, dL, dR, dF = self.full(x)
        w = self.w
        return float(w[0] * TL ** 2 + w[1] * TR ** 2 + w[2] * TF ** 2 + w[3] * dL ** 2 + w[4] * dR ** 2
                     + w[5] * dF ** 2 + self.k_pair * 0.5 * (w[3] + w[4]) * (dL - dR) ** 2)

    def wrench(self, x: np.ndarray) -> np.ndarray:
        """Eq. 14: each engine's thrust T (cos d, 0, sin d) at (-d_xt, -+d_yt, 0), the fan's at (d_xf, 0, 0)."""
        TL, TR, TF, dL, dR, dF = self.full(x)
        XL, ZL, XR, ZR = TL * math.cos(dL), TL * math.sin(dL), TR * math.cos(dR), TR * math.sin(dR)
        Y, W = TF * math.sin(dF), TF * math.cos(dF)
        return np.array([XL + XR, Y, ZL + ZR - W, GEO.d_yt * (ZR - ZL), GEO.d_xt * (ZL + ZR) + GEO.d_xf * W,
                         GEO.d_yt * (XL - XR) + GEO.d_xf * Y])

    def equalities(self) -> list[Fn]:
        m = self.moments

        def yaw(z: np.ndarray) -> float:
            r = self.wrench(z)
            return float(r[5] + self.ratio * (m.l_c - r[3]) - m.n_c)

        rows = (0, 1, 2) if self.fan else (0, 2)
        return [lambda z, i=i: float(self.wrench(z)[i] - self.forces[i]) for i in rows] + [yaw]

    def ranges(self) -> list[Fn]:
        out = [lambda z: float(self.l_lo - self.wrench(z)[3]), lambda z: float(self.wrench(z)[3] - self.l_hi)]
        if self.fan:
            out += [lambda z: float(self.m_lo - self.wrench(z)[4]), lambda z: float(self.wrench(z)[4] - self.m_hi)]
        return out


def _solve_stage2(case: str) -> tuple[Stage2Problem, np.ndarray]:
    fan, V, where = S2_CASES[case]
    forces, moments = _demand(fan, where)
    s2 = Stage2Allocator()
    prev, dt = PREV[fan], DT
    s2.previous = prev
    r = s2.solve(forces, moments, V, fan, None, dt)
    assert r.info.success
    pb = Stage2Problem(s2, fan, V, forces, moments, prev, dt, r.weights, r.moment_range)
    x = np.array([r.commands.as_tuple()[i] for i in pb.idx])
    return pb, x


@pytest.mark.parametrize("case", list(S2_CASES))
def test_stage2_answer_meets_the_first_order_conditions_of_eq18(case: str) -> None:
    pb, x = _solve_stage2(case)
    assert max(abs(h(x)) for h in pb.equalities()) < 1e-7
    assert max(c(x) for c in pb.ranges()) < 1e-7
    resid, worst_sign, _ = kkt_residual(pb.J, pb.equalities(), pb.ranges(), pb.lb, pb.ub, x)
    assert resid < 1e-4, f"stationarity of Eq. 18's Lagrangian off by {resid:.2e} of |grad J|"
    assert worst_sign > -1e-6


@pytest.mark.parametrize("case", [c for c, (fan, *_) in S2_CASES.items() if not fan])
def test_stage2_fan_off_answer_is_the_best_along_its_one_free_direction(case: str) -> None:
    """Fan off, Tx, Tz and n fix both engines' forward components and the sum of their vertical ones;
    what is left is how the vertical thrust splits, Z_L (then Z_R = Tz - Z_L, l_T = d_yt (Z_R - Z_L))."""
    pb, x = _solve_stage2(case)
    Txd, _, Tzd = pb.forces
    m = pb.moments

    def point(ZL: float) -> np.ndarray:
        ZR = Tzd - ZL
        l_T = GEO.d_yt * (ZR - ZL)
        n_T = m.n_c - pb.ratio * (m.l_c - l_T)
        dX = n_T / GEO.d_yt  # X_L - X_R
        XL, XR = 0.5 * (Txd + dX), 0.5 * (Txd - dX)
        return np.array([math.hypot(XL, ZL), math.hypot(XR, ZR), math.atan2(ZL, XL), math.atan2(ZR, XR)])

    def cost(ZL: float) -> float:
        z = point(ZL)
        ok = np.all(z >= pb.lb - 1e-12) and np.all(z <= pb.ub + 1e-12) and max(c(z) for c in pb.ranges()) <= 1e-12
        return pb.J(z) if ok else math.inf

    span = np.linspace(Tzd - 60.0, 60.0, 24001)
    costs = np.array([cost(z) for z in span])
    k = int(np.argmin(costs))
    assert math.isfinite(costs[k])
    lo, hi = span[max(k - 1, 0)], span[min(k + 1, span.size - 1)]
    refined = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
    J_star = pb.J(x)
    assert J_star <= min(costs[k], refined.fun) * (1.0 + 1e-7) + 1e-14
    assert refined.fun >= J_star * (1.0 - 1e-6) - 1e-14
    np.testing.assert_allclose(point(refined.x), x, atol=1e-4)
