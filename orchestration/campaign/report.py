"""Summary report of a campaign's results table: statistics per variant, paired comparison, plots.

Reads the Parquet table written by :mod:`orchestration.campaign` (one row per
run) and writes ``<name>_report.md`` with

- per variant: runs, failures, the distribution (median, 90th percentile,
  maximum) of the tracking error RMS and maximum, of every ``peak_*`` column,
  the mean and 90th percentile of the saturation time of each effector
  (``sat_*``), solver failures and wall time;
- for every pair of variants, the paired comparison over the samples both ran
  successfully (the variants share their dispersion samples): the mean
  difference of the tracking error RMS and the share of samples in which each
  variant tracks better;
- the failed runs with their errors;

and the plots ``<name>_tracking.png`` (tracking error RMS and maximum per
variant), ``<name>_saturation.png`` (saturation time per effector and variant)
and ``<name>_peaks.png`` (the ``peak_*`` distributions).  Only NumPy,
matplotlib and pyarrow are used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

STATUS_OK = "ok"
QUANTILE = 0.9


@dataclass(frozen=True)
class Stat:
    """Distribution of one metric over the successful runs of a variant (NaN if none)."""

    n: int
    mean: float
    median: float
    q90: float
    max: float

    @staticmethod
    def of(values: Sequence[float]) -> Stat:
        x = np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=float)
        if not len(x):
            return Stat(0, math.nan, math.nan, math.nan, math.nan)
        return Stat(len(x), float(np.mean(x)), float(np.median(x)), float(np.quantile(x, QUANTILE)),
                    float(np.max(x)))


@dataclass(frozen=True)
class VariantSummary:
    """What one variant's runs gave: counts, and a :class:`Stat` per metric column."""

    name: str
    runs: int
    failed: int
    metrics: Mapping[str, Stat]
    wall_time: Stat


@dataclass(frozen=True)
class PairedComparison:
    """Variant ``a`` against ``b`` over the samples both completed (``track_rms``, its unit)."""

    a: str
    b: str
    samples: int
    mean_difference: float
    a_better: float
    b_better: float


def metric_columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The metric columns present in the rows, in table order."""
    if not rows:
        return []
    keys = list(rows[0])
    fixed = ["track_rms", "track_max"]
    return [k for k in keys if k in fixed or k.startswith(("peak_", "sat_"))] + (
        ["solver_failures"] if "solver_failures" in keys else [])


def summarize(rows: Sequence[Mapping[str, Any]]) -> list[VariantSummary]:
    """One :class:`VariantSummary` per variant, in order of first appearance."""
    cols = metric_columns(rows)
    out = []
    for name in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == name]
        ok = [r for r in mine if r["status"] == STATUS_OK]
        out.append(VariantSummary(name, len(mine), len(mine) - len(ok),
                                  {c: Stat.of([r[c] for r in ok]) for c in cols},
                                  Stat.of([r["wall_time"] for r in mine])))
    return out


def paired(rows: Sequence[Mapping[str, Any]], a: str, b: str, column: str = "track_rms") -> PairedComparison:
    """Compare ``column`` of variants ``a`` and ``b`` sample by sample (lower is better)."""
    va = {r["sample"]: r[column] for r in rows if r["variant"] == a and r["status"] == STATUS_OK}
    vb = {r["sample"]: r[column] for r in rows if r["variant"] == b and r["status"] == STATUS_OK}
    common = sorted(set(va) & set(vb))
    if not common:
        return PairedComparison(a, b, 0, math.nan, math.nan, math.nan)
    d = np.array([va[k] - vb[k] for k in common], dtype=float)
    return PairedComparison(a, b, len(common), float(np.mean(d)), float(np.mean(d < 0)),
                            float(np.mean(d > 0)))


def _f(x: float) -> str:
    return "-" if x is None or math.isnan(x) else f"{x:.4g}"


def format_report(name: str, rows: Sequence[Mapping[str, Any]], plots: Sequence[str] = ()) -> str:
    """The Markdown text of the report."""
    summaries = summarize(rows)
    total_wall = sum(r["wall_time"] or 0.0 for r in rows)
    lines = [f"# Campaign {name}", "",
             f"{len(rows)} runs, {sum(s.failed for s in summaries)} failed, "
             f"{len(summaries)} variant(s); total run wall time {total_wall:.1f} s.", ""]
    lines += ["| variant | metric | runs | mean | median | p90 | max |", "|---|---|---|---|---|---|---|"]
    for s in summaries:
        lines.append(f"| {s.name} | (runs ok / failed) | {s.runs - s.failed} / {s.failed} | | | | |")
        for c, st in s.metrics.items():
            lines.append(f"| {s.name} | {c} | {st.n} | {_f(st.mean)} | {_f(st.median)} | {_f(st.q90)} | "
                         f"{_f(st.max)} |")
        w = s.wall_time
        lines.append(f"| {s.name} | wall_time (s) | {w.n} | {_f(w.mean)} | {_f(w.median)} | {_f(w.q90)} | "
                     f"{_f(w.max)} |")
    lines += ["", "Units: track_* in the unit of the tracked signals (m for positions), peak_* in the "
              "signal's unit (rad for angles), sat_* in s, solver_failures in recorded samples.", ""]
    names = [s.name for s in summaries]
    if len(names) > 1 and "track_rms" in metric_columns(rows):
        lines += ["## Paired comparison (tracking error RMS, same dispersion samples)", "",
                  "| a | b | samples | mean(a - b) | a better | b better |", "|---|---|---|---|---|---|"]
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                p = paired(rows, a, b)
                lines.append(f"| {a} | {b} | {p.samples} | {_f(p.mean_difference)} | {_f(p.a_better)} | "
                             f"{_f(p.b_better)} |")
        lines.append("")
    failed = [r for r in rows if r["status"] != STATUS_OK]
    if failed:
        lines += ["## Failed runs and runs that ended early", ""]
        for r in failed:
            lines.append(f"- run {r['run_id']} ({r['variant']}, sample {r['sample']}, seed {r['seed']}): "
                         f"{r['error']}")
        lines.append("")
    if plots:
        lines += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    return "\n".join(lines)


def _plots(name: str, rows: Sequence[Mapping[str, Any]], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summaries = summarize(rows)
    variants = [s.name for s in summaries]
    ok = [r for r in rows if r["status"] == STATUS_OK]
    cols = metric_columns(rows)
    files = []

    def series(col: str, v: str) -> np.ndarray:
        x = np.array([r[col] for r in ok if r["variant"] == v], dtype=float)
        return x[~np.isnan(x)]

    def boxes(ax: Any, col: str) -> None:
        data = [series(col, v) for v in variants]
        pos = [i for i, d in enumerate(data) if len(d)]
        if pos:
            ax.boxplot([data[i] for i in pos], positions=pos, widths=0.5)
            rng = np.random.default_rng(0)
            for i in pos:
                ax.plot(i + rng.uniform(-0.12, 0.12, len(data[i])), data[i], ".", alpha=0.5)
        ax.set_xticks(range(len(variants)), variants)
        ax.set_title(col)
        ax.grid(True, alpha=0.3)

    track = [c for c in ("track_rms", "track_max") if c in cols]
    if track:
        fig, axes = plt.subplots(1, len(track), figsize=(5 * len(track), 4), squeeze=False)
        for ax, c in zip(axes[0], track, strict=True):
            boxes(ax, c)
        fig.suptitle(f"{name}: tracking error per variant")
        fig.tight_layout()
        files.append(f"{name}_tracking.png")
        fig.savefig(out / files[-1], dpi=100)
        plt.close(fig)
    sat = [c for c in cols if c.startswith("sat_")]
    if sat:
        fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(sat) * len(variants)), 4))
        width = 0.8 / max(len(variants), 1)
        for j, v in enumerate(variants):
            means = [float(np.mean(series(c, v))) if len(series(c, v)) else 0.0 for c in sat]
            q90 = [float(np.quantile(series(c, v), QUANTILE)) if len(series(c, v)) else 0.0 for c in sat]
            x = np.arange(len(sat)) + j * width
            ax.bar(x, means, width, label=f"{v} (mean)")
            ax.plot(x, q90, "k_", markersize=12)
        ax.set_xticks(np.arange(len(sat)) + 0.4 - width / 2, [c[4:] for c in sat])
        ax.set_ylabel("time at a limit (s); bar = mean, tick = p90")
        ax.legend()
        ax.grid(True, axis="y", alpha=0.3)
        ax.set_title(f"{name}: saturation per effector")
        fig.tight_layout()
        files.append(f"{name}_saturation.png")
        fig.savefig(out / files[-1], dpi=100)
        plt.close(fig)
    peaks = [c for c in cols if c.startswith("peak_")]
    if peaks:
        fig, axes = plt.subplots(1, len(peaks), figsize=(5 * len(peaks), 4), squeeze=False)
        for ax, c in zip(axes[0], peaks, strict=True):
            for v in variants:
                x = series(c, v)
                if len(x):
                    ax.hist(x, bins=max(5, int(np.sqrt(len(x)))), alpha=0.5, label=v)
            ax.set_title(c)
            ax.legend()
        fig.suptitle(f"{name}: peak values per variant")
        fig.tight_layout()
        files.append(f"{name}_peaks.png")
        fig.savefig(out / files[-1], dpi=100)
        plt.close(fig)
    return files


def write_report(table: str | Path, output_dir: str | Path | None = None, *, plots: bool = True) -> Path:
    """Write the report (Markdown and PNG plots) of a results table; return the Markdown file."""
    from .table import read_table

    t = Path(table)
    out = Path(output_dir) if output_dir is not None else t.parent
    out.mkdir(parents=True, exist_ok=True)
    rows = read_table(t)
    name = t.stem
    files = _plots(name, rows, out) if plots and rows else []
    path = out / f"{name}_report.md"
    path.write_text(format_report(name, rows, files), encoding="utf-8")
    return path
