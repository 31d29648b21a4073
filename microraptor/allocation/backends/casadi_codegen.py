"""The CasADi ``sqpmethod`` + ``qrqp`` solver as generated C, compiled once and loaded as a library.

Same algorithm, options and answers as :mod:`.casadi_sqp` (the interpreted solver), about
five times faster per solve: CasADi emits the whole SQP loop, the QP solver and the
derivative code as C (``Function.generate``), a C compiler turns it into a shared library,
and ``casadi.external`` loads it.  The library is found, in order, in

1. the directories of ``MICRORAPTOR_SOLVER_PATH`` (``os.pathsep``-separated, read-only),
2. ``_compiled/`` next to the :mod:`microraptor.allocation` package (the FMU build puts its
   libraries there, so an FMU needs no compiler where it runs),
3. the user cache ``MICRORAPTOR_CACHE_DIR`` (default ``$XDG_CACHE_HOME/microraptor`` or
   ``~/.cache/microraptor``), where it is compiled on first use (``$CC`` or ``cc``, ``-O2``).

A library is named by a hash of its C source and compile flags, so a different CasADi
version, problem or option set never loads a stale one.

The generated solver reports no statistics, so the code is given one: at exit it writes
its iteration count and the primal and dual infeasibilities it tested for convergence into
the first three entries of the (otherwise unused) ``lam_p`` output.  Status follows
sqpmethod's own exit rules: converged (``Solve_Succeeded``), the iteration limit
(``Maximum_Iterations_Exceeded``), else a step below ``min_step_size``
(``Search_Direction_Becomes_Too_Small``); an evaluation or QP failure leaves the marker
unwritten and is reported as ``Solver_Failed``; a non-finite result is never a success
(``Non_Finite_Result``): the generated code, unlike the interpreted solver, does not test for
NaN itself (a NaN makes its infeasibility norms read 0).  When the C source does not have the
expected shape (another CasADi version), no library is made and
:func:`compiled_solver` raises :class:`CodegenUnavailable`.
"""

from __future__ import annotations

import hashlib
import math
import os
import shlex
import subprocess
import tempfile
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from . import NLPDefinition, NLPSolution

# sqpmethod's defaults for the options its exit test reads
_SQP_DEFAULTS = {"max_iter": 50, "tol_pr": 1e-6, "tol_du": 1e-6}
CFLAGS = ("-O2", "-fPIC", "-shared", "-DCASADI_MAX_NUM_THREADS=4")


class CodegenUnavailable(RuntimeError):
    """The compiled solver cannot be made or loaded here (the reason is the message)."""


def cache_dir() -> Path:
    """Directory where libraries compiled on first use are kept."""
    env = os.environ.get("MICRORAPTOR_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "microraptor"


def bundled_dir() -> Path:
    """``_compiled/`` beside the allocation package (filled by the FMU build)."""
    return Path(__file__).resolve().parent.parent / "_compiled"


def search_dirs() -> list[Path]:
    extra = [Path(p) for p in os.environ.get("MICRORAPTOR_SOLVER_PATH", "").split(os.pathsep) if p]
    return [*extra, bundled_dir(), cache_dir()]


def _compiler() -> list[str]:
    return shlex.split(os.environ.get("CC", "cc"))


def _marker(nlp: NLPDefinition) -> tuple[str, str]:
    """The anchor in the generated C and its replacement that stores the exit diagnostics."""
    anchor = f"  if (d_nlp.lam_p) casadi_copy(d_nlp.lam_p, {nlp.np}, d_nlp.lam_p);\n  return 0;\n}}"
    patched = (f"  if (d_nlp.lam_p) casadi_copy(d_nlp.lam_p, {nlp.np}, d_nlp.lam_p);\n"
               "  /* exit diagnostics for the caller: iterations, primal and dual infeasibility */\n"
               "  if (d_nlp.lam_p) {\n"
               "    d_nlp.lam_p[0] = (casadi_real) iter_count;\n"
               "    d_nlp.lam_p[1] = pr_inf;\n"
               "    d_nlp.lam_p[2] = du_inf;\n"
               "  }\n  return 0;\n}")
    return anchor, patched


def generate_source(nlp: NLPDefinition, solver_name: str, options: Mapping[str, Any]) -> str:
    """C source of ``nlp``'s sqpmethod solver (``solver_name``), with the exit diagnostics added."""
    import casadi as ca

    if nlp.np < 3:
        raise CodegenUnavailable(f"{nlp.name}: needs at least 3 parameters to carry the diagnostics")
    solver = ca.nlpsol(solver_name, "sqpmethod", {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g},
                       dict(options))
    with tempfile.TemporaryDirectory() as tmp:
        # generate() writes into the working directory
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            solver.generate(f"{solver_name}.c", {"with_header": False})
            src = Path(tmp, f"{solver_name}.c").read_text()
        finally:
            os.chdir(cwd)
    anchor, patched = _marker(nlp)
    if src.count(anchor) != 1 or "casadi_int iter_count=0" not in src:
        raise CodegenUnavailable(
            f"{nlp.name}: the C that CasADi {ca.__version__} generates for sqpmethod does not have the "
            "expected exit block; use the interpreted solver")
    return src.replace(anchor, patched)


def _library_name(solver_name: str, src: str) -> str:
    h = hashlib.sha256()
    h.update(src.encode())
    h.update(" ".join(CFLAGS).encode())
    return f"{solver_name}_{h.hexdigest()[:16]}.so"


def _compile(src: str, target: Path) -> None:
    """Compile ``src`` into ``target`` (written under a temporary name, then moved: never half-written)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        c = Path(tmp, target.stem + ".c")
        c.write_text(src)
        so = Path(tmp, target.name)
        cmd = [*_compiler(), *CFLAGS, str(c), "-o", str(so), "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CodegenUnavailable(f"C compiler '{cmd[0]}' did not run: {exc}") from exc
        if proc.returncode != 0:
            raise CodegenUnavailable(f"compiling {target.name} failed ({' '.join(cmd[:1])}):\n"
                                     + proc.stderr[-2000:])
        os.replace(so, target)


def library_for(nlp: NLPDefinition, options: Mapping[str, Any], compile_into: Path | None = None
                ) -> tuple[str, Path]:
    """The solver's name and library file, found in :func:`search_dirs` or compiled into the cache.

    With ``compile_into`` the library is compiled there (unless already present), whatever
    the other directories hold: the FMU build uses it to bundle the libraries.
    """
    solver_name = f"{nlp.name}_sqp_c"
    src = generate_source(nlp, solver_name, options)
    lib = _library_name(solver_name, src)
    if compile_into is not None:
        path = compile_into / lib
        if not path.exists():
            _compile(src, path)
        return solver_name, path
    for d in search_dirs():
        if (d / lib).exists():
            return solver_name, d / lib
    path = cache_dir() / lib
    _compile(src, path)
    return solver_name, path


class CasadiCodegenBackend:
    """sqpmethod + qrqp (exact Hessian) as compiled C: the interpreted back end's algorithm, faster."""

    name = "casadi"
    compiled = True

    def __init__(self, nlp: NLPDefinition, options: Mapping[str, Any]) -> None:
        self.definition = nlp
        opts = dict(options)
        self._max_iter = int(opts.get("max_iter", _SQP_DEFAULTS["max_iter"]))
        self._tol_pr = float(opts.get("tol_pr", _SQP_DEFAULTS["tol_pr"]))
        self._tol_du = float(opts.get("tol_du", _SQP_DEFAULTS["tol_du"]))
        solver_name, self.library = library_for(nlp, opts)
        self._lib = _Loaded.get(solver_name, self.library, nlp)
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
            sol = [o["x"].copy(), o["g"].copy(), o["lam_x"].copy(), o["lam_g"].copy(), float(o["f"][0])]
        # one sum: finite exactly when every entry is (barring overflow, which is no answer either)
        finite = math.isfinite(sol[0].sum() + sol[1].sum() + sol[2].sum() + sol[3].sum() + sol[4])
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
        return NLPSolution(x=sol[0], g=sol[1], lam_x=sol[2], lam_g=sol[3], f=sol[4], success=success,
                           status=status, iterations=iterations, solve_time=elapsed)


_ZERO = np.zeros(0)


class _Loaded:
    """One loaded library per process, shared by every back end that uses it.

    The generated code keeps its working memory in static slots, one per live
    caller; sharing one function and buffer (with a lock around each solve) keeps
    a process at one slot whatever the number of allocators.
    """

    _all: dict[Path, _Loaded] = {}
    _guard = threading.Lock()

    def __init__(self, solver_name: str, library: Path, nlp: NLPDefinition) -> None:
        import casadi as ca

        try:
            f = ca.external(solver_name, str(library))
        except RuntimeError as exc:
            raise CodegenUnavailable(f"cannot load {library}: {exc}") from exc
        self.function = f
        self.lock = threading.Lock()
        self.inputs = {n: np.zeros(f.size1_in(i)) for i, n in enumerate(f.name_in())}
        self.outputs = {n: np.zeros(f.size1_out(i)) for i, n in enumerate(f.name_out())}
        self.buffer, self.trigger = f.buffer()
        for i, n in enumerate(f.name_in()):
            self.buffer.set_arg(i, memoryview(self.inputs[n]))
        for i, n in enumerate(f.name_out()):
            self.buffer.set_res(i, memoryview(self.outputs[n]))
        self.inputs["lbg"][:] = nlp.lbg
        self.inputs["ubg"][:] = nlp.ubg

    @classmethod
    def get(cls, solver_name: str, library: Path, nlp: NLPDefinition) -> _Loaded:
        with cls._guard:
            lib = cls._all.get(library)
            if lib is None:
                lib = cls._all[library] = cls(solver_name, library, nlp)
            return lib


def compile_all(out: Path, options: Mapping[str, Any] | None = None) -> list[Path]:
    """Compile the allocation stages' solvers (default aero model and options) into ``out``."""
    from ...plant import default_aero
    from .._problems import stage1_nlp, stage2_nlp_fan_off, stage2_nlp_fan_on
    from ..config import default_config
    from .casadi_sqp import solver_options

    opts = solver_options(default_config().casadi_options if options is None else options)
    return [library_for(nlp, opts, compile_into=out)[1]
            for nlp in (stage1_nlp(default_aero), stage2_nlp_fan_on(), stage2_nlp_fan_off())]


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="Compile the allocation solvers (generated C) into a directory.")
    ap.add_argument("--out", type=Path, default=cache_dir(), help="target directory (default: the user cache)")
    args = ap.parse_args(argv)
    try:
        for p in compile_all(args.out):
            print(p)
    except CodegenUnavailable as exc:
        print(f"error: {exc}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
