"""Building blocks of the allocation cycle's graphs (:mod:`.cycle`): packed layouts, branches that
run only where they are taken, and solves that report their exit as the compiled solver does.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..aero import default_aero
from ._common import FEAS_TOL
from ._problems import stage1_nlp, stage2_nlp_fan_off, stage2_nlp_fan_on
from .ahp import ordered_sum
from .backends.nlp import NLPDefinition
from .config import AllocationConfig

INF = math.inf


@dataclass(frozen=True)
class Layout:
    """Named slices of a packed vector."""

    names: tuple[tuple[str, int], ...]
    slices: dict[str, slice] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        out, k = {}, 0
        for n, size in self.names:
            out[n] = slice(k, k + size)
            k += size
        object.__setattr__(self, "slices", out)

    def offset(self, name: str) -> int:
        return self.slices[name].start  # type: ignore[no-any-return]

    def size(self, name: str) -> int:
        return dict(self.names)[name]

    @property
    def length(self) -> int:
        return sum(size for _, size in self.names)

    def unpack(self, v: Any) -> dict[str, list[Any]]:
        """The named parts of ``v``: an array's as floats, a symbol's as its elements."""
        if hasattr(v, "tolist"):
            floats = v.tolist()  # one conversion, then list slices (not one array slice a part)
            return {n: floats[sl] for n, sl in self.slices.items()}
        return {n: [v[i] for i in range(sl.start, sl.stop)] for n, sl in self.slices.items()}

    def pack(self, values: dict[str, Sequence[Any]]) -> list[Any]:
        out: list[Any] = []
        for n, size in self.names:
            part = list(values[n])
            assert len(part) == size, (n, len(part), size)
            out += part
        return out


def casadi_module() -> Any:
    import casadi as ca

    return ca


def when(name: str, cond: Any, body: Callable[..., list[Any]], args: Sequence[Any], keep: Any) -> Any:
    """``body(*args)`` where ``cond`` holds, else ``keep``; only the branch taken runs.

    Both branches are Functions of the given arguments (a CasADi short-circuit ``if_else`` of
    expressions would re-evaluate everything they depend on, solves included, inside the branch),
    so ``body`` may use its arguments and constants only.
    """
    ca = casadi_module()
    args = [ca.vertcat(*a) if isinstance(a, list) else a for a in args]
    keep = ca.vertcat(*keep) if isinstance(keep, list) else keep
    a = [ca.MX.sym(f"{name}_a{k}", int(v.numel())) for k, v in enumerate(args)]
    kv = ca.MX.sym(f"{name}_keep", int(keep.numel()))
    run = ca.Function(f"{name}_run", [*a, kv], [ca.vertcat(*body(*a))])
    hold = ca.Function(f"{name}_hold", [*a, kv], [kv])
    return ca.Function.if_else(name, run, hold)(cond, *args, keep)


def largest(values: Sequence[Any], ops: Any) -> Any:
    top = values[0]
    for v in values[1:]:
        top = ops.fmax(top, v)
    return top


class GraphSolve:
    """One nlpsol of an NLP inside the graph, its exit read from the patched ``lam_p``."""

    def __init__(self, nlp: NLPDefinition, options: dict[str, Any], max_iter: int, tol_pr: float, tol_du: float,
                 tag: str = "") -> None:
        ca = casadi_module()
        self.nlp = nlp
        self.fn = ca.nlpsol(f"{nlp.name}{tag}_sqp_c", "sqpmethod", {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g},
                            options)
        self.max_iter, self.tol_pr, self.tol_du = max_iter, tol_pr, tol_du
        self.nx, self.ng = nlp.nx, nlp.ng

    @property
    def pack_size(self) -> int:
        return 2 * self.nx + 2 * self.ng + 4  # x, lam_x, lam_g, g, f, iterations, pr_inf, du_inf

    def __call__(self, x0: Any, p: Any, lbx: Any, ubx: Any, lam_x0: Any = 0.0, lam_g0: Any = 0.0) -> list[Any]:
        ca = casadi_module()
        r = self.fn(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=ca.DM(self.nlp.lbg), ubg=ca.DM(self.nlp.ubg),
                    lam_x0=lam_x0, lam_g0=lam_g0)
        lp = r["lam_p"]
        return [*ca.vertsplit(r["x"]), *ca.vertsplit(r["lam_x"]), *ca.vertsplit(r["lam_g"]), *ca.vertsplit(r["g"]),
                r["f"], lp[0], lp[1], lp[2]]

    def parts(self, pack: Sequence[Any]) -> dict[str, Any]:
        nx, ng = self.nx, self.ng
        return {"x": list(pack[:nx]), "lam_x": list(pack[nx:2 * nx]), "lam_g": list(pack[2 * nx:2 * nx + ng]),
                "g": list(pack[2 * nx + ng:2 * nx + 2 * ng]), "f": pack[2 * nx + 2 * ng],
                "iterations": pack[2 * nx + 2 * ng + 1], "pr_inf": pack[2 * nx + 2 * ng + 2],
                "du_inf": pack[2 * nx + 2 * ng + 3]}

    def exit(self, pack: Sequence[Any], lbx: Sequence[Any], ubx: Sequence[Any], ops: Any) -> dict[str, Any]:
        """``finite``, ``success``, ``stall``, ``status`` and ``acceptable`` (converged, or stalled or at the
        iteration limit at a point feasible to FEAS_TOL: :func:`~._common.acceptable`)."""
        s = self.parts(pack)
        finite = ops.fabs(ordered_sum([*s["x"], *s["g"], *s["lam_x"], *s["lam_g"], s["f"]])) < INF
        success = ops.and_(finite, ops.and_(s["pr_inf"] < self.tol_pr, s["du_inf"] < self.tol_du))
        maxed = s["iterations"] >= self.max_iter
        stall = ops.and_(ops.and_(finite, ops.not_(success)), ops.not_(maxed))
        status = ops.if_else(success, 0.0, ops.if_else(ops.not_(finite), 3.0, ops.if_else(maxed, 2.0, 1.0)))
        viol = 0.0
        for g, lo, hi in zip(s["g"], self.nlp.lbg, self.nlp.ubg, strict=True):
            viol = ops.fmax(viol, ops.fmax(lo - g, g - hi))
        for x, lo, hi in zip(s["x"], lbx, ubx, strict=True):
            viol = ops.fmax(viol, ops.fmax(lo - x, x - hi))
        acceptable = ops.and_(finite, ops.or_(success, viol <= FEAS_TOL))  # converged, or a feasible command
        return {"finite": finite, "success": success, "stall": stall, "status": status,
                "acceptable": acceptable, **s}


def graph_solvers(cfg: AllocationConfig) -> dict[str, GraphSolve | None]:
    """The cycle's solves: ``stage1``, ``on`` and ``off`` (stage 2 fan on and off), and their
    ``on_rescue`` and ``off_rescue`` (the :data:`~.stage2.CONVEXIFIED` rescue, where configured)."""
    from .backends.casadi_codegen import exit_rules
    from .backends.casadi_sqp import solver_options
    from .stage2 import CONVEXIFIED, convexified

    def solve(nlp: NLPDefinition, c: AllocationConfig, tag: str = "") -> GraphSolve:
        opts = solver_options(c.casadi_options)
        return GraphSolve(nlp, opts, *exit_rules(opts), tag)

    rescue = cfg.stage2.rescue_backend == CONVEXIFIED
    return {"stage1": solve(stage1_nlp(default_aero), cfg), "on": solve(stage2_nlp_fan_on(), cfg),
            "off": solve(stage2_nlp_fan_off(), cfg),
            "on_rescue": solve(stage2_nlp_fan_on(), convexified(cfg), "_convexified") if rescue else None,
            "off_rescue": solve(stage2_nlp_fan_off(), convexified(cfg), "_convexified") if rescue else None}


def clip(x: Sequence[Any], lo: Sequence[Any], hi: Sequence[Any], ops: Any) -> list[Any]:
    return [ops.fmin(ops.fmax(v, a), b) for v, a, b in zip(x, lo, hi, strict=True)]


def select(c: Any, a: Sequence[Any], b: Sequence[Any], ops: Any) -> list[Any]:
    return [ops.if_else(c, x, y) for x, y in zip(a, b, strict=True)]



__all__ = ["Layout", "casadi_module", "when", "largest", "GraphSolve", "graph_solvers", "clip", "select"]
