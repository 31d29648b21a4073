"""The problem an allocation stage hands a back end, and what a back end gives back.

:class:`NLPDefinition` (CasADi symbols), :class:`NLPSolution`, the :class:`NLPBackend`
protocol, and the helpers every back end shares; the package builds the back ends (:func:`make_backend`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class NLPDefinition:
    """A parametric NLP ``min f(x, p) s.t. lbg <= g(x, p) <= ubg, lbx <= x <= ubx``.

    ``x``, ``p``, ``f``, ``g`` are CasADi SX expressions; ``lbg`` / ``ubg`` are
    constant (use +-inf for one-sided rows); box bounds are given per solve.
    """

    name: str
    x: Any
    p: Any
    f: Any
    g: Any
    lbg: tuple[float, ...]
    ubg: tuple[float, ...]

    @property
    def nx(self) -> int:
        return int(self.x.numel())

    @property
    def np(self) -> int:
        return int(self.p.numel())

    @property
    def ng(self) -> int:
        return int(self.g.numel())


@dataclass(frozen=True)
class NLPSolution:
    """Result of one solve: primal/dual solution, constraint values and diagnostics (time in s)."""

    x: np.ndarray
    g: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    f: float
    success: bool
    status: str
    iterations: int
    solve_time: float


class NLPBackend(Protocol):
    """One signature for every solver back end."""

    name: str
    definition: NLPDefinition

    def solve(self, x0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              lam_x0: np.ndarray | None = None, lam_g0: np.ndarray | None = None) -> NLPSolution:
        ...


BACKENDS = ("casadi", "slsqp")


def bind_buffer(f: Any, nlp: NLPDefinition) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], Any, Any]:
    """Arrays bound once to every input and output of the nlpsol-shaped Function ``f``.

    Returns ``(inputs, outputs, buffer, trigger)`` keyed by CasADi's names (``x0``, ``p``,
    ``lbx`` ... ``x``, ``f``, ``g``, ``lam_x`` ...), with ``lbg``/``ubg`` set from ``nlp``:
    a call is then the copies into ``inputs``, ``trigger()`` and reading ``outputs``.
    """
    from ...codegen import bind

    ins, outs, buf, trigger = bind(f)
    inputs, outputs = dict(zip(f.name_in(), ins, strict=True)), dict(zip(f.name_out(), outs, strict=True))
    inputs["lbg"][:] = nlp.lbg
    inputs["ubg"][:] = nlp.ubg
    return inputs, outputs, buf, trigger


def primal_violation(nlp: NLPDefinition, sol: NLPSolution, lbx: np.ndarray, ubx: np.ndarray) -> float:
    """Largest violation of the constraints and box bounds at ``sol.x`` (inf if not finite)."""
    if not (np.all(np.isfinite(sol.x)) and np.all(np.isfinite(sol.g))):
        return float("inf")
    lbg, ubg = np.asarray(nlp.lbg), np.asarray(nlp.ubg)
    v = [np.max(np.maximum(lbg - sol.g, 0.0), initial=0.0), np.max(np.maximum(sol.g - ubg, 0.0), initial=0.0),
         np.max(np.maximum(lbx - sol.x, 0.0), initial=0.0), np.max(np.maximum(sol.x - ubx, 0.0), initial=0.0)]
    return float(max(v))
