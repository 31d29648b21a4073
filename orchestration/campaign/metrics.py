"""The metrics of one run, computed from its result array."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .records import Metrics


# --------------------------------------------------------------------------- metrics
def compute_metrics(result: np.ndarray, metrics: Metrics,
                    limits: Sequence[tuple[str, float | None, float | None]] = ()) -> dict[str, float]:
    """The metric columns of one run from its recorded series (structured array, first field ``time``).

    - ``track_rms``, ``track_max``: RMS and maximum over ``t >= tracking_start`` of the
      Euclidean distance between the ``tracking_actual`` and ``tracking_reference`` columns
      (their unit; m for positions);
    - ``peak_<name>``: maximum of ``|signal|``;
    - ``sat_<name>``: time (s) with the signal within ``saturation_tolerance * (high - low)``
      (absolute, if only one limit is given) of a limit, or with bit ``bit`` of the signal set,
      each sample counted for the interval to the next one;
    - ``solver_failures``: number of recorded samples with a ``solver_status`` not in ``solver_ok``.
    """
    t = np.asarray(result["time"], dtype=float)
    out: dict[str, float] = {c: math.nan for c in metrics.columns()}
    if len(t) == 0:
        return out
    if metrics.tracking_actual:
        sel = t >= metrics.tracking_start - 1e-12
        e2 = np.zeros(int(sel.sum()))
        for a, r in zip(metrics.tracking_actual, metrics.tracking_reference, strict=True):
            e2 += (np.asarray(result[a], float)[sel] - np.asarray(result[r], float)[sel]) ** 2
        if len(e2):
            out["track_rms"] = float(np.sqrt(np.mean(e2)))
            out["track_max"] = float(np.sqrt(np.max(e2)))
    for name, column in metrics.peaks:
        out[f"peak_{name}"] = float(np.max(np.abs(np.asarray(result[column], float))))
    dt = np.append(np.diff(t), 0.0)
    lim = {name: (lo, hi) for name, lo, hi in limits}
    for s in metrics.saturation:
        if s.bit is not None:
            mask = np.asarray(result[s.signal]).astype(np.int64)
            out[f"sat_{s.name}"] = float(np.sum(dt[(mask >> s.bit) & 1 == 1]))
            continue
        lo, hi = lim.get(s.name, (s.low, s.high))
        x = np.asarray(result[s.signal], float)
        span = (hi - lo) if lo is not None and hi is not None else 1.0
        tol = metrics.saturation_tolerance * abs(span)
        at = np.zeros(len(x), dtype=bool)
        if lo is not None and s.side in ("both", "low"):
            at |= x <= lo + tol
        if hi is not None and s.side in ("both", "high"):
            at |= x >= hi - tol
        out[f"sat_{s.name}"] = float(np.sum(dt[at]))
    failures = 0
    for col in metrics.solver_status:
        failures += int(np.sum(~np.isin(np.asarray(result[col]).astype(np.int64), metrics.solver_ok)))
    out["solver_failures"] = float(failures)
    return out
