"""The campaign on Dask: a local cluster, windowed submission, timeouts, resumption, rows as they arrive."""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import shutil
import signal
import socket
import sys
import tempfile
import time as _time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from .plan import Plan, plan
from .records import FAILURES, STATUS_TIMEOUT, THREAD_ENVIRONMENT, Campaign, CampaignError, CampaignResult, RunSpec
from .table import read_table, write_table
from .worker import RUN_STARTED, execute_run, failed_row


# --------------------------------------------------------------------------- the campaign (client side)
def local_cluster(workers: int | None = None, **kwargs: Any) -> Any:
    """A ``dask.distributed`` local cluster of ``workers`` processes (default: CPU count), one task each.

    The workers inherit this process's BLAS/OpenMP thread settings: Dask's default
    ``pre-spawn-environ`` (one thread each) is applied without its thread variables.  Dask's
    statistical profiler is off in them (its trees grew with every run).
    The nannies write what remains of it into *this* process's environment before each
    spawn; it is put back as it was once the cluster is up (and, by :func:`run_campaign`,
    once the campaign ends), so that nothing a later child of this process inherits
    depends on a campaign having run here.
    """
    import dask
    from distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    opts: dict[str, Any] = {"n_workers": n, "threads_per_worker": 1, "processes": True,
                            "dashboard_address": ":0", "silence_logs": 40}
    opts.update(kwargs)
    saved = _nanny_environment()
    # the nannies read this when made and apply it before every (re)spawn: no thread settings
    spawn = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
             if k not in THREAD_ENVIRONMENT}
    # Dask's statistical profiler samples a worker's stacks every 10 ms and keeps the trees for
    # an hour; every FMU instance runs code from a folder of its own, so no two runs' frames
    # merge and a worker grew by about 1.5 MiB a run.  The workers take this config with them.
    settings: dict[str, Any] = {"distributed.nanny.pre-spawn-environ": spawn,
                                "distributed.worker.profile.enabled": False}
    if opts.get("local_directory"):  # the scheduler's and nannies' scratch space too, not TMPDIR's
        settings["temporary-directory"] = opts["local_directory"]
    try:
        with dask.config.set(settings):
            return LocalCluster(**opts)
    finally:
        _restore_environment(saved)


NANNY_ENVIRONMENT = (*THREAD_ENVIRONMENT, "MALLOC_TRIM_THRESHOLD_", "PYTHONHASHSEED")
"""What distributed's nannies write into the environment of the process that starts them
(``pre-spawn-environ``, and a hash seed) before each spawn, and never put back."""


def _nanny_environment() -> dict[str, str | None]:
    return {k: os.environ.get(k) for k in NANNY_ENVIRONMENT}


def _restore_environment(saved: Mapping[str, str | None]) -> None:
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _worker_count(client: Any) -> int:
    try:
        info = client.scheduler_info(n_workers=-1)
    except TypeError:  # older distributed lists every worker
        info = client.scheduler_info()
    return len(info["workers"])


def run_campaign(
    campaign: Campaign,
    *,
    output: str | Path | None = None,
    client: Any = None,
    scheduler: str | None = None,
    workers: int | None = None,
    runs: int | None = None,
    progress: bool | None = None,
    report: bool = True,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    resume: bool = False,
) -> CampaignResult:
    """Run every run of ``campaign`` as a Dask task and gather one results table.

    Parameters
    ----------
    output
        Folder for ``<name>.parquet`` (and the report); ``None`` writes nothing.  The
        table is written as rows finish, to ``<name>.parquet.partial``, and renamed when
        the campaign ends (its ``microraptor.campaign_status`` says whether complete).
    client, scheduler, workers
        An existing ``distributed.Client``; else a scheduler address (``tcp://host:8786``)
        to connect to; else a new local cluster of ``workers`` processes, closed at the end.
        Workers of an existing cluster must see the system's files under the same path.
    runs
        Runs per variant (default: the campaign's).
    progress
        A progress bar over the runs (``None``: on a terminal).
    report
        Write the summary report and plots next to the table.
    resume
        Keep the rows of the table already in ``output`` (or of its ``.partial`` file, which
        a killed campaign leaves) and run only the planned runs it lacks; a kept row whose
        specification is not the planned run's is refused.

    SIGINT or SIGTERM (in the main thread) cancels the runs not yet finished, keeps every
    finished row and returns with ``interrupted`` set.
    """
    from distributed import Client

    from ..interrupts import held
    from ..output_files import table_partial

    # distributed sets its loggers to INFO when imported; below the host's own level (the command
    # line logs errors only unless told -v) its cluster start and shutdown chatter stays out.
    root = logging.getLogger().getEffectiveLevel()
    if root > logging.INFO:
        logging.getLogger("distributed").setLevel(root)
    planned = plan(campaign, runs)
    table_path = Path(output) / f"{campaign.name}.parquet" if output is not None else None
    partial = table_partial(table_path) if table_path is not None else None
    rows: dict[int, dict[str, Any]] = _resumed_rows(planned, table_path) if resume and table_path else {}
    kept = set(rows)
    specs = (s for s in planned if s.run_id not in kept)  # made as they are submitted
    missing = len(planned) - len(kept)

    def ordered() -> tuple[dict[str, Any], ...]:
        return tuple(rows[i] for i in sorted(rows))  # run ids are the plan's order

    own_cluster = own_client = None
    scratch: str | None = None
    nanny_environment = _nanny_environment()  # a restarted worker's nanny sets it again
    t0 = _time.perf_counter()
    n_workers = 0
    with held() as signals:
        try:
            if missing and client is None:
                if scheduler is not None:
                    client = own_client = Client(scheduler)
                else:  # its workers' scratch folder is removed with it (Dask leaves its own behind)
                    scratch = tempfile.mkdtemp(prefix="microraptor_dask_")
                    own_cluster = local_cluster(workers, local_directory=scratch)
                    client = own_client = Client(own_cluster)
            n_workers = _worker_count(client) if client is not None else 0
            if missing:
                _gather(client, campaign, specs, missing, n_workers, rows, signals, progress,
                        lambda row: _row_written(row, on_row, partial, ordered(), campaign))
        finally:
            if own_client is not None:
                own_client.close()
            if own_cluster is not None:
                own_cluster.close()
            if scratch is not None:
                shutil.rmtree(scratch, ignore_errors=True)
            _restore_environment(nanny_environment)
    wall = _time.perf_counter() - t0
    done = ordered()
    table = report_path = None
    if table_path is not None and partial is not None:
        status = "complete" if len(done) == len(planned) else f"interrupted: {len(done)} of {len(planned)} runs"
        write_table(done, partial, campaign, status)
        partial.replace(table_path)
        table = table_path
        if report and signals.received is None:
            from .report import write_report

            report_path = write_report(table, Path(output))  # type: ignore[arg-type]
    return CampaignResult(campaign, done, table, report_path, wall, n_workers, len(planned), signals.received)


def _gather(client: Any, campaign: Campaign, specs: Iterator[RunSpec], count: int, n_workers: int,
            rows: dict[int, dict[str, Any]], signals: Any, progress: bool | None,
            on_row: Callable[[dict[str, Any]], None]) -> None:
    """Submit the ``count`` runs of ``specs``, put each row in ``rows`` as it finishes; stop at a noted signal.

    Runs are submitted as earlier ones finish, a few per worker (of ``n_workers``) at a time, so neither this
    process nor the scheduler ever holds more than that many runs' specifications.

    The wait is a poll, not a blocking ``as_completed``, so a signal is acted on within a
    fraction of a second; the runs not yet finished are then cancelled.  A run still
    going ``campaign.run_timeout`` s after it started (each run announces its start,
    :data:`RUN_STARTED`) is cancelled, its worker process restarted by its nanny (the
    one way to stop code stuck in an FMU: killed, on this host), and its row recorded as
    ``timeout``.
    """
    from distributed import wait
    from tqdm import tqdm

    t0 = _time.perf_counter()
    window = max(4 * n_workers, 8)
    by_key: dict[str, RunSpec] = {}
    pending: set[Any] = set()

    def submit() -> None:
        for s in itertools.islice(specs, max(window - len(pending), 0)):
            fut = client.submit(execute_run, s, pure=False,
                                key=f"{campaign.name}-run-{s.run_id}-{os.getpid()}-{t0}")
            by_key[fut.key] = s
            pending.add(fut)

    bar = tqdm(total=count, unit="run", desc=campaign.name, leave=True,
               disable=None if progress is None else not progress, file=sys.stderr)
    failed = 0
    started: dict[str, tuple[float, dict[str, Any]]] = {}
    submit()
    try:
        while pending:
            if signals.received is not None:
                client.cancel(list(pending))
                return
            for fut in _overdue(client, campaign.run_timeout, pending, started):
                pending.discard(fut)
                row = _timeout_row(by_key.pop(fut.key), campaign.run_timeout, started[fut.key][1])
                rows[row["run_id"]] = row
                failed += 1
                bar.update(1)
                on_row(row)
            try:
                finished = wait(list(pending), timeout=0.25, return_when="FIRST_COMPLETED").done
            except TimeoutError:  # none finished in the time
                continue
            for fut in finished:
                pending.discard(fut)
                spec = by_key.pop(fut.key)
                try:
                    row = fut.result()
                except Exception as exc:  # the task itself was lost (worker died)
                    row = failed_row(spec, exc)
                rows[spec.run_id] = row
                failed += row["status"] in FAILURES
                bar.set_postfix(failed=failed, refresh=False)
                bar.update(1)
                on_row(row)
                fut.release()
            submit()
    finally:
        bar.close()


def _overdue(client: Any, limit: float | None, pending: set[Any],
             started: dict[str, tuple[float, dict[str, Any]]]) -> list[Any]:
    """The pending futures running for more than ``limit`` s: cancelled, their workers restarted."""
    if limit is None:
        return []
    for when, msg in client.get_events(RUN_STARTED):
        if isinstance(msg, dict) and msg.get("key") not in started:
            started[msg["key"]] = (when, msg)
    now = _time.time()
    late = [f for f in pending if f.key in started and now - started[f.key][0] > limit]
    if late:
        client.cancel(late)
        remote = set()
        for f in late:  # a worker of this host is killed (its nanny starts another at once)
            msg = started[f.key][1]
            if msg.get("host") == socket.gethostname() and isinstance(msg.get("pid"), int):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(msg["pid"], signal.SIGKILL)
            else:
                remote.add(msg["address"])
        if remote:  # elsewhere, its nanny is asked to restart it
            try:
                client.restart_workers(sorted(remote), raise_for_error=False)
            except Exception as exc:  # a worker already gone: the scheduler forgets it anyway
                logging.getLogger(__name__).warning("restarting worker(s) %s after a timeout failed: %s",
                                                    ", ".join(sorted(remote)), exc)
    return late


def _timeout_row(spec: RunSpec, limit: float | None, started: Mapping[str, Any]) -> dict[str, Any]:
    row = failed_row(spec, "")
    row["status"] = STATUS_TIMEOUT
    row["worker"] = started.get("worker", "")
    row["error"] = (f"no result within the run timeout of {limit:g} s: the run was cancelled and its worker "
                    f"process ({row['worker']}) restarted")
    row["wall_time"] = limit
    return row


def _row_written(row: dict[str, Any], on_row: Callable[[dict[str, Any]], None] | None, partial: Path | None,
                 done: Sequence[Mapping[str, Any]], campaign: Campaign) -> None:
    if partial is not None:
        write_table(done, partial, campaign, f"running: {len(done)} runs finished")
    if on_row is not None:
        on_row(row)


def _resumed_rows(planned: Plan, table: Path) -> dict[int, dict[str, Any]]:
    """The rows of ``table`` (else of its ``.partial`` file) that ``planned`` runs would give again."""
    from ..output_files import table_partial

    source = table if table.exists() else table_partial(table)
    if not source.exists():
        return {}
    kept: dict[int, dict[str, Any]] = {}
    for r in read_table(source):
        run_id = int(r["run_id"])
        spec = planned[run_id] if 0 <= run_id < len(planned) else None
        if spec is None or r.get("spec") != spec.to_json():
            raise CampaignError(f"{source}: run {r['run_id']} is not a run of this campaign as planned "
                                "(another campaign file, run count or system): resume into another folder")
        kept[run_id] = r
    return kept
