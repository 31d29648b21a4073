"""``microraptor campaign run | replay | report``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from pathlib import Path
from typing import Any

from .client import run_campaign
from .records import CampaignError, ReplayWarning, RunSpec
from .replay import replay, same_metrics, wall_clock_columns
from .spec import load_campaign, positive_seconds
from .table import read_table


# --------------------------------------------------------------------------- command line
def _run_count(text: str) -> int:
    """``--runs``: a whole number, at least 1 (argparse turns the ValueError into a usage error)."""
    n = int(text)
    if n < 1:
        raise ValueError(text)
    return n


def add_parser(sub: Any) -> None:
    """Add ``campaign run | replay | report`` to the ``microraptor`` command line."""
    c = sub.add_parser("campaign", help="Monte Carlo campaigns on Dask: run, replay one run, report")
    csub = c.add_subparsers(dest="campaign_command", required=True)
    r = csub.add_parser("run", help="run a campaign file (TOML)")
    r.add_argument("file", help="campaign file (TOML)")
    r.add_argument("--output-dir", help="folder of the table and report (default: <campaign name>/)")
    r.add_argument("--runs", type=_run_count, help="runs per variant, at least 1 (default: the file's)")
    r.add_argument("--stop-time", type=float, help="stop time of every run in s (default: the file's)")
    r.add_argument("--workers", type=int, help="local worker processes (default: the CPU count)")
    r.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:port)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--no-report", action="store_true", help="table only, no report")
    r.add_argument("--run-timeout", type=float, help="s of wall clock a run may take, after which its worker "
                                                     "process is restarted and its row is a timeout "
                                                     "(default: the file's run_timeout, else none)")
    r.add_argument("--resume", action="store_true",
                   help="keep the rows already in the output folder's table and run only the others")
    p = csub.add_parser("replay", help="run one row of a results table again, in a fresh process with the "
                                       "row's thread settings, and compare its metrics")
    p.add_argument("table", help="results table (.parquet)")
    p.add_argument("run_id", type=int)
    p.add_argument("--strict", action="store_true",
                   help="refuse to replay where the row's environment (versions, host, back ends, thread "
                        "counts) cannot be reproduced, instead of warning")
    q = csub.add_parser("report", help="summary report and plots of a results table")
    q.add_argument("table")
    q.add_argument("--output-dir", help="default: the table's folder")


def main(args: argparse.Namespace) -> int:
    """Run a ``campaign`` subcommand; return the exit status."""
    if args.campaign_command == "run":
        camp = load_campaign(args.file)
        if args.stop_time is not None:
            camp = dataclasses.replace(camp, stop_time=args.stop_time)
        if args.run_timeout is not None:
            timeout = positive_seconds(args.run_timeout, f"--run-timeout {args.run_timeout:g}")
            camp = dataclasses.replace(camp, run_timeout=timeout)
        out = Path(args.output_dir or camp.name)
        res = run_campaign(camp, output=out, scheduler=args.scheduler, workers=args.workers, runs=args.runs,
                           progress=False if args.no_progress else None, report=not args.no_report,
                           resume=args.resume)
        if res.interrupted is not None:
            print(f"microraptor: interrupted: {len(res.rows)} of {res.planned} runs finished, kept in {res.table}; "
                  "--resume runs the others", file=sys.stderr)
            return 128 + res.interrupted
        n_failed = len(res.failed)
        print(f"{camp.name}: {len(res.rows)} runs ({n_failed} failed) in {res.wall_time:.1f} s on "
              f"{res.workers} worker(s), {res.runs_per_minute:.1f} runs/min")
        for r in res.failed:
            print(f"  run {r['run_id']} ({r['variant']}, sample {r['sample']}): {r['error']}")
        print(f"table: {res.table}")
        if res.report is not None:
            print(f"report: {res.report}")
        return 0
    if args.campaign_command == "replay":
        rows = [r for r in read_table(args.table) if r["run_id"] == args.run_id]
        if not rows:
            raise CampaignError(f"{args.table}: no run with run_id {args.run_id}")
        with warnings.catch_warnings():  # printed below, once each
            warnings.simplefilter("ignore", ReplayWarning)
            new = replay(rows[0], strict=getattr(args, "strict", False))
        diff = same_metrics(rows[0], new)
        spec_metrics = RunSpec.from_json(rows[0]["spec"]).metrics
        clock = wall_clock_columns(spec_metrics)
        for c in ("status", *spec_metrics.columns()):
            note = "  (wall clock: not compared)" if c in clock else ""
            print(f"{c:<20s} {rows[0][c]!s:>24s} {new[c]!s:>24s}{note}")
        for text in filter(None, new.get("replay_differences", "").split("; ")):
            print(f"warning: replay of run {args.run_id}: {text}", file=sys.stderr)
        if new.get("replay_exit"):
            print(f"warning: replay of run {args.run_id}: the replay process failed at exit, {new['replay_exit']}",
                  file=sys.stderr)
        if diff:
            print(f"replay of run {args.run_id} differs in: {', '.join(diff)}", file=sys.stderr)
            return 1
        print(f"replay of run {args.run_id}: identical metrics")
        return 0
    from .report import write_report

    path = write_report(args.table, args.output_dir or Path(args.table).parent)
    print(f"report: {path}")
    return 0
