"""Helpers shared by the two stages: back-end cache, finite checks, tolerances and the acceptance test."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ..codegen import bind
from ..ops import MATH
from .backends import NLPBackend, NLPDefinition, NLPSolution, make_backend, primal_violation
from .config import AllocationConfig

FEAS_TOL = 1e-8  # N, N m, rad: constraint violation of an accepted stalled solve
EXACT_TOL = 1e-7  # N, N m: largest miss of an exact answer (stage 1's Eq. 2, stage 2's wrench)
STALL_STATUSES = ("Search_Direction_Becomes_Too_Small",)
# An answer short of convergence that is still a command where it is feasible: a stall, or the
# iteration limit (the convexified rescue creeps to a corner's optimum in many short steps).
UNCONVERGED_STATUSES = (*STALL_STATUSES, "Maximum_Iterations_Exceeded")

_CACHE: dict[tuple[Any, ...], NLPBackend] = {}


def backend_for(kind: str, nlp: NLPDefinition, cfg: AllocationConfig) -> NLPBackend:
    """One back end per (problem, solver, options), built on first use and then shared."""
    options: Mapping[str, Any] = cfg.casadi_options if kind == "casadi" else cfg.slsqp_options
    key = (id(nlp), nlp.name, kind, tuple(sorted((k, repr(v)) for k, v in options.items())))
    be = _CACHE.get(key)
    if be is None:
        be = make_backend(kind, nlp, options)
        _CACHE[key] = be
    return be


class BufferedFunction:
    """A CasADi Function called through its buffer: inputs and outputs bound once to arrays.

    ``fixed`` maps input indices to values that stay until :meth:`set_input` changes
    them; each call passes the other inputs in order and gets a copy of output 0.
    """

    def __init__(self, f: Any, fixed: Mapping[int, np.ndarray | float] | None = None) -> None:
        self._in, self._out, self._buf, self._trigger = bind(f)
        self._free = [i for i in range(f.n_in()) if i not in (fixed or {})]
        for i, v in (fixed or {}).items():
            self.set_input(i, v)

    def set_input(self, i: int, value: np.ndarray | float) -> None:
        self._in[i][:] = value

    def __call__(self, *args: Any) -> np.ndarray:
        for i, a in zip(self._free, args, strict=True):
            self._in[i][:] = a
        self._trigger()
        return self._out[0].copy()


def predicted_start(x: Sequence[Any], x_prev: Sequence[Any], has_prev: Any, ops: Any = MATH) -> list[Any]:
    """A warm start: the last solution ``x`` moved on by its last change, ``2 x - x_prev`` (``x``
    where ``has_prev`` is false: no solution of the cycle before it to take the change from).

    The problems move smoothly from one control cycle to the next, so the last change predicts this
    one to second order; from there the SQP's first step lands within its tolerance, and most solves
    converge in one iteration instead of two (the same optimum, to that tolerance).  Each stage puts
    the start into this cycle's box as it does any start.
    """
    return [ops.if_else(has_prev, 2.0 * a - b, a) for a, b in zip(x, x_prev, strict=True)]


def all_finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def finite_array(a: np.ndarray) -> bool:
    """All entries finite (a sum is finite exactly when every term is, barring overflow)."""
    return math.isfinite(float(np.sum(a)))


def acceptable(nlp: NLPDefinition, sol: NLPSolution, lbx: np.ndarray, ubx: np.ndarray, allow_stall: bool = True
               ) -> bool:
    """A usable answer: converged, or (``allow_stall``) stalled or at the iteration limit at a point
    feasible to FEAS_TOL.

    Both stages solve elastic problems, so every stall point satisfies the bounds and the
    constraints with their slacks; the status is reported as is.
    """
    if not finite_array(sol.x):
        return False
    if sol.success:
        return True
    return allow_stall and sol.status in UNCONVERGED_STATUSES and primal_violation(nlp, sol, lbx, ubx) <= FEAS_TOL
