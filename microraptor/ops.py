"""Scalar math back ends, so one model expression serves floats and CasADi.

Model functions in the core take an ``ops`` argument and use only the names
defined here.  :data:`MATH` evaluates on Python floats (the reference
implementation); :func:`casadi_ops` builds CasADi SX/MX expressions from the
same code, which are compiled once into fast functions.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any


def _clip(x: Any, lo: Any, hi: Any) -> Any:
    return min(max(x, lo), hi)


def _if_else(cond: Any, a: Any, b: Any) -> Any:
    return a if cond else b


def _hypot(x: Any, y: Any) -> Any:
    # not math.hypot: CPython computes it its own way, C's hypot (the compiled graphs') another, and
    # the two differ in the last bit now and then; this formula rounds alike on floats and symbols
    return math.sqrt(x * x + y * y)


MATH = SimpleNamespace(
    sin=math.sin, cos=math.cos, tan=math.tan, sqrt=math.sqrt, atan2=math.atan2, hypot=_hypot,
    asin=math.asin, exp=math.exp, expm1=math.expm1, log=math.log, fmod=math.fmod, fabs=abs, fmin=min, fmax=max,
    clip=_clip, floor=lambda x: float(math.floor(x)), if_else=_if_else,
    and_=lambda a, b: bool(a) and bool(b), or_=lambda a, b: bool(a) or bool(b), not_=lambda a: not a,
    name="math",
)
"""Floats.  ``if_else(cond, a, b)`` is ``a`` where ``cond`` holds, else ``b`` (both evaluated
on symbols, so a branch must stay finite, or be selected away, where it is not taken);
``and_``, ``or_``, ``not_`` combine conditions (bools here, 0/1 expressions on symbols)."""


def casadi_ops() -> SimpleNamespace:
    """The same names over CasADi symbolic scalars (imported lazily)."""
    import casadi as ca

    def clip(x: Any, lo: Any, hi: Any) -> Any:
        return ca.fmin(ca.fmax(x, lo), hi)

    def hypot(x: Any, y: Any) -> Any:  # as the floats' (see _hypot)
        return ca.sqrt(x * x + y * y)

    return SimpleNamespace(
        sin=ca.sin, cos=ca.cos, tan=ca.tan, sqrt=ca.sqrt, atan2=ca.atan2, hypot=hypot, asin=ca.asin,
        exp=ca.exp, expm1=ca.expm1, log=ca.log, fmod=ca.fmod, fabs=ca.fabs, fmin=ca.fmin, fmax=ca.fmax, clip=clip,
        floor=ca.floor, if_else=ca.if_else, and_=ca.logic_and, or_=ca.logic_or, not_=ca.logic_not, name="casadi",
    )


def checks_function(name: str, checks: Any, symbols: Any) -> Any:
    """The symbolic ``checks`` (``(violated, message, about)``, :data:`~.data_tables.Check`) as one
    CasADi function of the ``symbols`` they were built on: 1 where a check is violated, else 0."""
    import casadi as ca

    violated = [ca.if_else(c, 1.0, 0.0) for c, _, _ in checks]
    return ca.Function(name, [ca.vertcat(*symbols)], [ca.vertcat(*violated)], ["data"], ["violated"])
