"""The CasADi ``sqpmethod`` + ``qrqp`` solver as generated C, compiled once and loaded as a library.

Same algorithm, options and answers as :mod:`.casadi_sqp` (the interpreted solver), about
five times faster per solve: CasADi emits the whole SQP loop, the QP solver and the
derivative code as C (``Function.generate``), and :mod:`microraptor.codegen` finds or
compiles the library (named by a hash of the C source) and loads it.

The generated solver reports no statistics, so the code is given one: at exit it writes
its iteration count and the primal and dual infeasibilities it tested for convergence into
the first three entries of the (otherwise unused) ``lam_p`` output.  Status follows
sqpmethod's own exit rules: converged (``Solve_Succeeded``), the iteration limit
(``Maximum_Iterations_Exceeded``), else a step below ``min_step_size``
(``Search_Direction_Becomes_Too_Small``); an evaluation or QP failure leaves the marker
unwritten and is reported as ``Solver_Failed``; a non-finite result is never a success
(``Non_Finite_Result``): the generated code, unlike the interpreted solver, does not test for
NaN itself (a NaN makes its infeasibility norms read 0).  When the C source does not have
the expected shape (another CasADi version), no library is made and
:class:`~microraptor.codegen.CodegenUnavailable` is raised.

The QP solver is patched to reuse its factors where an active-set iteration ends on the active
set it factorised last (``_QRQP_PATCHES``): the same numbers, a quarter fewer instructions a
cycle of the allocation.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...codegen import CodegenUnavailable, find_or_compile, generate_c, library_name, load
from .nlp import NLPDefinition, NLPSolution, bind_buffer

__all__ = ["CasadiCodegenBackend", "CodegenUnavailable", "exit_rules", "generate_source", "library_for",
           "patched_solvers"]

# sqpmethod's defaults for the options its exit test reads
_SQP_DEFAULTS = {"max_iter": 50, "tol_pr": 1e-6, "tol_du": 1e-6}


def exit_rules(options: Mapping[str, Any]) -> tuple[int, float, float]:
    """``(max_iter, tol_pr, tol_du)`` of sqpmethod ``options``: what its exit test reads."""
    d = _SQP_DEFAULTS
    return (int(options.get("max_iter", d["max_iter"])), float(options.get("tol_pr", d["tol_pr"])),
            float(options.get("tol_du", d["tol_du"])))


def _marker(np_: int) -> tuple[str, str]:
    """The anchor in the generated C of a solver with ``np_`` parameters, and its replacement that
    stores the exit diagnostics."""
    anchor = f"  if (d_nlp.lam_p) casadi_copy(d_nlp.lam_p, {np_}, d_nlp.lam_p);\n  return 0;\n}}"
    patched = (f"  if (d_nlp.lam_p) casadi_copy(d_nlp.lam_p, {np_}, d_nlp.lam_p);\n"
               "  /* exit diagnostics for the caller: iterations, primal and dual infeasibility */\n"
               "  if (d_nlp.lam_p) {\n"
               "    d_nlp.lam_p[0] = (casadi_real) iter_count;\n"
               "    d_nlp.lam_p[1] = pr_inf;\n"
               "    d_nlp.lam_p[2] = du_inf;\n"
               "  }\n  return 0;\n}")
    return anchor, patched


# qrqp refactorises its KKT matrix at every active-set iteration, also when the active set is
# the one it factorised last (each QP's closing check, where the step kept it): the matrix is
# then the same, and so are its factors.  The patched solver keeps the active set of its last
# factorisation and reuses the factors where it is unchanged (the same numbers, bit for bit; about
# half of the factorisations of a warm-started cycle).  A singular step overwrites the factors.
_QRQP_CACHE_NZ = 256  # the longest active set kept (QPs with more entries refactorise every time)
_QRQP_PATCHES = (
    ("  casadi_int iter;\n};",
     "  casadi_int iter;\n"
     "  /* the active set (lam != 0) of the last factorisation of this QP, and its singularity */\n"
     "  int fact_valid;\n  casadi_int fact_sing, fact_imina;\n  casadi_real fact_mina;\n"
     f"  unsigned char fact_active[{_QRQP_CACHE_NZ}];\n}};"),
    ("  d->tau = 0.;\n  d->sing = 0;\n", "  d->tau = 0.;\n  d->sing = 0;\n  d->fact_valid = 0;\n"),
    ("  casadi_qrqp_kkt(d);\n  casadi_qr(p->sp_kkt, d->nz_kkt, d->w, p->sp_v, d->nz_v, p->sp_r,\n"
     "            d->nz_r, d->beta, p->prinv, p->pc);\n"
     "  d->sing = casadi_qr_singular(&d->mina, &d->imina, d->nz_r, p->sp_r, p->pc, 1e-12);\n}",
     "  if (d->fact_valid) {\n"
     "    casadi_int i, same = 1;\n"
     "    for (i = 0; same && i < p->qp->nz; ++i) same = d->fact_active[i] == (d->lam[i] != 0);\n"
     "    if (same) {\n"
     "      d->sing = d->fact_sing;\n      d->mina = d->fact_mina;\n      d->imina = d->fact_imina;\n"
     "      return;\n    }\n  }\n"
     "  casadi_qrqp_kkt(d);\n  casadi_qr(p->sp_kkt, d->nz_kkt, d->w, p->sp_v, d->nz_v, p->sp_r,\n"
     "            d->nz_r, d->beta, p->prinv, p->pc);\n"
     "  d->sing = casadi_qr_singular(&d->mina, &d->imina, d->nz_r, p->sp_r, p->pc, 1e-12);\n"
     f"  d->fact_valid = p->qp->nz <= {_QRQP_CACHE_NZ};\n"
     "  if (d->fact_valid) {\n"
     "    casadi_int i;\n"
     "    for (i = 0; i < p->qp->nz; ++i) d->fact_active[i] = d->lam[i] != 0;\n"
     "    d->fact_sing = d->sing;\n    d->fact_mina = d->mina;\n    d->fact_imina = d->imina;\n"
     "  }\n}"),
    ("    casadi_trans(d->nz_kkt, p->sp_kkt, d->nz_v, p->sp_kkt, d->iw);\n",
     "    d->fact_valid = 0;\n    casadi_trans(d->nz_kkt, p->sp_kkt, d->nz_v, p->sp_kkt, d->iw);\n"),
)


def _reuse_factorizations(src: str) -> str:
    """``src`` with qrqp reusing the factors of an unchanged active set (see ``_QRQP_PATCHES``);
    :class:`CodegenUnavailable` where qrqp's C has another shape."""
    import casadi as ca

    if "casadi_qrqp_factorize" not in src:
        return src
    for anchor, patched in _QRQP_PATCHES:
        if src.count(anchor) != 1:
            raise CodegenUnavailable(f"the qrqp C that CasADi {getattr(ca, '__version__', '?')} generates does not "
                                     "have the expected factorisation; use the interpreted solver")
        src = src.replace(anchor, patched)
    return src


_CONVEXIFY_FAILS = "if (casadi_convexify_eval(&cvx_config, d->Bk,d->Bk,d->iw,w)) return 1;"
_CONVEXIFY_ENDS = "if (casadi_convexify_eval(&cvx_config, d->Bk,d->Bk,d->iw,w)) break;"


def generate_source(nlp: NLPDefinition, solver_name: str, options: Mapping[str, Any]) -> str:
    """C source of ``nlp``'s sqpmethod solver (``solver_name``), with the exit diagnostics added."""
    import casadi as ca

    solver = ca.nlpsol(solver_name, "sqpmethod", {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g},
                       dict(options))
    return patched_solvers(generate_c(solver), [nlp])


def patched_solvers(src: str, nlps: Sequence[NLPDefinition]) -> str:
    """``src`` (C that holds one sqpmethod of each of ``nlps``) with every one of them leaving its
    exit diagnostics in ``lam_p``, ending its loop where a convexified Hessian cannot be
    decomposed, and its QPs reusing the factors of an unchanged active set;
    :class:`CodegenUnavailable` where the C has another shape."""
    import casadi as ca

    # A Hessian whose eigen-decomposition does not converge (the convexified solver) ends the SQP loop at
    # the iterate it has, which the exit reports as not converged, instead of failing the whole call.
    src = src.replace(_CONVEXIFY_FAILS, _CONVEXIFY_ENDS)
    found = 0
    for np_ in sorted({nlp.np for nlp in nlps}):
        if np_ < 3:
            raise CodegenUnavailable(f"a solver with {np_} parameters cannot carry the diagnostics")
        anchor, patched = _marker(np_)
        found += src.count(anchor)
        src = src.replace(anchor, patched)
    if found != len(nlps) or src.count("casadi_int iter_count=0") != len(nlps):
        names = ", ".join(nlp.name for nlp in nlps)
        raise CodegenUnavailable(
            f"{names}: the C that CasADi {getattr(ca, '__version__', '?')} generates for sqpmethod does not "
            "have the expected exit block; use the interpreted solver")
    return _reuse_factorizations(src)


def library_for(nlp: NLPDefinition, options: Mapping[str, Any], compile_into: Path | None = None
                ) -> tuple[str, Path]:
    """The solver's name and library file (:func:`microraptor.codegen.find_or_compile`)."""
    solver_name = f"{nlp.name}_sqp_c"
    src = generate_source(nlp, solver_name, options)
    return solver_name, find_or_compile(library_name(solver_name, src), lambda: src, compile_into, solver_name)


class CasadiCodegenBackend:
    """sqpmethod + qrqp (exact Hessian) as compiled C: the interpreted back end's algorithm, faster."""

    name = "casadi"
    compiled = True

    def __init__(self, nlp: NLPDefinition, options: Mapping[str, Any]) -> None:
        self.definition = nlp
        opts = dict(options)
        self._max_iter, self._tol_pr, self._tol_du = exit_rules(opts)
        solver_name, self.library = library_for(nlp, opts)
        self._lib = _Loaded(solver_name, self.library, nlp)
        self.solver = self._lib.function

    def solve(self, x0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              lam_x0: np.ndarray | None = None, lam_g0: np.ndarray | None = None) -> NLPSolution:
        lam_x0 = _ZERO if lam_x0 is None else lam_x0
        lam_g0 = _ZERO if lam_g0 is None else lam_g0
        lib = self._lib
        with lib.lock:
            i, o = lib.inputs, lib.outputs
            i["x0"][:] = x0
            i["p"][:] = p
            i["lbx"][:] = lbx
            i["ubx"][:] = ubx
            i["lam_x0"][:] = lam_x0 if lam_x0.size else 0.0
            i["lam_g0"][:] = lam_g0 if lam_g0.size else 0.0
            diag = o["lam_p"]
            diag[:3] = math.nan
            t0 = time.perf_counter()
            try:
                lib.trigger()
                ret = lib.buffer.ret()
            except RuntimeError:
                ret = -1
            elapsed = time.perf_counter() - t0
            it, pr_inf, du_inf = float(diag[0]), float(diag[1]), float(diag[2])
            x, g, lam_x, lam_g = o["x"].copy(), o["g"].copy(), o["lam_x"].copy(), o["lam_g"].copy()
            f = float(o["f"][0])
        # one sum: finite exactly when every entry is (barring overflow, which is no answer either)
        finite = math.isfinite(x.sum() + g.sum() + lam_x.sum() + lam_g.sum() + f)
        if ret != 0 or not math.isfinite(it):
            status, success, iterations = "Solver_Failed", False, -1
        else:
            iterations = int(it)
            # a NaN anywhere makes sqpmethod's infeasibility norms read 0: not a convergence
            success = finite and pr_inf < self._tol_pr and du_inf < self._tol_du
            if success:
                status = "Solve_Succeeded"
            elif not finite:
                status = "Non_Finite_Result"
            elif iterations >= self._max_iter:
                status = "Maximum_Iterations_Exceeded"
            else:
                status = "Search_Direction_Becomes_Too_Small"
        return NLPSolution(x=x, g=g, lam_x=lam_x, lam_g=lam_g, f=f, success=success,
                           status=status, iterations=iterations, solve_time=elapsed)


_ZERO = np.zeros(0)


class _Loaded:
    """The solver library as this back end's own: a private copy, its function and bound buffer.

    The generated code keeps its working memory in static slots of the library; a
    private copy (:func:`microraptor.codegen.load`) gives each back end slots no other
    allocator, instance or earlier run has written.
    """

    def __init__(self, solver_name: str, library: Path, nlp: NLPDefinition) -> None:
        f = load(solver_name, library)
        self.function = f
        self.lock = threading.Lock()
        self.inputs, self.outputs, self.buffer, self.trigger = bind_buffer(f, nlp)
