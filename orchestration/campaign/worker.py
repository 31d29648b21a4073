"""One run on a worker: its FMUs unpacked once a process, run, measured, and its row."""

from __future__ import annotations

import atexit
import json
import math
import os
import shutil
import socket
import tempfile
import time as _time
import zlib
from pathlib import Path
from typing import Any

from orchestration.errors import SspError

from .. import ssp
from ..slave import FmuSlave
from .environment import _LibraryWatch, _summaries, _WatchedSlave, run_environment
from .metrics import compute_metrics
from .records import STATUS_ENDED_EARLY, STATUS_FAILED, STATUS_OK, RunSpec

# --------------------------------------------------------------------------- one run (worker side)
_STRUCTURES: dict[tuple[str, int], Any] = {}
_EXTRACTED: dict[tuple[str, str, int, int], str] = {}
_CACHE_DIR: list[str] = []


_CACHE_PREFIX = "mr_campaign_fmus_"


def _process_gone(pid: int) -> bool:
    """True when no process ``pid`` exists (POSIX; elsewhere never claimed)."""
    if os.name != "posix" or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:  # it exists (another user's: EPERM)
        return False
    return False


def _host_tag() -> str:
    """This host as a CRC-32 of its name (8 hex digits)."""
    return f"{zlib.crc32(socket.gethostname().encode()):08x}"


def _cache_tag() -> str:
    """``<host>_<pid>_`` of this process (the folder prefix after ``_CACHE_PREFIX``)."""
    return f"{_host_tag()}_{os.getpid()}_"


def _owner_pid(folder: Path) -> int | None:
    """Process id in an FMU folder name of this host (``None``: another host's, or no id)."""
    head = f"{_CACHE_PREFIX}{_host_tag()}_"
    pid = folder.name[len(head):].split("_", 1)[0] if folder.name.startswith(head) else ""
    return int(pid) if pid.isdigit() else None


def _sweep_stale_cache_dirs(root: str) -> list[str]:
    """Remove the FMU folders of worker processes that died without cleaning up (a crashed FMU).

    A worker removes its folder at exit; one that an FMU killed cannot.  The folder name
    carries the worker's host and process id, and a folder of this host whose process is gone
    is removed by the next worker that starts here (folders of other hosts sharing the
    folder are left alone).  Returns the folders removed.
    """
    gone = []
    for p in Path(root).glob(f"{_CACHE_PREFIX}{_host_tag()}_*_*"):
        pid = _owner_pid(p)
        if pid is not None and _process_gone(pid):
            shutil.rmtree(p, ignore_errors=True)
            gone.append(str(p))
    return gone


def _cache_dir() -> str:
    if not _CACHE_DIR:
        _sweep_stale_cache_dirs(tempfile.gettempdir())
        d = tempfile.mkdtemp(prefix=f"{_CACHE_PREFIX}{_cache_tag()}")
        _CACHE_DIR.append(d)
        atexit.register(shutil.rmtree, d, True)
    return _CACHE_DIR[0]


def _structure(system: str) -> Any:
    p = Path(system)
    key = (str(p), p.stat().st_mtime_ns if p.exists() else 0)
    if key not in _STRUCTURES:
        _STRUCTURES[key] = ssp.load(system)
    return _STRUCTURES[key]


def _extracted(element: str, path: Path) -> str:
    """The FMU of ``element`` extracted once per process.

    A pythonfmu FMU loads its modules from one place only, so every run in a
    process must use one extraction; and each element keeps its own copy, as the
    master's default does (one shared library per element: an FMU's logger
    proxy is per loaded library).
    """
    from ..input_files import extract_archive

    st = path.stat()
    key = (element, str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _EXTRACTED:
        folder = tempfile.mkdtemp(dir=_cache_dir())
        try:
            _EXTRACTED[key] = str(extract_archive(path, folder, "FMU").resolve())
        except SspError as exc:
            raise SspError(f"Component {element!r}: cannot extract the FMU: {exc}") from None
    return _EXTRACTED[key]


def _folder(comp: Any) -> str:
    """The folder the worker runs ``comp``'s FMU from (its extraction, or the FMU folder itself)."""
    return str(comp.path) if comp.path.is_dir() else _extracted(comp.name, comp.path)


def _slave(comp: Any) -> Any:
    return FmuSlave(comp.name, _folder(comp))


def _base_row(spec: RunSpec) -> dict[str, Any]:
    row: dict[str, Any] = {"run_id": spec.run_id, "variant": spec.variant, "sample": spec.sample,
                           "seed": spec.seed, "status": STATUS_FAILED, "error": ""}
    row.update({c: math.nan for c in spec.metrics.columns()})
    row.update({"sim_time": 0.0, "steps": 0, "wall_time": math.nan, "worker": ""})
    row.update({"backends": "", "versions": "", "threads": "", "environment": ""})
    row.update(dict(spec.parameters))
    row["spec"] = spec.to_json()
    return row


RUN_STARTED = "microraptor-run-started"
"""The event topic on which a run tells the client when and where it started (for ``run_timeout``)."""


def _announce_start(worker: str) -> None:
    try:
        from distributed import get_worker

        w = get_worker()
    except (ImportError, ValueError):  # not in a Dask worker (a replay, a test)
        return
    w.log_event(RUN_STARTED, {"key": w.get_current_task(), "address": w.address, "worker": worker,
                              "host": socket.gethostname(), "pid": os.getpid()})


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Run one co-simulation of a campaign and return its row; never raises for a failed run.

    The row holds the run's identity and seed, ``status`` (``"ok"``, ``"failed"`` or
    ``"ended early"``), ``error`` (empty on success; for a run an FMU ended, when and at
    whose request), the metric columns (computed from what was recorded, also for a run
    that failed midway), the simulated time (s), the steps, the wall time
    (s) and the worker's resident memory after it (``worker_rss_mib``, MiB), the worker
    (host:pid), every parameter value set, and ``spec`` (JSON); and what
    the result depends on besides ``spec``, as this process sees it: ``environment``
    (JSON, :func:`run_environment`) and its readable summary ``backends``, ``versions``,
    ``threads``.  ``wall_time`` is a wall-clock diagnostic (:data:`WALL_CLOCK_COLUMNS`).
    """
    from ..run import RunFailed, simulate

    t0 = _time.perf_counter()
    row = _base_row(spec)
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    _announce_start(row["worker"])
    result = None
    watch = _LibraryWatch({})
    try:
        structure = _structure(spec.system)
        origin = f"campaign {spec.campaign!r} run {spec.run_id}"
        values = [ssp.ParameterValue(n, "auto", v, None, origin) for n, v in spec.bindings]
        structure = structure.with_parameters(values)
        variables: dict[str, list[str]] = {}
        for s in spec.metrics.signals():
            element, _, local = s.partition(".")
            variables.setdefault(element, []).append(local)
        watch.folders.update({c.name: _folder(c) for c in structure.components})
        try:
            run = simulate(structure, stop_time=spec.stop_time, step_size=spec.step_size,
                           algorithm=spec.algorithm, variables=variables or None, progress=False,
                           slave_factory=lambda comp: _WatchedSlave(comp.name, _folder(comp), watch))
            result, summary = run.result, run.summary
            row["status"] = STATUS_OK if run.ended_early is None else STATUS_ENDED_EARLY
            if run.ended_early is not None:
                row["error"] = run.ended_early.status
        except RunFailed as exc:
            result, summary = exc.partial.result, exc.partial.summary
            row["error"] = " ".join(str(exc).split())
        row["sim_time"], row["steps"] = summary.simulated_time, summary.steps
    except Exception as exc:  # a failed run is a row, not a crashed campaign
        row["status"] = STATUS_FAILED
        row["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    if result is not None and len(result):
        try:
            row.update(compute_metrics(result, spec.metrics, spec.saturation_limits))
        except Exception as exc:
            row["status"] = STATUS_FAILED
            prefix = row["error"] + "; " if row["error"] else ""
            row["error"] = f"{prefix}metrics: {type(exc).__name__}: {exc}"
    try:
        env = run_environment(watch.folders, {e: watch.final[e] if e in watch.final else watch.libraries(e)
                                              for e in watch.folders})
        row.update(_summaries(env), environment=json.dumps(env, sort_keys=True))
    except Exception as exc:  # never lose the run's row for its record of the environment
        row["environment"] = json.dumps({"error": f"{type(exc).__name__}: {exc}"})
    row["wall_time"] = _time.perf_counter() - t0
    row["worker_rss_mib"] = _resident_mib()
    return row


def _resident_mib() -> float:
    """This process's resident memory (MiB) now: Linux's VmRSS, elsewhere the peak (getrusage)."""
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS:"))
    except (OSError, StopIteration):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def failed_row(spec: RunSpec, error: BaseException | str) -> dict[str, Any]:
    """The row of a run that produced no row of its own (its worker died, the task was lost)."""
    row = _base_row(spec)
    if not isinstance(error, str):
        error = f"{type(error).__name__}: {' '.join(str(error).split())}"
    row["error"] = error
    return row
