"""``python -m orchestration.paper``: run, draw, report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..variants import NATIVE_SUFFIX, VARIANTS
from .analysis import analyse
from .figures import figures
from .report import report
from .runs import _run_one, finished, load_results, run_variants
from .tables import ROOT


def _kept_summaries(out: Path, new: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The run summaries on record in ``out/runs.json`` with ``new`` over them (written back)."""
    path = out / "runs.json"
    try:
        kept = json.loads(path.read_text()) if path.exists() else {}
    except (OSError, ValueError):
        kept = {}
    kept.update(new)
    if new:
        out.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".partial")
        tmp.write_text(json.dumps(kept, indent=1))
        tmp.replace(path)
    return kept


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orchestration.paper", description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", nargs="*", default=[v.name for v in VARIANTS],
                    help="variants to run (default: all)")
    ap.add_argument("--ssp-dir", type=Path, default=ROOT / "build" / "ssp")
    ap.add_argument("--out", type=Path, default=ROOT / "results")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--native", action="store_true",
                    help="run the archives of the native twins (<variant>_native.ssp): the same system in C")
    ap.add_argument("--skip-run", action="store_true", help="re-make figures and report from existing results")
    ap.add_argument("--resume", action="store_true",
                    help="run only the variants whose results are missing or were interrupted")
    ap.add_argument("--run-one", nargs=3, metavar=("ARCHIVE", "OUT", "SUMMARY"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.run_one:  # one co-simulation, for run_variants; a signal from the start stops it at a step
        from ..interrupts import held

        archive, out, summary = a.run_one
        with held():
            Path(summary).write_text(json.dumps(_run_one(archive, out)))
        return 0
    known = {v.name: v for v in VARIANTS}
    bad = [n for n in a.variants if n not in known]
    if bad:
        print(f"paper: unknown variant(s) {', '.join(bad)}; known: {', '.join(known)}", file=sys.stderr)
        return 2
    chosen = [known[n] for n in a.variants]
    summaries: dict[str, dict[str, Any]] = {}
    if not a.skip_run:
        summaries, interrupted = run_variants(chosen, a.ssp_dir, a.out, a.workers, resume=a.resume,
                                              suffix=NATIVE_SUFFIX if a.native else "")
        if interrupted is not None:
            kept = sum(1 for v in chosen if finished(a.out / f"{v.name}.parquet"))
            print(f"paper: interrupted: {kept} of {len(chosen)} co-simulations finished, results in {a.out}; "
                  "--resume runs the others", file=sys.stderr)
            return 128 + interrupted
    on_record = _kept_summaries(a.out, summaries)
    results = load_results(a.out, list(VARIANTS))  # every run on record: --variants re-runs only its own
    figs = figures(results, a.out)
    rep = report(results, on_record, figs, a.out)
    an = analyse(results)
    print(f"results in {a.out}: {len(results)} runs (Parquet), {len(figs)} figures, report {rep}")
    for k, tr in an["tracking"].items():
        print(f"  {k:32s} position error RMS {tr['rms']:7.3f} m, max {tr['max']:7.3f} m at {tr['t_max']:.1f} s")
    failed = [k for k, s in summaries.items() if not s["ok"]]
    for k in failed:
        print(f"  {k}: FAILED: {summaries[k]['error']}", file=sys.stderr)
    # A run stopped for leaving the physical envelope is a result (its rows up to then are in the
    # figures and the report); any other failure makes the job fail.
    errors = [k for k in failed if "diverged" not in str(summaries[k]["error"])]
    return 1 if errors else 0
