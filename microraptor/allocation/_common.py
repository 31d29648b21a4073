"""Helpers shared by the two stages: back-end cache and finite checks."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from ..codegen import bind
from .backends import NLPBackend, NLPDefinition, make_backend
from .config import AllocationConfig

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


def all_finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def finite_array(a: np.ndarray) -> bool:
    """All entries finite (a sum is finite exactly when every term is, barring overflow)."""
    return math.isfinite(float(np.sum(a)))
