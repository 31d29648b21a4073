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

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..ops import MATH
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


def _ramp(x: Any, lo: Any, hi: Any, ops: Any = MATH) -> Any:
    """0 below lo, 1 above hi, linear in between (a step when lo == hi)."""
    return ops.if_else(x <= lo, 0.0, ops.if_else(x >= hi, 1.0, (x - lo) / ops.if_else(hi > lo, hi - lo, 1.0)))


def task_memberships(rules: ExpertRules, V: float, gamma: float, a_lateral: float) -> np.ndarray:
    """:func:`memberships_of` on floats, as an array."""
    return np.array(memberships_of(rules, V, gamma, a_lateral))


def memberships_of(rules: ExpertRules, V: Any, gamma: Any, a_lateral: Any, ops: Any = MATH) -> list[Any]:
    """Expert-system rule: membership of each task of :data:`TASKS` (sums to 1).

    Parameters
    ----------
    V : airspeed (m/s).
    gamma : flight-path angle (rad, positive climbing).
    a_lateral : demanded lateral acceleration ``V chidot cos(gamma)`` (m/s^2).
    """
    lat = _ramp(ops.fabs(a_lateral), *rules.a_lateral, ops)
    slow = 1.0 - _ramp(V, *rules.V_hover, ops)
    fast = _ramp(V, *rules.V_cruise, ops)
    mid = ops.fmax(0.0, 1.0 - slow - fast)
    climb = _ramp(gamma, *rules.gamma_climb, ops)
    out = [(1.0 - lat) * v for v in (slow * climb, slow * (1.0 - climb), mid, fast, 0.0)]
    k = TASKS.index("lateral_manoeuvre")
    out[k] = out[k] + lat
    total = out[0] + out[1] + out[2] + out[3] + out[4]
    return [v / total for v in out]


def log_priorities(m: Sequence[Sequence[Any]], ops: Any = MATH) -> list[Any]:
    """Eq. 10 / 12 in logs: the logs of the row geometric means (:func:`row_geometric_means`).

    The geometric mean is formed and its log taken, as on the float path; the floor (never
    reached: judgements are positive) keeps CasADi from folding ``log(exp(.))`` on symbols, which
    would round differently.
    """
    n = len(m)
    return [ops.log(ops.fmax(ops.exp(ordered_sum([ops.log(v) for v in row]) / n), 1e-300)) for row in m]


def schedule_table(strategy: Strategy, stage: int, ops: Any = MATH
                   ) -> tuple[list[list[Any]], int, list[tuple[int, int]]]:
    """What :func:`schedule_weights` takes of a strategy's stage-1 or stage-2 matrices: per task its log
    priorities (group, then each subordinate matrix), the group's size, the subordinates' index ranges."""
    mats = _stage_matrices(strategy, stage)
    table = [[*log_priorities(m[0], ops), *(x for sub in m[1] for x in log_priorities(sub, ops))] for m in mats]
    return (table, *schedule_shape(strategy, stage))


def schedule_shape(strategy: Strategy, stage: int) -> tuple[int, list[tuple[int, int]]]:
    """The shape of :func:`schedule_table` (the group's size, the subordinates' index ranges), from the
    matrices' sizes alone; a task's row of the table has ``n_group + blocks[-1][1]`` entries."""
    group, subs = _stage_matrices(strategy, stage)[0]
    edges = [0]
    for sub in subs:
        edges.append(edges[-1] + len(sub))
    return len(group), list(zip(edges[:-1], edges[1:], strict=True))


def _stage_matrices(strategy: Strategy, stage: int) -> list[Any]:
    """Per task, the stage's (group matrix, subordinate matrices)."""
    return [t.stage1 if stage == 1 else t.stage2 for t in strategy.tasks]


def schedule_weights(table: Sequence[Sequence[Any]], n_group: int, blocks: Sequence[tuple[int, int]],
                     memberships: Sequence[Any], logs: Sequence[Any], correction: Sequence[Any],
                     ops: Any = MATH) -> list[Any]:
    """Eq. 10-13 on the blended, self-corrected matrices: the flat weight vector.

    ``table[t]`` holds task t's log priorities (group, then each subordinate matrix);
    ``logs`` the self-correction's log multipliers in the same order; ``blocks`` the
    subordinate matrices' index ranges after the group's ``n_group`` entries.  The row
    geometric mean is log-linear in the judgements, so blending the task matrices by their
    weighted geometric mean blends their log priorities linearly.
    """
    total = ordered_sum(memberships)
    rows = [ordered_sum([mu * t[j] for mu, t in zip(memberships, table, strict=True)]) / total + logs[j]
            for j in range(len(logs))]
    top = rows[0]
    for v in rows[1:]:
        top = ops.fmax(top, v)
    e = [ops.exp(v - top) for v in rows]
    gsum = ordered_sum(e[:n_group])
    A = [c * v / gsum for c, v in zip(correction, e[:n_group], strict=True)]
    out = []
    for k, (a, b) in enumerate(blocks):
        share = A[k] / ordered_sum(e[n_group + a:n_group + b])
        out += [v * share for v in e[n_group + a:n_group + b]]
    return out


def out_of_range_flags(ranges: Sequence[VariableRange], values: Mapping[str, Any], ops: Any = MATH) -> list[Any]:
    """Per range: its variable lies outside it (a NaN too)."""
    return [ops.not_(ops.and_(r.lo <= values[r.name], values[r.name] <= r.hi)) for r in ranges]


def correction_update(group_log: Sequence[Any], sub_log: Sequence[Sequence[Any]], corrected: Any,
                      ranges: Sequence[VariableRange], flags: Sequence[Any], rules: SelfCorrection, dt: Any,
                      ops: Any = MATH) -> tuple[list[Any], list[list[Any]], Any]:
    """One cycle of the self-correction: ``(group_log, sub_log, corrected)`` after it.

    A variable out of its range (``flags``) steps its own log multiplier and its group's by
    ``log(factor)``, each at most ``log(cap)``; with nothing out of range a correction relaxes
    by ``exp(-dt / tau)`` and is dropped once every multiplier is below :data:`RELAX_FLOOR`.
    """
    step, cap = ops.log(rules.factor), ops.log(rules.cap)
    bad = False
    for f in flags:
        bad = ops.or_(bad, f)
    g_bad = list(group_log)
    s_bad = [list(s) for s in sub_log]
    hit: list[Any] = [False] * len(group_log)
    for r, f in zip(ranges, flags, strict=True):
        v = s_bad[r.group][r.index]
        s_bad[r.group][r.index] = ops.if_else(f, ops.fmin(v + step, cap), v)
        hit[r.group] = ops.or_(hit[r.group], f)
    g_bad = [ops.if_else(h, ops.fmin(v + step, cap), v) for h, v in zip(hit, g_bad, strict=True)]
    k = ops.exp(-ops.fmax(dt, 0.0) / rules.tau)
    g_rel = [v * k for v in group_log]
    s_rel = [[v * k for v in s] for s in sub_log]
    largest = 0.0
    for v in [*g_rel, *(x for s in s_rel for x in s)]:
        largest = ops.fmax(largest, ops.fabs(v))
    relaxing = ops.and_(ops.not_(bad), corrected)
    gone = ops.and_(relaxing, largest < RELAX_FLOOR)

    def pick(b: Any, r: Any, old: Any) -> Any:
        return ops.if_else(bad, b, ops.if_else(gone, 0.0, ops.if_else(relaxing, r, old)))

    g_new = [pick(b, r, o) for b, r, o in zip(g_bad, g_rel, group_log, strict=True)]
    s_new = [[pick(b, r, o) for b, r, o in zip(sb, sr, so, strict=True)]
             for sb, sr, so in zip(s_bad, s_rel, sub_log, strict=True)]
    return g_new, s_new, ops.if_else(bad, True, ops.if_else(gone, False, corrected))


def ordered_sum(values: Sequence[Any]) -> Any:
    """Left-to-right sum (the same rounding on floats and symbols)."""
    total = values[0]
    for v in values[1:]:
        total = total + v
    return total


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
        ranges = [r for r in self.ranges if r.name in values]
        flags = out_of_range_flags(ranges, values)
        g, subs, corrected = correction_update(self.group_log.tolist(), [s.tolist() for s in self.sub_log],
                                               self._corrected, ranges, flags, self.rules, dt)
        self.group_log = np.array(g, dtype=float)
        self.sub_log = [np.array(s, dtype=float) for s in subs]
        self._corrected = bool(corrected)
        return [r.name for r, f in zip(ranges, flags, strict=True) if f]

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
        self.table, self.n_group, self.blocks = schedule_table(strategy, stage)
        self._last: tuple[tuple[float, ...], np.ndarray] | None = None

    def weights(self, memberships: Sequence[float] | np.ndarray, sc: SelfCorrectingAHP) -> np.ndarray:
        key = tuple(float(m) for m in memberships)
        if not sc.corrected and self._last is not None and self._last[0] == key:
            return self._last[1]
        logs = [*sc.group_log.tolist(), *(x for s in sc.sub_log for x in s.tolist())]
        w = np.array(schedule_weights(self.table, self.n_group, self.blocks, key, logs, sc.correction))
        if not sc.corrected:
            self._last = (key, w)
        return w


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
    "group_priorities", "hierarchy_weights", "blend_matrices", "task_memberships", "memberships_of",
    "log_priorities", "schedule_table", "schedule_shape", "schedule_weights", "ordered_sum", "out_of_range_flags",
    "correction_update",
    "SelfCorrectingAHP", "scheduled_matrices", "TaskSchedule",
]
