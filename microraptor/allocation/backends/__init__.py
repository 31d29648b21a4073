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
from typing import Any

from ...errors import ParameterError
from .nlp import BACKENDS, NLPBackend, NLPDefinition, NLPSolution, bind_buffer, primal_violation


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
