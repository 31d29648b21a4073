"""Stage 1: optimal split of the translational demand between wind angles and thrust (Section 4).

Minimise Eq. 7 over ``(alpha_c, beta_c, mu_c, Tx, Ty, Tz)`` subject to Eq. 2 as
three elastic equalities (slack pairs with an exact L1 penalty ``stage1.w_slack`` per N:
exact whenever the demand is attainable, the least miss otherwise), with the aerodynamic
forces evaluated at the candidate wind angles and the measured V, gamma, chi.
``alpha_0, beta_0, mu_0`` are the previous stage-1 output; ``alpha_balance`` is ``-gamma``
(default) or 0.  The weights come from the SC-AHP (:mod:`.ahp`): the expert system blends the
strategy's task matrices from the flight state, and a variable that leaves its
range raises its own weight for the next cycle.  With the lift fan inactive,
Ty is held at 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import frames
from ..aero import AeroFactory, default_aero
from ..ops import MATH
from ..params import VehicleParams, default_params
from . import ahp
from ._common import EXACT_TOL, BufferedFunction, acceptable, backend_for, predicted_start
from ._problems import STAGE1_NSLACK, STAGE1_P, STAGE1_X, eq2_function, eq2_residual, fan_share, stage1_nlp
from .backends import NLPBackend, NLPSolution
from .config import AllocationConfig, Stage1Config, Strategy, default_config
from .records import FlightState, SolveInfo, Stage1Result, TranslationalDemand

INF = math.inf
STEADY_REACH_ROUNDS = 8  # rounds of the vane's reach in the steady optimum (2-3 suffice)


def thrust_for_angles(demand: TranslationalDemand, state: FlightState, alpha: float, beta: float,
                      mu: float, vp: VehicleParams, aero_factory: AeroFactory = default_aero
                      ) -> tuple[float, float, float]:
    """Body-axis thrust (N) that satisfies Eq. 2 exactly at the given wind angles (rad)."""
    gk, ck = demand.frame(state.gamma, state.chi)
    prm = (state.V, gk, ck, *demand.a_k(state.V, state.gamma, state.chi))
    return thrust_at_angles(prm, alpha, beta, mu, vp, aero_factory(vp))


def thrust_at_angles(prm: Sequence[Any], alpha: Any, beta: Any, mu: Any, vp: VehicleParams, aero: Any,
                     ops: Any = MATH) -> tuple[Any, Any, Any]:
    """:func:`thrust_for_angles` of Eq. 2's parameters ``prm = (V, gamma_k, chi_k, a_k[3])``."""
    r = eq2_residual((alpha, beta, mu, 0.0, 0.0, 0.0), prm, vp, aero, ops)
    # residual = L_kb T + rest = 0  =>  T = -L_kb^T rest
    T = frames.matvec(frames.transpose(frames.L_kb(alpha, beta, mu, ops)), r)
    return (-T[0], -T[1], -T[2])


def thrust_box(vp: VehicleParams, fan_active: Any, ops: Any = MATH) -> tuple[tuple[Any, Any, Any],
                                                                           tuple[Any, Any, Any]]:
    """Body-axis bounds (N) of the thrust the effectors can produce (Eq. 14/15 over their limits).

    The paper leaves effector limits out of stage 1 (Section 4.1), but the sign
    of Tx cannot be negotiated: with the nozzles in [-90, +15] deg the engines
    never push backwards, so a stage-1 answer with Tx < 0 (which an upright
    hover with a backward force demand produces) is unattainable whatever the
    weights, and its attitude diverges.  The box is the smallest one around the
    attainable set; its corners are not all attainable together (stage 2 and
    the self-correction handle that).  Ty is left to the self-correction.
    """
    e, f = vp.engines, vp.fan
    # nozzle range inside (-180, 180) deg: cos is smallest at the end farther from 0
    cos_min = ops.fmin(ops.cos(e.delta_min), ops.cos(e.delta_max))
    tx = (2 * e.T_max * ops.fmin(cos_min, 0.0), 2 * e.T_max)
    # Ty stays free with the fan on: its range is the self-correction's (Section 4.2, docs/readings.md)
    ty = ops.if_else(fan_active, math.inf, 0.0)
    tz_lo = -2 * e.T_max * ops.fmax(-ops.sin(e.delta_min), 0.0) - ops.if_else(fan_active, f.T_max, 0.0)
    tz_hi = 2 * e.T_max * ops.fmax(ops.sin(e.delta_max), 0.0)
    return (tx[0], -ty, tz_lo), (tx[1], ty, tz_hi)


def engines_thrust(vp: VehicleParams, c: Stage1Config, ops: Any = MATH) -> Any:
    """Forward thrust (N) of both engines the yaw balance counts up to: ``2 (T_max - stage1.engine_reserve)``.

    The reserve keeps each engine's differential for the yawing moments the attitude asks
    (the strategy-2 hover, where the engines carry the weight; Table 3: 24.5 and 24.2 of 25.5 N).
    """
    return 2.0 * ops.fmax(vp.engines.T_max - c.engine_reserve, 0.0)


def nozzle_tangent(c: Stage1Config, nozzle_reach: Any = math.inf, ops: Any = MATH) -> Any:
    """``tan_nozzle`` of the thrust coupling (a right angle leaves its bound out).

    ``nozzle_reach`` (rad): the largest nozzle-up angle the engines reach this cycle (their rate
    window about the last command), when it is below the coupling's nozzle angle; never below
    0: nozzles still pointing down bound the downward thrust to none, but the lift they cannot
    shed this cycle is not asked for (a hard lift row broke the strategy-2 hover's symmetry).
    Infinite: no reach to take (the coupling's own angle).
    """
    big = 1.0e6  # N per N: a bound that never binds
    n = c.coupling_angles[0]
    right = n >= math.pi / 2
    n = ops.if_else(ops.and_(ops.not_(right), ops.fabs(nozzle_reach) < math.inf),
                    ops.fmax(ops.fmin(n, nozzle_reach), 0.0), n)
    return ops.if_else(right, big, ops.tan(n))


def vane_reach(vp: VehicleParams, c: Stage1Config, Tz: Any, fan_active: Any, ops: Any = MATH) -> Any:
    """Largest |Ty| (N) stage 1 asks of the vane with the body thrust ``Tz`` (N, down positive).

    ``tan(vane) max(W - stage1.vane_lift_floor, 0)`` with ``W = -fan_share Tz`` the fan's lift
    (:func:`~._problems.fan_share`): the vane tilts only the lift the fan carries, and at a few
    tenths of a newton of it its angle ``asin(Ty / T_F)`` swings stop to stop for a few
    hundredths of a newton.  0 with the fan inactive; unbounded with the vane's angle at 90 deg.
    """
    vane = c.coupling_angles[1]
    W = -fan_share(vp.geometry) * Tz
    reach = ops.if_else(ops.fabs(W) < math.inf, ops.tan(vane) * ops.fmax(W - c.vane_lift_floor, 0.0), 0.0)
    return ops.if_else(fan_active, ops.if_else(vane >= math.pi / 2, math.inf, reach), 0.0)


def yaw_reserve(vp: VehicleParams, c: Stage1Config, V: Any, ops: Any = MATH) -> Any:
    """Least forward thrust (N) whose differential holds ``stage1.yaw_reserve_beta`` of sideslip.

    ``q S b |Cn_beta| sin(beta_r) / d_yt`` at airspeed ``V`` (m/s): the airframe's
    directional moment at that sideslip over the engines' arm (0 with the reserve off).
    """
    beta_r, g = c.yaw_reserve_beta, vp.geometry  # in [0, 90) deg: 0 is off
    V = ops.if_else(ops.fabs(V) < math.inf, V, 0.0)
    q = 0.5 * vp.environment.rho * V * V
    return q * g.S * g.b * ops.fabs(vp.aero.Cn_beta) * ops.sin(beta_r) / g.d_yt


def into_cone(x: Sequence[Any], vp: VehicleParams, c: Stage1Config, fan_floor: Any, fan_active: Any,
              nozzle_reach: Any = math.inf, ops: Any = MATH) -> list[Any]:
    """``x`` with its thrust moved inside the coupling rows of :func:`stage1_nlp` (a start, N).

    Tx comes within the engines' plan, Tz drops to what the nozzles allow, then |Ty| shrinks
    to the yaw balance.
    """
    tan_n = nozzle_tangent(c, nozzle_reach, ops)
    g, T2 = vp.geometry, engines_thrust(vp, c, ops)
    Tx, Ty, Tz = x[3:6]
    Tx = ops.fmin(Tx, T2)
    Tz = ops.fmin(Tz, tan_n * Tx - ops.if_else(fan_active, fan_floor, 0.0))
    k = c.yaw_balance
    # N: held in yaw (no bound with k = 0)
    held = g.d_yt * ops.fmax(ops.fmin(Tx, T2 - Tx), 0.0) / (g.d_xf * ops.if_else(k != 0.0, k, 1.0))
    hold = ops.if_else(k != 0.0, held, math.inf)
    Ty = ops.if_else(ops.fabs(Ty) > hold, ops.if_else(Ty < 0.0, -hold, hold), Ty)
    return [*x[:3], Tx, Ty, Tz, *x[6:]]


def stage1_bounds(vp: VehicleParams, c: Stage1Config, fan_active: Any, gamma_k: Any,
                  window: tuple[Sequence[Any], Any] | None, V: Any, reach: Any = math.inf,
                  ops: Any = MATH) -> tuple[list[Any], list[Any]]:
    """Box bounds of (alpha, beta, mu, Tx, Ty, Tz) and the Eq. 2 slacks (non-negative).

    ``window = (angles0, dt)`` adds the rate window ``angles0 -+ angle_rate dt``
    about the previous command (rad, s).  Where the window and the static bounds
    (pitch limit) do not meet, the static bound wins and the window collapses
    onto its nearest end.  At airspeed ``V`` (m/s) Tx starts at :func:`yaw_reserve`
    (within the thrust box); |Ty| is within ``reach`` (N, :func:`vane_reach`).
    """
    lo, hi = thrust_box(vp, fan_active, ops)
    # Tx from the yaw reserve (>= 0, so never below the box's lower Tx, which is <= 0) up to the box's end
    lo = (ops.fmin(yaw_reserve(vp, c, V, ops), hi[0]), ops.fmax(lo[1], -reach), lo[2])
    hi = (hi[0], ops.fmin(hi[1], reach), hi[2])
    # pitch attitude gamma_k + alpha within +-pitch_limit (wings level reading)
    s_lo = [ops.fmax(c.alpha_bounds[0], -c.pitch_limit - gamma_k), c.beta_bounds[0], c.mu_bounds[0]]
    s_hi = [ops.fmin(c.alpha_bounds[1], c.pitch_limit - gamma_k), c.beta_bounds[1], c.mu_bounds[1]]
    if window is not None:
        angles0, dt = window
        for i in range(3):
            w_lo, w_hi = angles0[i] - c.angle_rate[i] * dt, angles0[i] + c.angle_rate[i] * dt
            a, b = ops.fmax(s_lo[i], w_lo), ops.fmin(s_hi[i], w_hi)
            # no overlap: the static bound nearest to the window
            end = ops.if_else(w_hi < s_lo[i], s_lo[i], s_hi[i])
            apart = a > b
            s_lo[i], s_hi[i] = ops.if_else(apart, end, a), ops.if_else(apart, end, b)
    return [*s_lo, *lo, *(0.0,) * STAGE1_NSLACK], [*s_hi, *hi, *(INF,) * STAGE1_NSLACK]


@dataclass
class Stage1Allocator:
    """Stateful stage-1 allocator (one call per control cycle).

    Parameters
    ----------
    params : vehicle data (SI).
    config : allocation tuning data.
    strategy : name of the weight strategy (``config.default_strategy`` if None).
    backend : ``"casadi"`` (default) or ``"slsqp"``.
    alpha_balance : ``"minus_gamma"`` or ``"zero"`` (``config.stage1.alpha_balance`` if None).
    """

    params: VehicleParams = field(default_factory=default_params)
    config: AllocationConfig = field(default_factory=default_config)
    strategy: str | None = None
    backend: str = "casadi"
    alpha_balance: str | None = None
    aero_factory: AeroFactory = default_aero

    def __post_init__(self) -> None:
        self._strategy: Strategy = self.config.strategy(self.strategy)
        self._nlp = stage1_nlp(self.aero_factory)
        self._eq2 = BufferedFunction(eq2_function(self.aero_factory), {2: 0.0})
        self._solver = backend_for(self.backend, self._nlp, self.config)
        c = self.config.stage1
        self.sc = ahp.SelfCorrectingAHP(c.correction, (3, 3, 3), c.ranges, self.config.self_correction)
        self._balance = self.alpha_balance or c.alpha_balance
        self._schedule = ahp.TaskSchedule(self._strategy, 1)
        self.set_params(self.params)
        self.reset()

    @property
    def solver(self) -> NLPBackend:
        """The back end that solves this stage's NLP."""
        return self._solver

    def set_params(self, params: VehicleParams) -> None:
        self.params = params
        self._aero = self.aero_factory(params)
        self._pvec = np.array(list(params.to_flat().values()))
        self._eq2.set_input(2, self._pvec)

    def reset(self) -> None:
        """Forget the previous output, the warm start and every self-correction."""
        self.previous: Stage1Result | None = None
        self._x: np.ndarray | None = None
        self._x_prev: np.ndarray | None = None  # the solution before it, if the two follow on
        self._lam_x: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None
        self._gk_prev: float | None = None
        self.sc.reset()

    def weights(self, memberships: Sequence[float] | np.ndarray) -> np.ndarray:
        """Current Eq. 7 weights (9) from the scheduled and self-corrected judgement matrices."""
        return self._schedule.weights(memberships, self.sc)

    @staticmethod
    def eq2_parameters(demand: TranslationalDemand, state: FlightState) -> tuple[float, ...]:
        """``(V, gamma_k, chi_k, a_k[3])``: what Eq. 2 takes of the cycle's demand and state.

        :meth:`solve` makes it once a cycle and hands it to every step that needs it; the
        other methods make it from ``(demand, state)`` when they are not given it.
        """
        gk, ck = demand.frame(state.gamma, state.chi)
        return (state.V, gk, ck, *demand.a_k(state.V, state.gamma, state.chi))

    def memberships(self, demand: TranslationalDemand, state: FlightState,
                    demand_p: tuple[float, ...] | None = None) -> np.ndarray:
        a_lat = (demand_p or self.eq2_parameters(demand, state))[4]
        return ahp.task_memberships(self.config.expert, state.V, state.gamma, a_lat)

    def _coupling(self, nozzle_reach: float | None = None) -> list[float]:
        """``tan_nozzle, cot_vane`` of the thrust coupling (:func:`nozzle_tangent`)."""
        v = self.config.stage1.coupling_angles[1]
        reach = math.inf if nozzle_reach is None else nozzle_reach
        return [nozzle_tangent(self.config.stage1, reach), 0.0 if v >= math.pi / 2 else 1.0 / math.tan(v)]

    def engines_thrust(self) -> float:
        """:func:`engines_thrust` of this allocator's data (N)."""
        return engines_thrust(self.params, self.config.stage1)

    def vane_reach(self, Tz: float, fan_active: bool) -> float:
        """:func:`vane_reach` of this allocator's data (N)."""
        return vane_reach(self.params, self.config.stage1, Tz, fan_active)

    def _into_cone(self, x: np.ndarray, fan_active: bool = True, nozzle_reach: float | None = None) -> np.ndarray:
        """:func:`into_cone` of this allocator's data."""
        reach = math.inf if nozzle_reach is None else nozzle_reach
        return np.array(into_cone(x.tolist(), self.params, self.config.stage1, self.config.stage2.fan_floor,
                                  fan_active, reach), dtype=float)

    def _bounds(self, fan_active: bool, gamma_k: float, window: tuple[tuple[float, float, float], float] | None,
                V: float, Tz_ref: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:func:`stage1_bounds`, |Ty| within :meth:`vane_reach` of ``Tz_ref`` (N, the previous
        command's Tz) where given."""
        reach = self.vane_reach(Tz_ref, fan_active) if Tz_ref is not None else math.inf
        lbx, ubx = stage1_bounds(self.params, self.config.stage1, fan_active, gamma_k, window, V, reach)
        return np.array(lbx, dtype=float), np.array(ubx, dtype=float)

    def yaw_reserve(self, V: float) -> float:
        """:func:`yaw_reserve` of this allocator's data (N)."""
        return yaw_reserve(self.params, self.config.stage1, V)

    def solve_raw(self, demand: TranslationalDemand, state: FlightState, weights: Sequence[float] | np.ndarray,
                  angles0: tuple[float, float, float], fan_active: bool,
                  x0: np.ndarray | None = None, lam_x0: np.ndarray | None = None,
                  lam_g0: np.ndarray | None = None, dt: float | None = None, *,
                  bounds: tuple[np.ndarray, np.ndarray] | None = None,
                  demand_p: tuple[float, ...] | None = None, nozzle_reach: float | None = None) -> NLPSolution:
        """One solve of Eq. 7 s.t. elastic Eq. 2 with explicit weights and alpha_0, beta_0, mu_0.

        No state change.  With ``dt`` (s) the wind angles stay within their rate window
        about ``angles0`` (``stage1.angle_rate``, hard bounds): the S1 term of Eq. 7 prices
        a change, the window bounds it.  ``x0`` may hold the six allocation variables
        only; the slacks then start at the Eq. 2 residual there (a feasible start).  Given
        with its slacks (a warm start), they are kept: a start made feasible by slack would
        pass the SQP's convergence test with the warm multipliers (it tests no complementarity).
        ``bounds``: these box bounds, when the caller already has them (:meth:`_bounds`
        of the same ``fan_active``, frame, ``angles0`` and ``dt``); ``demand_p``: the
        cycle's :meth:`eq2_parameters`, likewise.  ``nozzle_reach``: see :meth:`_coupling`.
        """
        demand_p = demand_p or self.eq2_parameters(demand, state)
        gk = demand_p[1]
        abal = -gk if self._balance == "minus_gamma" else 0.0
        c1 = self.config.stage1
        tail = [self._coupling(nozzle_reach)[0], c1.w_slack, c1.yaw_balance, 1.0 if fan_active else 0.0,
                self.engines_thrust(), self.config.stage2.fan_floor]  # STAGE1_P after the weights
        p = np.concatenate([demand_p, [*angles0, abal], np.asarray(weights, float), tail, self._pvec])
        assert p.size - self._pvec.size == len(STAGE1_P)
        if x0 is None:
            a, b, m = angles0
            x0 = np.array([a, b, m, *thrust_for_angles(demand, state, a, b, m, self.params,
                                                        self.aero_factory)])
        x0 = np.where(np.isfinite(x0), x0, 0.0)
        lbx, ubx = bounds if bounds is not None else self._bounds(
            fan_active, gk, None if dt is None else (angles0, dt), state.V, float(x0[5]))
        x6 = self._into_cone(np.clip(x0[:6], lbx[:6], ubx[:6]), fan_active, nozzle_reach)
        if x0.size > 6:  # slacks given (a warm start): kept, non-negative
            x0 = np.concatenate([x6, np.maximum(x0[6:], 0.0)])
        else:
            r = self._eq2(x6, demand_p)
            x0 = np.concatenate([x6, np.maximum(r, 0.0), np.maximum(-r, 0.0)])
        if lam_x0 is not None and lam_x0.size != x0.size:
            lam_x0 = None
        return self._solver.solve(x0, p, lbx, ubx, lam_x0, lam_g0)

    def eq2_miss(self, demand: TranslationalDemand, state: FlightState, x: Sequence[float] | np.ndarray,
                 demand_p: tuple[float, ...] | None = None) -> tuple[float, float, float]:
        """Eq. 2 residual (N, flight-path frame) of ``x = (alpha, beta, mu, Tx, Ty, Tz)``: the missed force.

        Parameters
        ----------
        demand, state : the cycle's demand and measured flight state.
        x : wind angles (rad) and body-axis thrust (N, FRD); further entries are ignored.
        demand_p : the cycle's :meth:`eq2_parameters`, if the caller has them.
        """
        demand_p = demand_p or self.eq2_parameters(demand, state)
        r = self._eq2(np.asarray(x[:6], dtype=float), demand_p)
        return (float(r[0]), float(r[1]), float(r[2]))

    def _acceptable(self, sol: NLPSolution, lbx: np.ndarray, ubx: np.ndarray, allow_stall: bool = True) -> bool:
        """:func:`acceptable` for this stage's NLP.

        Every point of the elastic problem is feasible, so a warm-started solve that
        stalls at its own start would be "acceptable" forever and freeze the command
        (seen under a Jacobi schedule at 32 m/s): the warm solve must converge, and
        only the cold retry may end in a stall.
        """
        return acceptable(self._nlp, sol, lbx, ubx, allow_stall)

    def steady_optimum(self, demand: TranslationalDemand, state: FlightState,
                       memberships: Sequence[float] | np.ndarray | None = None, fan_active: bool = True
                       ) -> NLPSolution:
        """Fixed point of the cycle-to-cycle iteration: Eq. 7 without the S1 (change) term.

        At a fixed point alpha = alpha_0 (and so on), so the S1 term and its
        gradient vanish and the KKT conditions are those of the problem without it;
        the vane's reach is that of the answer's own Tz (a few rounds of the reach).
        """
        mem = self.memberships(demand, state) if memberships is None else memberships
        w = self.weights(mem).copy()
        w[:3] = 0.0
        gk = self.eq2_parameters(demand, state)[1]
        Tz_ref: float | None = None
        best: NLPSolution | None = None
        for _ in range(STEADY_REACH_ROUNDS):
            best = None
            bounds = None if Tz_ref is None else self._bounds(fan_active, gk, None, state.V, Tz_ref)
            for a0 in (state.alpha, 0.0, 0.35, 0.7, 1.05, 1.4):
                sol = self.solve_raw(demand, state, w, (a0, state.beta, state.mu), fan_active, bounds=bounds)
                if sol.success and (best is None or sol.f < best.f):
                    best = sol
            if best is None:
                raise RuntimeError("stage 1 steady optimum: no start converged")
            if Tz_ref is not None and abs(float(best.x[5]) - Tz_ref) <= 1e-9 * (1.0 + abs(Tz_ref)):
                break
            Tz_ref = float(best.x[5])
        assert best is not None
        return best

    def solve(self, demand: TranslationalDemand, state: FlightState, fan_active: bool = True,
              dt: float = 0.01, nozzle_reach: float | None = None) -> Stage1Result:
        """One control cycle: weights, solve (warm-started), fallback, self-correction update.

        ``info.success`` reports an exact answer (converged, Eq. 2 met to ``EXACT_TOL``);
        ``info.fallback`` a cycle whose elastic solve failed even cold-started, so the
        previous angles are held with the box-clipped thrust that meets Eq. 2 there;
        ``residual`` is the Eq. 2 miss (N) of the command in every case.  With
        ``stage1.yaw_reserve_beta`` > 0, Tx stays at or above :meth:`yaw_reserve`.
        ``nozzle_reach`` (rad): the largest nozzle-up angle the engines reach this cycle
        (:meth:`_coupling`; none: the coupling's own angle).
        """
        dp = self.eq2_parameters(demand, state)  # once a cycle, handed to every step below
        mem = self.memberships(demand, state, dp)
        w = self.weights(mem)
        prev = self.previous
        angles0 = (prev.alpha_c, prev.beta_c, prev.mu_c) if prev else (state.alpha, state.beta, state.mu)
        gk = dp[1]
        if self.config.stage1.pitch_referenced > 0.5 and self._gk_prev is not None and prev:
            # alpha_0 of the same pitch attitude in this cycle's frame
            angles0 = (angles0[0] + self._gk_prev - gk, angles0[1], angles0[2])
        self._gk_prev = gk
        # the vane's reach from the last command's Tz (the first cycle: the thrust that meets Eq. 2 at angles0)
        Tz_ref = prev.Tz_c if prev else thrust_for_angles(demand, state, *angles0, self.params, self.aero_factory)[2]
        window = self._bounds(fan_active, gk, (angles0, dt), state.V, Tz_ref)
        x0 = None if self._x is None else np.array(predicted_start(
            self._x, self._x if self._x_prev is None else self._x_prev, self._x_prev is not None))
        sol = self.solve_raw(demand, state, w, angles0, fan_active, x0, self._lam_x, self._lam_g, dt,
                             bounds=window, demand_p=dp, nozzle_reach=nozzle_reach)
        ok = self._acceptable(sol, *window, allow_stall=False)
        if not ok:
            # The elastic problem is feasible inside the window whatever the demand, so a failed
            # warm-started solve is retried cold from the previous command (no multipliers).
            a, b, m = angles0 if all(math.isfinite(v) for v in angles0) else (0.0, 0.0, 0.0)
            sol = self.solve_raw(demand, state, w, (a, b, m), fan_active, None, None, None, dt,
                                 bounds=window if (a, b, m) == angles0 else None, demand_p=dp,
                                 nozzle_reach=nozzle_reach)
            ok = self._acceptable(sol, *window)
        if ok:
            x = sol.x[:6].copy()
            if not fan_active:
                x[4] = 0.0  # the solver returns the fixed bound to round-off
            self._x_prev = self._x
            self._x, self._lam_x, self._lam_g = sol.x, sol.lam_x, sol.lam_g
        else:
            # Last resort: hold the previous angles with the thrust that meets Eq. 2 there, clipped
            # to the box (the missed force is reported as eq2_residual).
            lbx, ubx = window
            T = thrust_for_angles(demand, state, a, b, m, self.params, self.aero_factory)
            if not all(math.isfinite(v) for v in T):
                T = prev_T(prev)
            x = self._into_cone(np.clip(np.array([a, b, m, *T]), lbx[:6], ubx[:6]), fan_active,  # fan off: Ty = 0
                                nozzle_reach)
            self._x, self._x_prev, self._lam_x, self._lam_g = None, None, None, None
        values = dict(zip(STAGE1_X, x, strict=True))
        bad = self.sc.update(values, dt)
        resid = max(abs(v) for v in self.eq2_miss(demand, state, x, dp))  # Eq. 2 miss (N)
        # success: a converged answer that meets Eq. 2 exactly (zero slack); an elastic answer that
        # misses an unattainable demand is a usable command (no fallback) but not a success
        exact = ok and bool(sol.success) and resid <= EXACT_TOL
        info = SolveInfo(self.backend, exact, sol.status, sol.iterations, sol.solve_time, not ok)
        out = Stage1Result(float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(x[4]), float(x[5]),
                           tuple(float(v) for v in w), tuple(float(v) for v in mem), tuple(bad),
                           fan_active, resid if math.isfinite(resid) else INF, info)
        self.previous = out
        return out


def prev_T(prev: Stage1Result | None) -> tuple[float, float, float]:
    if prev is None:
        return (0.0, 0.0, 0.0)
    return (prev.Tx_c, prev.Ty_c, prev.Tz_c)


__all__ = ["Stage1Allocator", "thrust_for_angles", "thrust_at_angles", "thrust_box", "engines_thrust", "nozzle_tangent",
           "vane_reach", "yaw_reserve", "into_cone", "stage1_bounds"]
