"""CasADi ``sqpmethod`` + ``qrqp`` back end (exact Hessian), called through its buffer interface.

Every input (``x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0``) and output is bound
once to a NumPy array, so one solve costs the solver itself plus a few array
copies, not the dozen DM conversions of a keyword call.  Warm starts pass the
previous primal and dual solution.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from ...sqpmethod import sqpmethod_options
from .nlp import NLPDefinition, NLPSolution, bind_buffer

# options of this project's, not CasADi's
PROJECT_OPTIONS = ("codegen",)


def solver_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """The sqpmethod options: qrqp, exact Hessian, quiet, then ``options`` (project keys removed)."""
    return sqpmethod_options({k: v for k, v in options.items() if k not in PROJECT_OPTIONS})


class CasadiSQPBackend:
    """SQP (Eq. 5-6) with CasADi's sqpmethod, qrqp QP solver, exact Hessian of the Lagrangian."""

    name = "casadi"
    compiled = False

    def __init__(self, nlp: NLPDefinition, options: Mapping[str, Any]) -> None:
        import casadi as ca

        self.definition = nlp
        self.solver = ca.nlpsol(f"{nlp.name}_sqp", "sqpmethod",
                                {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g}, solver_options(options))
        self._in, self._out, self._buf, self._trigger = bind_buffer(self.solver, nlp)

    def solve(self, x0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              lam_x0: np.ndarray | None = None, lam_g0: np.ndarray | None = None) -> NLPSolution:
        i = self._in
        i["x0"][:] = x0
        i["p"][:] = p
        i["lbx"][:] = lbx
        i["ubx"][:] = ubx
        i["lam_x0"][:] = 0.0 if lam_x0 is None else lam_x0
        i["lam_g0"][:] = 0.0 if lam_g0 is None else lam_g0
        t0 = time.perf_counter()
        self._trigger()
        elapsed = time.perf_counter() - t0
        st = self._buf.stats()
        o = self._out
        return NLPSolution(
            x=o["x"].copy(), g=o["g"].copy(), lam_x=o["lam_x"].copy(), lam_g=o["lam_g"].copy(),
            f=float(o["f"][0]),
            success=bool(st.get("success", False)), status=str(st.get("return_status", "unknown")),
            iterations=int(st.get("iter_count", -1)), solve_time=elapsed,
        )
