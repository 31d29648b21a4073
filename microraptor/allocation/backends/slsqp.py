"""scipy SLSQP back end over the same CasADi expressions (the comparison baseline).

Cost, gradient, constraints and constraint Jacobian are one compiled CasADi
function evaluated once per new iterate.  SLSQP returns no multipliers, so the
dual warm start is ignored and ``lam_x`` / ``lam_g`` come back as zeros.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import NLPDefinition, NLPSolution


class SlsqpBackend:
    """Sequential least-squares QP (scipy.optimize, method ``SLSQP``) with box bounds."""

    name = "slsqp"

    def __init__(self, nlp: NLPDefinition, options: Mapping[str, Any]) -> None:
        import casadi as ca

        self.definition = nlp
        self.options = {"maxiter": 200, "ftol": 1e-12, **dict(options)}
        self._fn = ca.Function(f"{nlp.name}_fgj", [nlp.x, nlp.p],
                               [nlp.f, ca.gradient(nlp.f, nlp.x), nlp.g, ca.jacobian(nlp.g, nlp.x)])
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
        elapsed = time.perf_counter() - t0
        nx, ng = self.definition.nx, self.definition.ng
        x = np.asarray(res.x, float)
        return NLPSolution(
            x=x, g=np.array(ev(x)["g"]), lam_x=np.zeros(nx), lam_g=np.zeros(ng), f=float(ev(x)["f"]),
            success=bool(res.success), status=str(res.message), iterations=int(res.nit),
            solve_time=elapsed,
        )
