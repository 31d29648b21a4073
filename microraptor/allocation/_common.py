"""Helpers shared by the two stages: back-end cache and finite checks."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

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


def all_finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def finite_array(a: np.ndarray) -> bool:
    """All entries finite (a sum is finite exactly when every term is, barring overflow)."""
    return math.isfinite(float(np.sum(a)))
