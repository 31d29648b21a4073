"""Replay of one recorded run, alone and in a fresh process with the environment the row records."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .environment import _host_environment, environment_differences, recorded_environment
from .records import (
    REPLAY_ENVIRONMENT,
    WALL_CLOCK_COLUMNS,
    WALL_CLOCK_SIGNAL_SUFFIXES,
    CampaignError,
    Metrics,
    ReplayWarning,
    RunSpec,
)
from .table import read_table
from .worker import execute_run


# --------------------------------------------------------------------------- the results table
def _row_of(row_or_table: Mapping[str, Any] | str | Path, run_id: int | None) -> Mapping[str, Any]:
    if isinstance(row_or_table, str | Path):
        rows = [r for r in read_table(row_or_table) if r["run_id"] == run_id]
        if not rows:
            raise CampaignError(f"{row_or_table}: no run with run_id {run_id}")
        return rows[0]
    return row_or_table


def _replay_environ(recorded: Mapping[str, Any] | None) -> dict[str, str]:
    """This process's environment with each of :data:`REPLAY_ENVIRONMENT` as the run had it."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])  # this package importable in the child
    env["PYTHONPATH"] = os.pathsep.join([root, *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
    if recorded is not None:
        for k, v in (recorded.get("environ") or {}).items():
            if k not in REPLAY_ENVIRONMENT:
                continue
            if v is None:
                env.pop(k, None)
            else:
                env[k] = str(v)
    return env


def _replay_child(spec_file: str, row_file: str) -> int:
    """Entry of the fresh replay process: run the spec in ``spec_file``, write its row to ``row_file``."""
    row = execute_run(RunSpec.from_json(Path(spec_file).read_text(encoding="utf-8")))
    Path(row_file).write_text(json.dumps(row), encoding="utf-8")
    return 0


def _execute_in_fresh_process(spec: RunSpec, environ: Mapping[str, str]) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="mr_replay_") as tmp:
        spec_file, row_file = Path(tmp, "spec.json"), Path(tmp, "row.json")
        spec_file.write_text(spec.to_json(), encoding="utf-8")
        code = (f"import sys; from {__name__} import _replay_child; "
                "sys.exit(_replay_child(sys.argv[1], sys.argv[2]))")
        proc = subprocess.run([sys.executable, "-X", "faulthandler", "-c", code, str(spec_file), str(row_file)],
                              env=dict(environ), capture_output=True, text=True)
        tail = " ".join((proc.stderr or proc.stdout or "").split())[-1500:]
        if not row_file.is_file():
            raise CampaignError(f"replay of run {spec.run_id}: the replay process ended with status "
                                f"{proc.returncode} before writing its row: {tail}")
        row = json.loads(row_file.read_text(encoding="utf-8"))
        # a process that wrote its row and then failed (a crash in native code at exit) still ran
        # the whole run: its row stands, and the failure is told (replay_exit)
        row["replay_exit"] = "" if proc.returncode == 0 else f"status {proc.returncode} after writing its row: {tail}"
        return row


def replay(row_or_table: Mapping[str, Any] | str | Path, run_id: int | None = None, *,
           fresh_process: bool = True, strict: bool = False) -> dict[str, Any]:
    """Run one recorded run again, alone; return its new row.

    ``row_or_table`` is a row of a results table, or the table's path with ``run_id``.

    By default the run goes to a fresh Python process (this interpreter) whose
    :data:`REPLAY_ENVIRONMENT` variables are as the row recorded them (set, or unset):
    thread counts are read when BLAS loads, so only a new process can take the row's.
    With ``fresh_process=False`` it runs here, as this process is (for the project's
    Python FMUs: a process that has not imported the source checkout's ``microraptor``).

    What the replay cannot make the same is named: the row's host, CPUs, Python and
    package versions are compared before the run with this host's; after it, the
    replay's whole recorded environment (thread counts of the loaded BLAS libraries,
    back ends and solver libraries of each FMU, FMU GUIDs) with the row's
    (:func:`environment_differences`).  Each difference is a :class:`ReplayWarning`
    (and listed in the new row's ``replay_differences``), or with ``strict=True`` a
    :class:`CampaignError` (before the run, for what is known then).  A row without
    a recorded environment (an older table) is replayed in this process's environment,
    with a warning (an error with ``strict``).  A replay process that fails after it
    wrote its row (a crash in native code at exit) gives that row, with the failure in
    ``replay_exit`` and a :class:`ReplayWarning`; one that fails before is an error.
    """
    row = _row_of(row_or_table, run_id)
    spec = RunSpec.from_json(row["spec"])
    recorded = recorded_environment(row)
    if recorded is None:
        before = ["the row records no environment (a table written before rows recorded it): its thread "
                  "settings and back ends are unknown, this process's are used"]
    else:
        here = _host_environment()
        if fresh_process:
            here.pop("environ")  # the fresh process gets the row's
        before = environment_differences(recorded, here)
    where = f"replay of run {spec.run_id}"
    if before and strict:
        raise CampaignError(f"{where}: cannot reproduce the run's environment: {'; '.join(before)}")
    for text in before:
        warnings.warn(f"{where}: {text}", ReplayWarning, stacklevel=2)
    new = (_execute_in_fresh_process(spec, _replay_environ(recorded)) if fresh_process
           else execute_run(spec))
    new.setdefault("replay_exit", "")
    if new["replay_exit"]:
        warnings.warn(f"{where}: the replay process failed at exit, {new['replay_exit']}", ReplayWarning,
                      stacklevel=2)
    after: list[str] = []
    if recorded is not None:
        mine = recorded_environment(new) or {}
        after = [d for d in environment_differences(recorded, mine) if d not in before]
        if after and strict:
            raise CampaignError(f"{where}: ran in another environment than the run's: {'; '.join(after)}")
        for text in after:
            warnings.warn(f"{where}: {text}", ReplayWarning, stacklevel=2)
    new["replay_differences"] = "; ".join(before + after)
    return new


def wall_clock_columns(metrics: Metrics) -> tuple[str, ...]:
    """The columns of a row that are wall-clock diagnostics, never compared bit for bit.

    :data:`WALL_CLOCK_COLUMNS` (the run's ``wall_time``, the worker's memory) and every metric computed from a
    signal named ``*_solve_time`` (:data:`WALL_CLOCK_SIGNAL_SUFFIXES`: the allocator's
    solve times), such as ``peak_<name>`` of ``Allocator.stage2_solve_time``.
    """
    def clock(signal: str) -> bool:
        return signal.endswith(WALL_CLOCK_SIGNAL_SUFFIXES)

    cols = list(WALL_CLOCK_COLUMNS)
    if any(clock(s) for s in (*metrics.tracking_actual, *metrics.tracking_reference)):
        cols += ["track_rms", "track_max"]
    cols += [f"peak_{n}" for n, s in metrics.peaks if clock(s)]
    cols += [f"sat_{s.name}" for s in metrics.saturation
             if clock(s.signal) or any(isinstance(x, str) and clock(x) for x in (s.low, s.high))]
    if any(clock(s) for s in metrics.solver_status):
        cols.append("solver_failures")
    return tuple(cols)


def same_metrics(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """Names of the metric and status columns in which two rows of one run differ, bit for bit
    (NaN equals NaN); the wall-clock columns (:func:`wall_clock_columns`) are not compared."""
    metrics = RunSpec.from_json(a["spec"]).metrics
    skip = set(wall_clock_columns(metrics))
    diff = []
    for c in ("status", "error", "steps", "sim_time", *metrics.columns()):
        if c in skip:
            continue
        x, y = a.get(c), b.get(c)
        if isinstance(x, float) and isinstance(y, float):
            if not (math.isnan(x) and math.isnan(y)) and x.hex() != y.hex():  # -0.0 is not 0.0
                diff.append(c)
        elif x != y:
            diff.append(c)
    return diff
