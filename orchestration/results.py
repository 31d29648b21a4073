"""Observers and results: time series, CSV (as fmpy writes it), Parquet, progress, run summary.

Columns are named ``Element.variable``; the first column is ``time`` (s),
computed from the execution's integer ticks.  Results are NumPy structured
arrays like fmpy's: Real -> float64, Integer -> int32, Boolean -> bool,
String -> object.
"""

from __future__ import annotations

import os
import time as _time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orchestration.errors import OrchestrationError, OutputError

from .ssp import NS_PER_S

if TYPE_CHECKING:
    from .slave import EarlyEnd

_DTYPE = {"Real": np.float64, "Integer": np.int32, "Boolean": np.bool_, "String": object}
FORMATS = ("csv", "parquet")


def output_format(path: str | Path) -> str:
    """``"csv"`` or ``"parquet"`` from a file name (``.csv``, ``.parquet`` / ``.pq``)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        return "csv"
    if suffix in (".parquet", ".pq"):
        return "parquet"
    raise OrchestrationError(f"{path}: unknown result format {suffix!r} (use .csv or .parquet)")


def _csv_literal(value: Any) -> str:
    """``str()`` as fmpy writes, except Booleans as 1/0 (so that ``fmpy.util.read_csv`` reads them
    back) and a string that holds a comma, a quote or a line break quoted as RFC 4180 says."""
    if value is True or value is False:
        return "1" if value else "0"
    if isinstance(value, str) and any(ch in value for ch in ',"\r\n'):
        return _quoted(value)
    return str(value)


def _quoted(text: str) -> str:
    """An RFC 4180 quoted field: in double quotes, a quote inside doubled."""
    return '"' + text.replace('"', '""') + '"'


def csv_header(names: Sequence[str]) -> str:
    """The header line: every name quoted (as fmpy writes it), so any name a column may have is safe."""
    return ",".join(map(_quoted, names)) + "\n"


class TimeSeriesObserver:
    """Record chosen variables (default: every output of every component) at each base step.

    Parameters
    ----------
    variables
        ``{element: [variable, ...]}``; ``None`` records every variable of
        causality ``output`` of every component.
    interval_steps
        Record every ``interval_steps``-th base step (and always the start).
    csv_path
        If given, rows are also streamed to this CSV file and flushed at least
        every ``flush_seconds`` (s) and on finish, so a run that fails midway
        keeps what it recorded.
    """

    def __init__(self, variables: Mapping[str, Sequence[str]] | None = None, *, interval_steps: int = 1,
                 csv_path: str | Path | None = None, flush_seconds: float = 1.0, chunk: int = 4096) -> None:
        if interval_steps < 1:
            raise OrchestrationError("interval_steps must be >= 1")
        self.requested = variables
        self.interval = interval_steps
        self.csv_path = Path(csv_path) if csv_path is not None else None
        self.flush_seconds = flush_seconds
        self.chunk = chunk
        self.columns: list[str] = []
        self.types: list[str] = []
        self._times: list[float] = []
        self._rows: list[tuple[Any, ...]] = []
        self._csv: Any = None
        self._last_flush = 0.0
        self.error: BaseException | None = None
        self.write_error: OSError | None = None
        """Why the CSV file could not be written (a full disk, a file-size limit), None while it could."""
        self.kept_until: float | None = None
        """Time (s) of the last row known to be in the CSV file, None before the first."""
        self._kept_bytes = 0
        self._pending_until: float | None = None

    def attach(self, execution: Any) -> None:
        handles = []
        for i, slave in enumerate(execution.slaves):
            if self.requested is None:
                names = [v.name for v in slave.variables.values() if v.causality == "output"]
            else:
                names = list(self.requested.get(slave.name, ()))
            for name in names:
                handles.extend(execution.expose(i, [name]))
                self.columns.append(f"{slave.name}.{name}")
                self.types.append(slave.variables[name].type)
        if self.requested is not None:
            unknown = set(self.requested) - {s.name for s in execution.slaves}
            if unknown:
                raise OrchestrationError(f"cannot record unknown component(s): {', '.join(sorted(unknown))}")
        self._handles = handles
        self._sources: list[list[Any]] | None = None
        self._flat_pos: list[int] = []
        # CSV columns (after time) that hold Booleans (written as 1/0) or Strings (quoted where they
        # must be); the rest are str() of the value
        self._literal_cols = [k for k, t in enumerate(self.types) if t in ("Boolean", "String")]
        if self.csv_path is not None:
            self.csv_path.parent.mkdir(parents=True, exist_ok=True)
            self._csv = open(self.csv_path, "w", encoding="utf-8")
            self._write(csv_header(["time", *self.columns]))
            self._flush()
            self._last_flush = _time.monotonic()

    def _bind(self, execution: Any) -> None:
        """Bind to the execution's value lists (made once it has initialised, updated in place)."""
        values, lists, start = execution.values, [], {}
        for i, t, _ in self._handles:
            if (i, t) not in start:
                start[(i, t)] = sum(map(len, lists))
                lists.append(values[i][t])
        self._sources = lists
        self._flat_pos = [start[(i, t)] + p for i, t, p in self._handles]

    def _write(self, text: str) -> None:
        """Write ``text`` to the CSV file (buffered: on disk after the next :meth:`_flush`)."""
        try:
            self._csv.write(text)
        except OSError as exc:
            self._failed(exc)

    def _flush(self) -> None:
        """Put what was written on disk; from then on it is what the file is known to hold."""
        try:
            self._csv.flush()
            self._kept_bytes = self._csv.tell()
        except OSError as exc:
            self._failed(exc)
        self.kept_until = self._pending_until

    def _failed(self, exc: OSError) -> None:
        """A write failed: the file is cut at the last row known to be whole, and the run stops."""
        self.write_error = exc
        self._abandon_csv()
        raise OutputError(f"cannot write the results to {self.csv_path}: {exc.strerror or exc}") from None

    def _abandon_csv(self) -> None:
        """Close the CSV file after a failed write, cut at the last row known to be whole."""
        csv, self._csv = self._csv, None
        try:
            os.truncate(csv.fileno(), self._kept_bytes)
        except OSError:
            pass
        try:
            csv.close()
        except OSError:
            pass  # what the buffer held is lost: the file was cut before it
        try:
            os.truncate(self.csv_path, self._kept_bytes)
        except OSError:
            pass

    def record(self, execution: Any) -> None:
        if execution.step_count % self.interval:
            return
        if self._sources is None:
            self._bind(execution)
        # every value list the columns read from, whole, in one flat tuple (a copy made in C);
        # the columns are picked from these at the end, and for each CSV row
        flat = tuple(chain.from_iterable(self._sources))
        t = execution.time_ns / NS_PER_S
        self._times.append(t)
        self._rows.append(flat)
        if self._csv is not None:
            row = [flat[k] for k in self._flat_pos]
            if self._literal_cols:
                text = list(map(str, row))
                for k in self._literal_cols:
                    text[k] = _csv_literal(row[k])
                self._write(f"{t},{','.join(text)}\n")
            else:
                self._write(f"{t},{','.join(map(str, row))}\n")
            self._pending_until = t
            now = _time.monotonic()
            if now - self._last_flush > self.flush_seconds:
                self._flush()
                self._last_flush = now

    def finish(self, execution: Any, error: BaseException | None) -> None:
        self.error = error
        if self._csv is not None:
            try:
                self._flush()
            except OutputError:
                return  # write_error says why; the run's end reports it
            csv, self._csv = self._csv, None
            try:
                csv.close()
            except OSError as exc:
                self.write_error = exc

    def result(self) -> np.ndarray:
        """The recorded series as a structured array whose first field is ``time``."""
        pairs = zip(self.columns, self.types, strict=True)
        dtype = [("time", np.float64)] + [(c, _DTYPE[t]) for c, t in pairs]
        out = np.empty(len(self._times), dtype=dtype)
        out["time"] = self._times
        if self._rows:
            cols = list(zip(*self._rows, strict=True))
            for c, k in zip(self.columns, self._flat_pos, strict=True):
                out[c] = cols[k]
        return out


def write_csv(path: str | Path, result: np.ndarray) -> None:
    """Write a structured array as fmpy does: quoted header, ``str()`` of each value (Booleans 1/0)."""
    with open(path, "w", encoding="utf-8") as f:
        f.write(csv_header(result.dtype.names))
        cols = [result[n].tolist() for n in result.dtype.names]
        for row in zip(*cols, strict=False):
            f.write(",".join(map(_csv_literal, row)) + "\n")


def read_csv(path: str | Path) -> np.ndarray:
    """Read a result CSV (ours or fmpy's) into a structured array; each column is int, float or str."""
    import csv

    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise OrchestrationError(f"{path}: empty result file")
    names, body = rows[0], rows[1:]
    cols: dict[str, Any] = {}
    for k, name in enumerate(names):
        raw = [r[k] for r in body]
        for conv in (int, float):
            try:
                cols[name] = np.array([conv(x) for x in raw])
                break
            except ValueError:
                continue
        else:
            cols[name] = np.array(raw, dtype=object)
    out = np.empty(len(body), dtype=[(n, c.dtype if len(c) else np.float64) for n, c in cols.items()])
    for n, c in cols.items():
        out[n] = c
    return out


def write_parquet(path: str | Path, result: np.ndarray, metadata: Mapping[str, str] | None = None) -> None:
    """Write a structured array as one Parquet table (one column per field)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({n: result[n] if result[n].dtype != object else result[n].tolist()
                      for n in result.dtype.names})
    if metadata:
        table = table.replace_schema_metadata({k: str(v) for k, v in metadata.items()})
    pq.write_table(table, str(path))


def read_parquet(path: str | Path) -> np.ndarray:
    """Read a Parquet result back into a structured array (for tests and post-processing)."""
    import pyarrow.parquet as pq

    table = pq.read_table(str(path))
    cols = {n: table.column(n).to_numpy(zero_copy_only=False) for n in table.column_names}
    dtype = [(n, c.dtype) for n, c in cols.items()]
    out = np.empty(table.num_rows, dtype=dtype)
    for n, c in cols.items():
        out[n] = c
    return out


def write_result(path: str | Path, result: np.ndarray, metadata: Mapping[str, str] | None = None) -> None:
    """Write CSV or Parquet by the file's extension."""
    if output_format(path) == "csv":
        write_csv(path, result)
    else:
        write_parquet(path, result, metadata)


class ProgressObserver:
    """A tqdm progress bar in simulated seconds, shown only if the run lasts over ``delay`` s of wall time."""

    def __init__(self, stop_ns: int, *, delay: float = 3.0, every_steps: int = 50,
                 disable: bool | None = None) -> None:
        self.stop_ns = stop_ns
        self.delay = delay
        self.every = every_steps
        self.disable = disable
        self._bar: Any = None

    def attach(self, execution: Any) -> None:
        from tqdm import tqdm

        self._start_ns = execution.start_ns
        self._bar = tqdm(total=round((self.stop_ns - execution.start_ns) / NS_PER_S, 9), unit="s sim",
                         delay=self.delay, disable=self.disable, leave=False,
                         bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]")
        self._shown = 0.0

    def record(self, execution: Any) -> None:
        if self._bar is not None and execution.step_count % self.every == 0:
            t = (execution.time_ns - self._start_ns) / NS_PER_S
            self._bar.update(t - self._shown)
            self._shown = t

    def finish(self, execution: Any, error: BaseException | None) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


@dataclass(frozen=True)
class RunSummary:
    """What a run cost: wall time (s), simulated time (s), real-time factor and per-component share.

    ``real_time_factor`` is simulated time over wall time (> 1: faster than real
    time).  ``component_time`` (s) is the wall time spent in each component's
    FMI calls (set inputs, do step, get outputs); ``component_share`` is its
    fraction of the total wall time.  ``early_end`` is set when an FMU ended the run before
    ``stop_time`` (``fmi2Terminated``); ``steps`` then counts the steps up to that point.
    """

    algorithm: str
    step_size: float
    start_time: float
    stop_time: float
    steps: int
    wall_time: float
    initialization_time: float
    component_time: Mapping[str, float] = field(default_factory=dict)
    ok: bool = True
    error: str | None = None
    early_end: EarlyEnd | None = None

    @property
    def simulated_time(self) -> float:
        return self.steps * self.step_size

    @property
    def real_time_factor(self) -> float:
        return self.simulated_time / self.wall_time if self.wall_time > 0 else float("inf")

    @property
    def component_share(self) -> dict[str, float]:
        w = self.wall_time
        return {k: (v / w if w > 0 else 0.0) for k, v in self.component_time.items()}

    def format(self) -> str:
        """A few human-readable lines."""
        state = "FAILED" if not self.ok else "ended early" if self.early_end is not None else "completed"
        lines = [
            f"{state}: {self.steps} steps of {self.step_size:g} s "
            f"({self.algorithm}), t = {self.start_time:g} .. {self.start_time + self.simulated_time:g} s",
            f"wall time {self.wall_time:.3f} s (initialisation {self.initialization_time:.3f} s), "
            f"real-time factor {self.real_time_factor:.1f}x",
        ]
        share = self.component_share
        for name, t in self.component_time.items():
            lines.append(f"  {name:<20s} {t:8.3f} s  {100.0 * share[name]:5.1f} %")
        master = self.wall_time - sum(self.component_time.values())
        lines.append(f"  {'(master, observers)':<20s} {master:8.3f} s  "
                     f"{100.0 * master / self.wall_time if self.wall_time > 0 else 0.0:5.1f} %")
        if self.early_end is not None:
            lines.append(f"{self.early_end}, before the stop time {self.stop_time:g} s")
        if self.error:
            lines.append(f"error: {self.error}")
        return "\n".join(lines)
