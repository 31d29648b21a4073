"""scipy SLSQP back end over the same CasADi expressions (the comparison baseline).

Cost, gradient, constraints and constraint Jacobian are one compiled CasADi
function evaluated once per new iterate.  SLSQP takes no multipliers, so the
dual warm start is ignored.

SLSQP's quasi-Newton steps and L1 merit line search stall in the flat, curved
valleys of the elastic stage-2 problem (the Maratos effect: a step along the
nonlinear equalities raises their violation to second order, which the merit
function rejects), and it then reports either a failed line search at the
optimum or "success" short of it.  Every SLSQP answer is therefore polished on
its active set: Newton's method on the KKT conditions of the equality
constraints plus the active inequalities and bounds, with the exact Hessian of
the Lagrangian (CasADi).  The answer is a success only when the polished point
is verified: feasible, stationary, with multipliers of the right signs (see
:meth:`SlsqpBackend.polish`); ``lam_x`` and ``lam_g`` are then its multipliers
(CasADi's sign convention), otherwise zeros.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from .nlp import NLPDefinition, NLPSolution


def _scaled_excess(a: np.ndarray, b: np.ndarray) -> float:
    """Largest ``(a - b) / (1 + |limit|)`` over the finite limits (0 if none): a bound violation."""
    lim = np.where(np.isfinite(a), a, b)
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.max(np.where(ok, (a - b) / (1.0 + np.abs(np.where(ok, lim, 0.0))), 0.0), initial=0.0))


_POLISHED_MODES = (0, 8)  # SLSQP exit modes: success, "Positive directional derivative for linesearch"


class SlsqpBackend:
    """Sequential least-squares QP (scipy.optimize, method ``SLSQP``) with box bounds."""

    name = "slsqp"

    def __init__(self, nlp: NLPDefinition, options: Mapping[str, Any]) -> None:
        import casadi as ca

        self.definition = nlp
        opts = {"maxiter": 200, "ftol": 1e-12, **dict(options)}
        self.polish_iter = int(opts.pop("polish_iter", 20))
        self.kkt_tol = float(opts.pop("kkt_tol", 1e-9))
        self.active_tol = float(opts.pop("active_tol", 1e-7))
        self.second_order_tol = float(opts.pop("second_order_tol", 1e-3))
        self.options = opts
        self._fn = ca.Function(f"{nlp.name}_fgj", [nlp.x, nlp.p],
                               [nlp.f, ca.gradient(nlp.f, nlp.x), nlp.g, ca.jacobian(nlp.g, nlp.x)])
        lam = ca.SX.sym("lam", nlp.ng)
        self._hess = ca.Function(f"{nlp.name}_hl", [nlp.x, nlp.p, lam],
                                 [ca.hessian(nlp.f + ca.dot(lam, nlp.g), nlp.x)[0]])
        lbg, ubg = np.asarray(nlp.lbg, float), np.asarray(nlp.ubg, float)
        self._eq = np.flatnonzero(lbg == ubg)
        self._lo = np.flatnonzero((lbg != ubg) & np.isfinite(lbg))
        self._hi = np.flatnonzero((lbg != ubg) & np.isfinite(ubg))
        self._lbg, self._ubg = lbg, ubg

    def solve(self, x0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              lam_x0: np.ndarray | None = None, lam_g0: np.ndarray | None = None) -> NLPSolution:
        from scipy.optimize import minimize

        cache: dict[str, Any] = {"x": None}
        pv = np.asarray(p, float)

        def ev(x: np.ndarray) -> dict[str, Any]:
            if cache["x"] is None or not np.array_equal(cache["x"], x):
                f, gf, g, jg = self._fn(x, pv)
                cache.update(x=np.array(x), f=float(f), gf=np.asarray(gf).ravel(),
                             g=np.asarray(g).ravel(), jg=np.asarray(jg))
            return cache

        eq, lo, hi = self._eq, self._lo, self._hi
        cons = []
        if eq.size:
            cons.append({"type": "eq", "fun": lambda x: ev(x)["g"][eq] - self._lbg[eq],
                         "jac": lambda x: ev(x)["jg"][eq]})
        if lo.size or hi.size:
            def fun(x: np.ndarray) -> np.ndarray:
                g = ev(x)["g"]
                return np.concatenate([g[lo] - self._lbg[lo], self._ubg[hi] - g[hi]])

            def jac(x: np.ndarray) -> np.ndarray:
                j = ev(x)["jg"]
                return np.vstack([j[lo], -j[hi]])

            cons.append({"type": "ineq", "fun": fun, "jac": jac})
        bounds = [(None if not math.isfinite(a) else float(a), None if not math.isfinite(b) else float(b))
                  for a, b in zip(lbx, ubx, strict=False)]
        x_start = np.clip(np.asarray(x0, float), lbx, ubx)
        t0 = time.perf_counter()
        # SLSQP stalls when a few cost gradients (exact-penalty slacks) dwarf the rest: scale
        # the cost so its largest gradient entry at the start is 1.
        scale = 1.0 / max(float(np.max(np.abs(ev(x_start)["gf"]))), 1e-12)
        res = minimize(lambda x: scale * ev(x)["f"], x_start, jac=lambda x: scale * ev(x)["gf"],
                       method="SLSQP",
                       bounds=bounds, constraints=cons, options=dict(self.options))
        x = np.asarray(res.x, float)
        status = str(res.message)
        # exit modes 0 (converged) and 8 (line search stalled) end near a KKT point; others do not
        pol = (self.polish(x, pv, np.asarray(lbx, float), np.asarray(ubx, float))
               if res.status in _POLISHED_MODES else None)
        elapsed = time.perf_counter() - t0
        nx, ng = self.definition.nx, self.definition.ng
        if pol is None:
            return NLPSolution(
                x=x, g=np.array(ev(x)["g"]), lam_x=np.zeros(nx), lam_g=np.zeros(ng), f=float(ev(x)["f"]),
                success=False, status=f"{status} (not verified as a KKT point)", iterations=int(res.nit),
                solve_time=elapsed,
            )
        xp, lam_x, lam_g, newton = pol
        f, _, g, _ = self._fn(xp, pv)
        return NLPSolution(
            x=xp, g=np.asarray(g).ravel(), lam_x=lam_x, lam_g=lam_g, f=float(f), success=True,
            status=f"{status} (KKT verified after {newton} Newton steps)", iterations=int(res.nit) + newton,
            solve_time=elapsed,
        )

    def polish(self, x: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
        """Newton's method on the KKT conditions of the active set at ``x``; None if not verified.

        The active set is read off ``x``: every equality row, the inequality rows
        and box bounds within ``active_tol`` of their limit.  Bound-active
        variables are fixed; on the free ones Newton iterates the system
        ``[H J^T; J 0] [dx; dlam] = -[grad f + J^T lam; g_A - b_A]`` (H the exact
        Hessian of ``f + lam^T g``) from least-squares multipliers.  The result is
        verified: every constraint and bound within ``kkt_tol`` (scaled by 1 + |limit|),
        the stationarity residual within ``kkt_tol`` (scaled by 1 + |grad f|), each
        inequality multiplier and each reduced gradient at a bound of the right sign, and
        no direction of negative curvature on the active constraints beyond
        ``second_order_tol`` (relative to 1 + the largest reduced-Hessian eigenvalue):
        that rejects the saddles of a zero thrust with a free nozzle, and accepts
        the symmetric points (beta = mu = 0) whose curvature is zero to round-off.
        Multipliers are returned in CasADi's convention (``grad f + J^T lam_g + lam_x = 0``).
        """
        nlp = self.definition
        lbg, ubg = self._lbg, self._ubg
        tol_a, tol = self.active_tol, self.kkt_tol
        f, gf, g, jg = (np.asarray(v, float) for v in self._fn(x, p))
        g, gf = g.ravel(), gf.ravel()
        at_lo = np.isfinite(lbx) & (x - lbx <= tol_a * (1.0 + np.abs(lbx)))
        at_hi = np.isfinite(ubx) & (ubx - x <= tol_a * (1.0 + np.abs(ubx))) & ~at_lo
        fixed = at_lo | at_hi
        xb = np.where(at_lo, lbx, np.where(at_hi, ubx, x))
        eq = lbg == ubg
        act_lo = ~eq & np.isfinite(lbg) & (g - lbg <= tol_a * (1.0 + np.abs(lbg)))
        act_hi = ~eq & np.isfinite(ubg) & (ubg - g <= tol_a * (1.0 + np.abs(ubg))) & ~act_lo
        rows = np.flatnonzero(eq | act_lo | act_hi)
        target = np.where(act_hi, ubg, lbg)[rows]
        free = np.flatnonzero(~fixed)
        xk = xb.copy()
        J = jg[np.ix_(rows, free)]
        lam_a = -np.linalg.lstsq(J.T, gf[free], rcond=None)[0] if rows.size else np.zeros(0)
        nf, na = free.size, rows.size
        newton = 0
        for newton in range(self.polish_iter + 1):
            _, gf, g, jg = (np.asarray(v, float) for v in self._fn(xk, p))
            g, gf = g.ravel(), gf.ravel()
            J = jg[np.ix_(rows, free)]
            r_stat = gf[free] + J.T @ lam_a
            r_feas = g[rows] - target
            if max(np.max(np.abs(r_stat), initial=0.0), np.max(np.abs(r_feas), initial=0.0)) <= 1e-13 * (
                    1.0 + np.max(np.abs(gf), initial=0.0)):
                break
            if newton == self.polish_iter:
                break
            lam_full = np.zeros(nlp.ng)
            lam_full[rows] = lam_a
            H = np.asarray(self._hess(xk, p, lam_full), float)[np.ix_(free, free)]
            K = np.block([[H, J.T], [J, np.zeros((na, na))]])
            try:
                step = np.linalg.solve(K, -np.concatenate([r_stat, r_feas]))
            except np.linalg.LinAlgError:
                return None
            if not np.all(np.isfinite(step)):
                return None
            xk[free] += step[:nf]
            lam_a = lam_a + step[nf:]
        # verification
        _, gf, g, jg = (np.asarray(v, float) for v in self._fn(xk, p))
        g, gf = g.ravel(), gf.ravel()
        if not (np.all(np.isfinite(xk)) and np.all(np.isfinite(g))):
            return None
        scale_g = 1.0 + np.max(np.abs(gf), initial=0.0)
        viol = max(_scaled_excess(lbx, xk), _scaled_excess(xk, ubx), _scaled_excess(lbg, g),
                   _scaled_excess(g, ubg))
        if viol > tol:
            return None
        lam_g = np.zeros(nlp.ng)
        lam_g[rows] = lam_a
        red = gf + jg.T @ lam_g  # reduced gradient: = -lam_x
        if np.max(np.abs(red[free]), initial=0.0) > tol * scale_g:
            return None
        sign_tol = tol * scale_g
        # g >= lbg active: lam <= 0; g <= ubg active: lam >= 0; x at lbx: red >= 0; at ubx: red <= 0
        if np.any(lam_g[act_lo] > sign_tol) or np.any(lam_g[act_hi] < -sign_tol):
            return None
        if np.any(red[at_lo] < -sign_tol) or np.any(red[at_hi] > sign_tol):
            return None
        # second order: the Hessian of the Lagrangian is positive semi-definite on the null space
        # of the active constraints (rejects saddles, such as a zero thrust with a free nozzle)
        J = jg[np.ix_(rows, free)]
        H = np.asarray(self._hess(xk, p, lam_g), float)[np.ix_(free, free)]
        if nf:
            _, sv, vt = np.linalg.svd(J) if na else (None, np.zeros(0), np.eye(nf))
            rank = int(np.sum(sv > 1e-10 * max(sv.max(initial=0.0), 1.0)))
            Z = vt[rank:].T
            if Z.shape[1]:
                ev = np.linalg.eigvalsh(Z.T @ H @ Z)
                if ev[0] < -self.second_order_tol * (1.0 + np.max(np.abs(ev))):
                    return None
        lam_x = np.zeros(nlp.nx)
        lam_x[fixed] = -red[fixed]
        return xk, lam_x, lam_g, newton
