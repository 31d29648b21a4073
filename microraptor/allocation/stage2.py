"""Stage 2: effector allocation (Section 5), with the constraint strategy of Section 5.2.

Minimise Eq. 18 over ``(T_L, T_R, T_F, delta_L, delta_R, delta_F)`` subject to
Tx, Ty, Tz and n_T as equalities and l_T, m_T inside the Eq. 17 range, which
comes from the surfaces' moment capability at the current dynamic pressure
(and within their rate window).  With the lift fan inactive the Eq. 15 model is
used (4 variables; m_T is fixed by Tz and its range is left to the elevator).
Box bounds are the Eq. 19 position-and-rate windows about the previous command,
so the solution is feasible by construction; Eq. 19 is applied once more as
the final clamp, Eq. 20 hands the residual moments to the aileron and
elevator channels, and a command that saturates raises its weight for the next
cycle (two-group SC-AHP).  A failed solve falls back to the previous command
(clamped) and is flagged; nothing here emits a NaN.

The yawing moment of the aileron (Cn_da) is accounted for in the n equality:
``n_T + (Cn_da / Cl_da) (l_c - l_T) = n_c``, exact whenever the aileron is not
saturated; the paper's n_s = 0 is the case Cn_da = 0.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..aero import AeroFactory, default_aero
from ..ops import MATH
from ..params import VehicleParams, default_params
from ..propulsion import effector_wrench
from . import ahp
from ._common import EXACT_TOL, STALL_STATUSES, acceptable, backend_for, finite_array, predicted_start
from ._problems import STAGE2_NSLACK_OFF, STAGE2_NSLACK_ON, STAGE2_P, stage2_nlp_fan_off, stage2_nlp_fan_on
from .backends import NLPBackend, NLPSolution
from .config import AllocationConfig, Stage2Config, Strategy, default_config
from .limits import Window, effector_windows, moment_range, surface_handoff
from .records import EFFECTOR_NAMES, EffectorState, MomentDemand, SolveInfo, Stage2Result, Wrench, wrench_miss

INF = math.inf
SAT_TOL = 1e-9
SLACK_TOL = 1e-9  # N, N m: total elastic slack of an exact stage-2 answer
_ON_IDX = (0, 1, 2, 3, 4, 5)  # effector index of each fan-on decision variable
_OFF_IDX = (0, 1, 3, 4)


@dataclass
class Stage2Allocator:
    """Stateful stage-2 allocator (one call per control cycle).

    Parameters
    ----------
    params : vehicle data (SI).
    config : allocation tuning data.
    strategy : name of the weight strategy (``config.default_strategy`` if None).
    backend : ``"casadi"`` (default) or ``"slsqp"``.
    """

    params: VehicleParams = field(default_factory=default_params)
    config: AllocationConfig = field(default_factory=default_config)
    strategy: str | None = None
    backend: str = "casadi"
    aero_factory: AeroFactory = default_aero

    def __post_init__(self) -> None:
        self._strategy: Strategy = self.config.strategy(self.strategy)
        self._nlp_on = stage2_nlp_fan_on()
        self._nlp_off = stage2_nlp_fan_off()
        self._solver_on = backend_for(self.backend, self._nlp_on, self.config)
        self._solver_off = backend_for(self.backend, self._nlp_off, self.config)
        rescue, cfg = self.config.stage2.rescue_backend, self.config
        if rescue == CONVEXIFIED:  # the CasADi solver with its Hessian made convex
            rescue, cfg = "casadi", convexified(self.config)
        use = rescue and (rescue != self.backend or cfg is not self.config)
        self._solver_on_rescue = backend_for(rescue, self._nlp_on, cfg) if use else None
        self._solver_off_rescue = backend_for(rescue, self._nlp_off, cfg) if use else None
        c = self.config.stage2
        self.sc = ahp.SelfCorrectingAHP(c.correction, (3, 3), c.ranges, self.config.self_correction)
        self._schedule = ahp.TaskSchedule(self._strategy, 2)
        self.set_params(self.params)
        self.reset()

    @property
    def solver_on(self) -> NLPBackend:
        """The back end of the Eq. 14 (fan on) problem."""
        return self._solver_on

    @property
    def solver_off(self) -> NLPBackend:
        """The back end of the Eq. 15 (fan off) problem."""
        return self._solver_off

    def set_params(self, params: VehicleParams) -> None:
        self.params = params
        self._aero = self.aero_factory(params)
        self._pvec = np.array(list(params.to_flat().values()))

    def reset(self) -> None:
        """Forget the previous command, the warm starts and every self-correction."""
        self.previous: EffectorState | None = None
        self._warm: dict[bool, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._warm_prev: dict[bool, np.ndarray] = {}  # the solution before the warm one, if the two follow on
        self.sc.reset()

    def weights(self, memberships: Sequence[float]) -> np.ndarray:
        """Eq. 18 weights (w_TL, w_TR, w_TF, w_dL, w_dR, w_dF) from the two-group SC-AHP."""
        return self._schedule.weights(memberships, self.sc)

    def solve(self, forces: tuple[float, float, float], moments: MomentDemand, V: float,
              fan_active: bool, measured: EffectorState | None = None, dt: float = 0.01,
              memberships: Sequence[float] | None = None, *,
              windows: tuple[Window, ...] | None = None) -> Stage2Result:
        """One control cycle.

        Parameters
        ----------
        forces : stage-1 thrust demand (Tx, Ty, Tz), N, body axes.
        moments : l_c, m_c, n_c from the rotational dynamics loop (Eq. 4), N m, body axes.
        V : airspeed (m/s), for the surface gains.
        fan_active : use Eq. 14 (True) or Eq. 15 (False).
        measured : actual effector positions; the rate windows start from them on the
            first call (afterwards from the previous command).
        dt : control period (s).
        memberships : flight-task memberships for the weight schedule (cruise-like default).
        windows : this cycle's Eq. 19 windows, where the caller has them already (the
            :func:`~.limits.effector_windows` of the same previous command, ``dt`` and fan model).
        """
        vp, cfg = self.params, self.config.stage2
        prev = self.previous or measured or EffectorState()
        prev_t = prev.as_tuple()
        wins = windows if windows is not None else effector_windows(vp, prev_t, dt, fan_active, cfg.fan_floor)
        Vs = V if math.isfinite(V) else 0.0
        k_l, k_m, k_n = self._aero.surface_gains(Vs)
        l_c, m_c, n_c = (v if math.isfinite(v) else 0.0 for v in (moments.l_c, moments.m_c, moments.n_c))
        Txd, Tyd, Tzd = (v if math.isfinite(v) else 0.0 for v in forces)
        if not fan_active:
            Tyd = 0.0
        mr = moment_range(l_c, m_c, k_l, k_m, wins[6], wins[7])
        mem = memberships if memberships is not None else (0.0, 0.0, 0.0, 1.0, 0.0)
        w = self.weights(mem)
        prices = [cfg.w_slack, cfg.w_slack * cfg.moment_priority]
        p = np.concatenate([[Txd, Tyd, Tzd, l_c, n_c, *mr], w, prices, [self.pairing(prev_t)], self._pvec])
        assert p.size - self._pvec.size == len(STAGE2_P)
        idx = _ON_IDX if fan_active else _OFF_IDX
        nslack = STAGE2_NSLACK_ON if fan_active else STAGE2_NSLACK_OFF
        lbx = np.array([wins[i].lo for i in idx] + [0.0] * nslack)
        ubx = np.array([wins[i].hi for i in idx] + [INF] * nslack)
        solver = self._solver_on if fan_active else self._solver_off
        sol = self._solve_with_restarts(solver, fan_active, prev_t, idx, nslack, p, lbx, ubx)
        ok = _acceptable(solver, sol, lbx, ubx)
        cand = list(prev_t)
        if ok:
            for j, i in enumerate(idx):
                cand[i] = float(sol.x[j])
            last = self._warm.get(fan_active)
            self._warm[fan_active] = (sol.x, sol.lam_x, sol.lam_g)
            if last is None:
                self._warm_prev.pop(fan_active, None)
            else:
                self._warm_prev[fan_active] = last[0]
        else:
            self._warm.pop(fan_active, None)
            self._warm_prev.pop(fan_active, None)
        # Eq. 19: final position/rate clamp of the engine and fan commands (an inactive fan's window is {0}).
        cmd = [wins[i].clamp(cand[i]) for i in range(6)]
        Tx, Ty, Tz, l_T, m_T, n_T = (float(v) for v in effector_wrench(cmd[0], cmd[1], cmd[2], cmd[3], cmd[4],
                                                                        cmd[5], vp.geometry, MATH))
        # Eq. 20: residual moments to the surfaces, within their windows.
        da, de = surface_handoff(l_c - l_T, m_c - m_T, k_l, k_m, wins[6], wins[7], cfg.gain_eps)
        cmd += [da, de]
        l_s, m_s, n_s = k_l * da, k_m * de, k_n * da
        achieved = Wrench(Tx, Ty, Tz, l_T + l_s, m_T + m_s, n_T + n_s)
        sat = tuple(_saturated(cmd[i], wins[i]) for i in range(6)) + (
            abs(l_c - l_T - l_s) > 1e-9 * (1.0 + abs(l_c)),
            abs(m_c - m_T - m_s) > 1e-9 * (1.0 + abs(m_c)),
        )
        bad = self.sc.update({n: cmd[i] for i, n in enumerate(EFFECTOR_NAMES[:6])}, dt)
        commands = EffectorState(*cmd)
        self.previous = commands
        # success: a converged answer that meets the whole demand (forces, and the moments with the
        # surfaces' share) to EXACT_TOL, as in stage 1; an elastic answer that misses (a demand out of
        # reach, or an idle-thrust corner where a nozzle's multiplier exceeds w_slack) is a usable
        # command, not a success
        demand = Wrench(Txd, Tyd, Tzd, l_c, m_c, n_c)
        exact = ok and bool(sol.success) and wrench_miss(achieved, demand) <= EXACT_TOL
        info = SolveInfo(self.backend, exact, sol.status, sol.iterations, sol.solve_time, not ok)
        return Stage2Result(commands, demand, achieved, sat, mr,
                            tuple(float(v) for v in w), tuple(bad), fan_active, info)

    def pairing(self, prev: Sequence[float]) -> float:
        """:func:`pairing_weight` of this allocator's data."""
        return pairing_weight(self.config.stage2, prev)

    def _component_guess(self, p: np.ndarray, fan_active: bool, nslack: int) -> np.ndarray:
        """:func:`component_guess` of this cycle's parameters."""
        return np.array(component_guess(self.params, [float(v) for v in p[:9]], fan_active, nslack))

    def _solve_with_restarts(self, solver: NLPBackend, fan_active: bool, prev_t: tuple[float, ...],
                             idx: tuple[int, ...], nslack: int, p: np.ndarray, lbx: np.ndarray,
                             ubx: np.ndarray) -> NLPSolution:
        """Warm start from the last solution; on failure, restart from the previous command and
        then from the middle of the windows, and last from SLSQP.  An answer with elastic slack
        (a demand not met) may be a local minimum: more starts are tried (after a warm start the
        component guess, after a cold start all of them) and the lowest cost kept.  Restarts
        cost time only when a solve fails or the demand is not met."""
        warm = self._warm.get(fan_active)
        if warm is not None:
            before = self._warm_prev.get(fan_active)
            warm = (np.array(predicted_start(warm[0], warm[0] if before is None else before, before is not None)),
                    warm[1], warm[2])
        guess: np.ndarray | None = None  # the component guess, made when the search gets to it

        def starts() -> Iterator[tuple[np.ndarray, np.ndarray | None, np.ndarray | None]]:
            nonlocal guess
            if warm is not None:
                yield warm
            guess = self._component_guess(p, fan_active, nslack)
            yield guess, None, None
            yield np.array([prev_t[i] for i in idx] + [0.0] * nslack), None, None
            yield 0.5 * (lbx + np.where(np.isfinite(ubx), ubx, lbx)), None, None

        total_time, total_iter = 0.0, 0
        best: NLPSolution | None = None
        for k, (x0, lx, lg) in enumerate(starts()):
            if best is not None and warm is not None and k >= 2:
                # a warm-started inexact answer is checked against the component guess only
                # (saturation lasts for many cycles; one more solve each); a cold start tries every start
                break
            x0 = np.clip(np.where(np.isfinite(x0), x0, 0.0), lbx, ubx)
            sol = solver.solve(x0, p, lbx, ubx, lx, lg)
            total_time += sol.solve_time
            total_iter += max(sol.iterations, 0)
            if sol.status in STALL_STATUSES and not _acceptable(solver, sol, lbx, ubx) and finite_array(sol.x):
                # a stall just off the box (the last QP steps past a bound, at a corner where one
                # engine idles or sits at full thrust): once more from the point put back in the box,
                # by the convexified solver where it is the rescue (the exact Hessian is indefinite there)
                rescue = self._solver_on_rescue if fan_active else self._solver_off_rescue
                again = rescue if rescue is not None and self.config.stage2.rescue_backend == CONVEXIFIED else solver
                sol = again.solve(np.clip(sol.x, lbx, ubx), p, lbx, ubx)
                total_time += sol.solve_time
                total_iter += max(sol.iterations, 0)
            if _acceptable(solver, sol, lbx, ubx):
                if best is None or sol.f < best.f:
                    best = sol
                # An exact answer (no slack) ends the search; an inexact one may be a local
                # minimum of the elastic problem, so the other starts are tried as well.
                if float(np.sum(best.x[len(idx):])) <= SLACK_TOL:
                    break
        if best is None or (warm is None and float(np.sum(best.x[len(idx):])) > SLACK_TOL):
            # Last resort: the rescue solver (another SQP, or this one with a convex Hessian) from the
            # component guess.
            rescue = self._solver_on_rescue if fan_active else self._solver_off_rescue
            if rescue is not None:
                assert guess is not None  # the search went past the warm start, to the component guess
                r = rescue.solve(np.clip(guess, lbx, ubx), p, lbx, ubx)
                total_time += r.solve_time
                total_iter += max(r.iterations, 0)
                if best is None or (_acceptable(rescue, r, lbx, ubx) and r.f < best.f):
                    best = r
        sol = best if best is not None else sol
        return replace(sol, solve_time=total_time, iterations=total_iter)


CONVEXIFIED = "convexified"
"""The stage-2 rescue ``rescue_backend = "convexified"``: sqpmethod with the exact Hessian of each QP made
positive definite by clipping its eigenvalues, which converges from corners where the plain exact
Hessian is indefinite and the QP finds no descent (an idle engine and a vane on its stop)."""

_CONVEXIFY = {"convexify_strategy": "eigen-clip"}


def convexified(cfg: AllocationConfig) -> AllocationConfig:
    """``cfg`` with the CasADi solver options of the :data:`CONVEXIFIED` rescue."""
    return replace(cfg, casadi_options={**cfg.casadi_options, **_CONVEXIFY})


def pairing_weight(c: Stage2Config, prev: Sequence[Any], ops: Any = MATH) -> Any:
    """Weight ``k_pair`` of the nozzle-pairing term for this cycle (see ``_problems._pairing``).

    ``stage2.nozzle_pairing / (1 + (T / T0)^2)`` with ``T`` the mean engine thrust of the
    previous command and ``T0 = stage2.nozzle_pairing_thrust``: the curvature Eq. 18 lacks
    across the pair falls as ``1 / T^2``, so the term fades where the engines thrust hard
    (hover), leaving their split to the moments.
    """
    T = 0.5 * (ops.fmax(prev[0], 0.0) + ops.fmax(prev[1], 0.0))
    r = T / c.nozzle_pairing_thrust
    # r * r, not r ** 2: CasADi squares by a product, Python's ** by pow(), which differs in the
    # last bit now and then (a law must round alike on floats and in the compiled cycle)
    return ops.if_else(c.nozzle_pairing <= 0.0, 0.0, c.nozzle_pairing / (1.0 + r * r))


def component_guess(vp: VehicleParams, p: Sequence[Any], fan_active: bool, nslack: int, ops: Any = MATH
                    ) -> list[Any]:
    """Start point from Eq. 14/15 written in force components, where they are linear.

    With ``X = T cos(delta)``, ``Z = T sin(delta)`` per engine and ``Y = T_F sin(delta_F)``,
    ``W = T_F cos(delta_F)`` for the fan, the six (fan off: four) wrench equations are linear
    and uniquely solvable for l_T, m_T picked inside their Eq. 17 range (surfaces at rest
    where possible).  ``p``: the stage's first nine parameters (:data:`~._problems.STAGE2_P`).
    """
    g = vp.geometry
    Txd, Tyd, Tzd, l_c, n_c, l_lo, l_hi, m_lo, m_hi = p[:9]
    ratio = vp.aero.Cn_da / vp.aero.Cl_da
    l_T = ops.fmin(ops.fmax(l_c, l_lo), l_hi)
    n_T = n_c - ratio * (l_c - l_T)
    if fan_active:
        m_T = ops.fmin(ops.fmax(0.5 * (m_lo + m_hi), m_lo), m_hi)
        S = (m_T + g.d_xf * Tzd) / (g.d_xt + g.d_xf)  # Z_L + Z_R
        W = S - Tzd
        Y = Tyd
        dX = (n_T - g.d_xf * Y) / g.d_yt  # X_L - X_R
    else:
        S, dX = Tzd, n_T / g.d_yt
    dZ = l_T / g.d_yt  # Z_R - Z_L
    XL, XR = 0.5 * (Txd + dX), 0.5 * (Txd - dX)
    ZL, ZR = 0.5 * (S - dZ), 0.5 * (S + dZ)
    eng = [ops.hypot(XL, ZL), ops.hypot(XR, ZR), ops.atan2(ZL, XL), ops.atan2(ZR, XR)]
    if not fan_active:
        return eng + [0.0] * nslack
    return [eng[0], eng[1], ops.hypot(Y, W), eng[2], eng[3], ops.atan2(Y, W)] + [0.0] * nslack


def _acceptable(solver: NLPBackend, sol: NLPSolution, lbx: np.ndarray, ubx: np.ndarray) -> bool:
    """:func:`acceptable` for the problem ``solver`` solves (a stall is a usable command here)."""
    return acceptable(solver.definition, sol, lbx, ubx)


def _saturated(x: float, w: Window) -> bool:
    """A command sits on its Eq. 19 window while the window is a real interval or a rate step."""
    return w.hi > w.lo and w.at_bound(x, SAT_TOL * (1.0 + abs(x)))


__all__ = ["Stage2Allocator", "CONVEXIFIED", "convexified", "pairing_weight", "component_guess"]
