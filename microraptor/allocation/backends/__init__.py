"""NLP solver back ends behind one signature.

An allocation stage describes its problem once as an :class:`NLPDefinition`
(CasADi symbols: decision variables ``x``, parameters ``p``, cost ``f``,
constraints ``lbg <= g(x, p) <= ubg``).  A back end is built from it once and
then solves many instances with :meth:`NLPBackend.solve` (new ``p``, box bounds
and warm start each time), returning an :class:`NLPSolution`.

Back ends: ``"casadi"`` (sqpmethod + qrqp, exact Hessian, the default) and
``"slsqp"`` (scipy's SLSQP over the same compiled expressions, for comparison).
The CasADi solver runs as generated, compiled C (:mod:`.casadi_codegen`) when the
option ``codegen`` is ``"auto"`` (default: interpreted, with a warning, where no
library can be found or compiled), ``"always"`` (an error instead) or ``"never"``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ...errors import ParameterError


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


def make_backend(kind: str, nlp: NLPDefinition, options: Mapping[str, Any]) -> NLPBackend:
    """Build the back end ``kind`` (one of :data:`BACKENDS`) for ``nlp``."""
    if kind == "casadi":
        from ...codegen import MODES, CodegenUnavailable, compiled_or_none
        from .casadi_codegen import CasadiCodegenBackend
        from .casadi_sqp import CasadiSQPBackend, solver_options

        mode = str(options.get("codegen", "auto"))
        if mode not in MODES:
            raise ParameterError(f"solver.casadi.codegen = '{mode}': expected one of {MODES}")
        try:
            compiled = compiled_or_none(mode, f"{nlp.name} solver",
                                        lambda: CasadiCodegenBackend(nlp, solver_options(options)))
        except CodegenUnavailable as exc:  # mode "always"
            raise ParameterError(f"{nlp.name}: compiled solver unavailable: {exc}") from exc
        return compiled if compiled is not None else CasadiSQPBackend(nlp, options)
    if kind == "slsqp":
        from .slsqp import SlsqpBackend

        return SlsqpBackend(nlp, options)
    raise ParameterError(f"unknown allocation solver back end '{kind}' (have {BACKENDS})")


__all__ = ["NLPDefinition", "NLPSolution", "NLPBackend", "BACKENDS", "bind_buffer", "make_backend",
           "primal_violation"]
