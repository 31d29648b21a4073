"""Self-correcting analytic hierarchy process (SC-AHP, paper Section 4.2, Eq. 8-13).

The paper's scale is inverted against Saaty's: a larger judgement ``a_ij`` means
a larger *penalty weight* on element i relative to j.  Priorities are the
normalised geometric means of the rows (Eq. 10, 12); the group priorities carry
the unit correction factors of Eq. 11; the weights are group priority times
subordinate priority (Eq. 13).

Self-correction (docs/readings.md): when a variable leaves its range, its judgements
within its group and its group's judgements are multiplied by ``factor`` (at most
``cap`` times the nominal), the matrices are rebuilt consistent from the
priority vector (Eq. 8), and the correction relaxes back with time constant
``tau`` while nothing is out of range.  The correction is kept as log
multipliers of the priorities, which is the same thing for a consistent matrix
and keeps every rebuilt matrix exactly consistent.

The expert system blends the task matrices by a weighted geometric mean, which
maps consistent matrices to a consistent matrix.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from .config import TASKS, ExpertRules, SelfCorrection, Strategy, VariableRange

# Log-multipliers below this are dropped: the correction has relaxed back to the nominal.
RELAX_FLOOR = 1e-9
# Saaty's random consistency index by matrix order.
RANDOM_INDEX = {1: 0.0, 2: 0.0, 3: 0.58, 4: 0.90, 5: 1.12, 6: 1.24, 7: 1.32, 8: 1.41, 9: 1.45}


# a judgement matrix: nested sequences or a 2-D array
Matrix = Sequence[Sequence[float]] | np.ndarray


def _as_matrix(m: Matrix) -> np.ndarray:
    a = np.asarray(m, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ParameterError("a judgement matrix must be square with positive finite entries")
    return a


def row_geometric_means(m: Matrix) -> np.ndarray:
    """Eq. 10 / 12: ``a_i = (prod_j a_ij)^(1/n)``."""
    a = _as_matrix(m)
    return np.exp(np.log(a).mean(axis=1))


def priority_vector(m: Matrix) -> np.ndarray:
    """Eq. 12: normalised row geometric means (sums to 1)."""
    g = row_geometric_means(m)
    return g / g.sum()


def consistency_ratio(m: Matrix) -> float:
    """Saaty's CR = CI / RI with CI = (lambda_max - n) / (n - 1); 0 for a consistent matrix."""
    a = _as_matrix(m)
    n = a.shape[0]
    if n <= 2:
        return 0.0
    lam = float(np.max(np.real(np.linalg.eigvals(a))))
    return max(0.0, (lam - n) / (n - 1)) / RANDOM_INDEX[n]


def consistent_matrix(priorities: Sequence[float]) -> np.ndarray:
    """Eq. 8: the consistent matrix ``a_ij = w_i / w_j`` of a priority vector."""
    w = np.asarray(priorities, dtype=float)
    if np.any(w <= 0) or not np.all(np.isfinite(w)):
        raise ParameterError("priorities must be positive and finite")
    return w[:, None] / w[None, :]


def group_priorities(m: Matrix, correction: Sequence[float]) -> np.ndarray:
    """Eq. 11: ``A_i = c_i a_i / sum_j a_j`` with the unit correction factors ``c``."""
    g = row_geometric_means(m)
    c = np.asarray(correction, dtype=float)
    if c.shape != g.shape:
        raise ParameterError("one correction factor per group is needed")
    return c * g / g.sum()


def hierarchy_weights(group: Matrix, subs: Sequence[Matrix],
                      correction: Sequence[float]) -> np.ndarray:
    """Eq. 13: flat weight vector ``[A_1 B, A_2 C, A_3 D]`` (group by group)."""
    A = group_priorities(group, correction)
    if len(subs) != len(A):
        raise ParameterError("one subordinate matrix per group is needed")
    return np.concatenate([A[k] * priority_vector(s) for k, s in enumerate(subs)])


def blend_matrices(mats: Sequence[Sequence[Sequence[float]]], memberships: Sequence[float]) -> np.ndarray:
    """Weighted geometric mean of judgement matrices (keeps consistency and reciprocity)."""
    mu = np.asarray(memberships, dtype=float)
    total = mu.sum()
    if not (np.all(mu >= 0) and total > 0):
        raise ParameterError("memberships must be non-negative and not all zero")
    logs = sum(w * np.log(_as_matrix(m)) for w, m in zip(mu / total, mats, strict=False))
    return np.exp(logs)


def _ramp(x: float, lo: float, hi: float) -> float:
    """0 below lo, 1 above hi, linear in between (a step when lo == hi)."""
    if x <= lo:
        return 0.0
    if x >= hi:
        return 1.0
    return (x - lo) / (hi - lo)


def task_memberships(rules: ExpertRules, V: float, gamma: float, a_lateral: float) -> np.ndarray:
    """Expert-system rule: membership of each task of :data:`TASKS` (sums to 1).

    Parameters
    ----------
    V : airspeed (m/s).
    gamma : flight-path angle (rad, positive climbing).
    a_lateral : demanded lateral acceleration ``V chidot cos(gamma)`` (m/s^2).
    """
    lat = _ramp(abs(a_lateral), *rules.a_lateral)
    slow = 1.0 - _ramp(V, *rules.V_hover)
    fast = _ramp(V, *rules.V_cruise)
    mid = max(0.0, 1.0 - slow - fast)
    climb = _ramp(gamma, *rules.gamma_climb)
    lon = np.array([slow * climb, slow * (1.0 - climb), mid, fast, 0.0])
    out = (1.0 - lat) * lon
    out[TASKS.index("lateral_manoeuvre")] += lat
    return out / out.sum()


@dataclass
class SelfCorrectingAHP:
    """One SC-AHP hierarchy with its self-correction state.

    Parameters
    ----------
    correction : Eq. 11 unit correction factor of each group.
    sizes : number of variables in each group.
    ranges : self-correction ranges (variable name, SI range, group, index).
    rules : step factor, cap and relaxation time constant.
    """

    correction: tuple[float, ...]
    sizes: tuple[int, ...]
    ranges: tuple[VariableRange, ...]
    rules: SelfCorrection
    group_log: np.ndarray = field(init=False)
    sub_log: list[np.ndarray] = field(init=False)
    _corrected: bool = field(init=False, default=False)

    def __post_init__(self) -> None:
        if len(self.correction) != len(self.sizes):
            raise ParameterError("one correction factor per group is needed")
        for r in self.ranges:
            if not (0 <= r.group < len(self.sizes) and 0 <= r.index < self.sizes[r.group]):
                raise ParameterError(f"range '{r.name}': group/index outside the hierarchy")
        self.reset()

    def reset(self) -> None:
        """Drop every correction (back to the nominal judgements)."""
        self.group_log = np.zeros(len(self.sizes))
        self.sub_log = [np.zeros(n) for n in self.sizes]
        self._corrected = False

    @property
    def corrected(self) -> bool:
        return self._corrected

    def out_of_range(self, values: dict[str, float]) -> list[str]:
        """Names of the range variables whose value lies outside their range."""
        return [r.name for r in self.ranges
                if r.name in values and not r.lo <= values[r.name] <= r.hi]

    def update(self, values: dict[str, float], dt: float) -> list[str]:
        """Correct for the variables out of range, or relax over dt (s); returns those names."""
        bad = self.out_of_range(values)
        if bad:
            step, cap = math.log(self.rules.factor), math.log(self.rules.cap)
            groups = set()
            for r in self.ranges:
                if r.name in bad:
                    s = self.sub_log[r.group]
                    s[r.index] = min(s[r.index] + step, cap)
                    groups.add(r.group)
            for g in groups:
                self.group_log[g] = min(self.group_log[g] + step, cap)
            self._corrected = True
        elif self._corrected:
            k = math.exp(-max(dt, 0.0) / self.rules.tau)
            self.group_log *= k
            for s in self.sub_log:
                s *= k
            if max(float(np.max(np.abs(self.group_log))),
                   max(float(np.max(np.abs(s))) for s in self.sub_log)) < RELAX_FLOOR:
                self.reset()
        return bad

    def matrices(self, group: Sequence[Sequence[float]], subs: Sequence[Sequence[Sequence[float]]]
                 ) -> tuple[np.ndarray, list[np.ndarray]]:
        """Corrected judgement matrices, rebuilt consistent from their priority vectors (Eq. 8)."""
        g = consistent_matrix(priority_vector(group) * np.exp(self.group_log))
        s = [consistent_matrix(priority_vector(m) * np.exp(lg))
             for m, lg in zip(subs, self.sub_log, strict=False)]
        return g, s

    def weights(self, group: Sequence[Sequence[float]], subs: Sequence[Sequence[Sequence[float]]]
                ) -> np.ndarray:
        """Eq. 10-13 on the corrected matrices: the flat weight vector."""
        g, s = self.matrices(group, subs)
        return hierarchy_weights(g, s, self.correction)


class TaskSchedule:
    """Fast path of :func:`scheduled_matrices` + :meth:`SelfCorrectingAHP.weights`.

    The row geometric mean is log-linear in the judgements, so the priorities of a
    blended matrix are ``exp(sum_k mu_k log gm_k)``, normalised: the log row means of
    every task matrix are computed once, and each cycle costs two small
    matrix-vector products (the tests check it against the matrix path).
    """

    def __init__(self, strategy: Strategy, stage: int) -> None:
        mats = [t.stage1 if stage == 1 else t.stage2 for t in strategy.tasks]
        self.group = np.array([np.log(row_geometric_means(m[0])) for m in mats])
        self.subs = [np.array([np.log(row_geometric_means(m[1][k])) for m in mats])
                     for k in range(len(mats[0][1]))]

        self._last: tuple[tuple[float, ...], np.ndarray] | None = None
        self._table = np.hstack([self.group, *self.subs])
        self._ng = self.group.shape[1]
        edges = np.cumsum([0] + [s.shape[1] for s in self.subs])
        self._blocks = list(zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True))

    def weights(self, memberships: Sequence[float] | np.ndarray, sc: SelfCorrectingAHP) -> np.ndarray:
        key = tuple(memberships)
        if not sc.corrected and self._last is not None and self._last[0] == key:
            return self._last[1]
        w = self._weights(key, sc)
        if not sc.corrected:
            self._last = (key, w)
        return w

    def _weights(self, memberships: Sequence[float], sc: SelfCorrectingAHP) -> np.ndarray:
        mu = np.asarray(memberships, dtype=float)
        logs = (mu @ self._table) / mu.sum() + np.concatenate((sc.group_log, *sc.sub_log))
        e = np.exp(logs - logs.max())
        ng = self._ng
        A = np.asarray(sc.correction) * e[:ng] / e[:ng].sum()
        out = e[ng:].copy()
        for k, (a, b) in enumerate(self._blocks):
            out[a:b] *= A[k] / out[a:b].sum()
        return out


def scheduled_matrices(strategy: Strategy, memberships: Sequence[float], stage: int
                       ) -> tuple[np.ndarray, list[np.ndarray]]:
    """Blend a strategy's task matrices of stage 1 or 2 by the task memberships."""
    mats = [t.stage1 if stage == 1 else t.stage2 for t in strategy.tasks]
    group = blend_matrices([m[0] for m in mats], memberships)
    n_sub = len(mats[0][1])
    subs = [blend_matrices([m[1][k] for m in mats], memberships) for k in range(n_sub)]
    return group, subs


__all__ = [
    "RANDOM_INDEX", "row_geometric_means", "priority_vector", "consistency_ratio", "consistent_matrix",
    "group_priorities", "hierarchy_weights", "blend_matrices", "task_memberships",
    "SelfCorrectingAHP", "scheduled_matrices", "TaskSchedule",
]
