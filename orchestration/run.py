"""One co-simulation run of a system structure: build, initialise, step, record, summarise."""

from __future__ import annotations

import time as _time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from orchestration.errors import OrchestrationError, OutputError, SimulationError, SspError

from .builder import apply_start_values, build_execution
from .interrupts import Interrupted, held
from .output_files import check_output, claim_partial, commit, discard
from .results import ProgressObserver, RunSummary, TimeSeriesObserver, output_format, write_parquet
from .slave import EarlyEnd
from .ssp import NS_PER_S, ParameterValue, SystemStructure, did_you_mean, seconds_to_ns


@dataclass(frozen=True)
class RunResult:
    """Recorded series (structured array, first field ``time``) and the run summary.

    ``ended_early`` is set when an FMU asked to end the simulation before the stop time
    (``fmi2Terminated``, FMI 2.0 section 4.2.3): when the run ended and at whose request.
    """

    result: np.ndarray
    summary: RunSummary
    output_file: Path | None
    ended_early: EarlyEnd | None = None
    kept_until: float | None = None
    """Time (s) of the last row in ``output_file``; None when it holds no row (or there is none)."""

    def kept(self) -> str:
        """What the output file holds, for the line that reports a run that did not end well."""
        if self.output_file is None:
            return "no output file"
        if self.kept_until is not None:
            return f"results up to t = {self.kept_until:g} s kept in {self.output_file}"
        if self.output_file.exists():
            return f"{self.output_file} holds no rows"
        return "no results were kept"


class RunFailed(SimulationError):
    """A run stopped midway; ``partial`` holds what was recorded up to then."""

    def __init__(self, message: str, partial: RunResult) -> None:
        super().__init__(message)
        self.partial = partial


class RunInterrupted(RunFailed):
    """SIGINT or SIGTERM stopped the run at a communication point; every FMU was freed."""

    def __init__(self, interrupt: Interrupted, partial: RunResult) -> None:
        super().__init__(str(interrupt), partial)
        self.interrupt = interrupt


MAX_STEPS = 10**8
"""Most base steps a run takes without ``--force``."""
MAX_OUTPUT_BYTES = 10 * 10**9
"""Largest estimated result file written without ``--force`` (bytes)."""
_BYTES_PER_VALUE = {"csv": 24, "parquet": 8, None: 8}  # a float as text with its comma; as float64


def check_size(steps: int, h_ns: int, columns: int, fmt: str | None, force: bool) -> None:
    """Refuse, with the numbers, a run of more than :data:`MAX_STEPS` steps or an estimated result over
    :data:`MAX_OUTPUT_BYTES` (rows held in memory too), unless ``force``."""
    if force:
        return
    if steps > MAX_STEPS:
        raise SspError(f"the run would take {steps:.3g} steps of {h_ns / NS_PER_S:g} s (more than {MAX_STEPS:.0e}); "
                       "give a larger step or an earlier stop time, or --force to run it anyway")
    size = (steps + 1) * (columns + 1) * _BYTES_PER_VALUE[fmt]
    if size > MAX_OUTPUT_BYTES:
        raise SspError(f"the run would record about {size / 1e9:.3g} GB ({steps + 1:.3g} rows of {columns + 1} "
                       f"columns; the limit is {MAX_OUTPUT_BYTES / 1e9:g} GB); record fewer variables "
                       "(--record) or give --force to run it anyway")


def _recorded_columns(ex: Any, variables: Mapping[str, Sequence[str]] | None) -> int:
    if variables is not None:
        return sum(len(v) for v in variables.values())
    return sum(1 for s in ex.slaves for v in s.variables.values() if v.causality == "output")


def _check_recorded(ex: Any, variables: Mapping[str, Sequence[str]] | None) -> None:
    """Refuse a recorded name that matches no component or variable, naming the closest ones."""
    slaves = {s.name: s for s in ex.slaves}
    for element, names in (variables or {}).items():
        slave = slaves.get(element)
        for name in names:
            if slave is None:
                raise SspError(f"cannot record {element}.{name}: no component {element!r}"
                               f"{did_you_mean(element, slaves)}")
            if name not in slave.variables:
                raise SspError(f"cannot record {element}.{name}: Component {element!r} has no variable "
                               f"{name!r}{did_you_mean(name, slave.variables)}")


def simulate(
    structure: SystemStructure,
    *,
    stop_time: float | None = None,
    step_size: float | None = None,
    start_time: float | None = None,
    algorithm: str = "gauss-seidel",
    output_file: str | Path | None = None,
    variables: Mapping[str, Sequence[str]] | None = None,
    start_values: Iterable[ParameterValue] = (),
    progress: bool | None = None,
    slave_factory: Any = None,
    lenient_parameters: bool = False,
    inputs: Sequence[str | Path] = (),
    force: bool = False,
) -> RunResult:
    """Run ``structure`` from its (or the given) start time to ``stop_time``.

    Parameters
    ----------
    stop_time, step_size, start_time
        Seconds; default the SSD's DefaultExperiment and its ``osp:FixedStepAlgorithm`` base step.
    algorithm
        ``"gauss-seidel"`` or ``"jacobi"``.
    output_file
        ``.csv`` (streamed while running) or ``.parquet`` (written at the end), checked
        before the run and written as :mod:`orchestration.output_files` says (a partial
        file of the run's own, renamed when the run ends); on a failure or an interrupt
        the rows recorded so far are kept in it.  SIGINT and SIGTERM (main thread) stop
        the run at the next communication point (:class:`RunInterrupted`).
    variables
        ``{element: [variable, ...]}`` to record; default every output of every component.
        Unknown names are errors naming the closest names.
    start_values
        ``Element.variable`` values set before initialisation (command line); unknown names are errors.
    progress
        Progress bar: ``None`` shows one on a terminal for runs over a few seconds.
    lenient_parameters
        Ignore parameter bindings that match no variable (default: an error).
    inputs
        Files the output may not overwrite besides the structure's own (the archive it came from).
    force
        Run even a run that :func:`check_size` refuses as too large.

    Returns
    -------
    RunResult
        Also for a run that an FMU ended before ``stop_time`` (``fmi2Discard`` with
        ``fmi2Terminated``): it ends normally at the last communication point every FMU
        completed, and ``ended_early`` says when and at whose request.

    Raises
    ------
    SspError
        Bad structure, step or stop time.
    RunFailed
        The run failed midway (FMI error, divergence); ``.partial`` has the results so far.
    """
    de = structure.default_experiment
    t_stop = stop_time if stop_time is not None else de.stop_time
    if t_stop is None:
        raise SspError(f"{structure.ssd_path}: no stop time: give one, or stopTime in ssd:DefaultExperiment")
    fmt = output_format(output_file) if output_file is not None else None
    out = None
    if output_file is not None:
        own = [structure.ssd_path, *(c.path for c in structure.components), *inputs]
        out = check_output(output_file, own)
    t_wall0 = _time.perf_counter()
    ex = build_execution(structure, algorithm=algorithm, step_size=step_size, start_time=start_time,
                         slave_factory=slave_factory, lenient_parameters=lenient_parameters)
    stop_ns = seconds_to_ns(t_stop)
    h_ns = ex.algorithm.base_step_ns
    partial = None
    try:
        if stop_ns <= ex.start_ns or (stop_ns - ex.start_ns) % h_ns:
            raise SspError(f"stop time {t_stop} s must be after the start time {ex.start_ns / NS_PER_S} s by "
                           f"a whole number of steps of {h_ns / NS_PER_S} s")
        _check_recorded(ex, variables)
        check_size((stop_ns - ex.start_ns) // h_ns, h_ns, _recorded_columns(ex, variables), fmt, force)
        apply_start_values(ex, start_values)
        partial = claim_partial(out) if out is not None else None
    except OrchestrationError:
        for s in ex.slaves:
            s.free()
        raise
    recorder = TimeSeriesObserver(variables, csv_path=partial if fmt == "csv" else None)
    ex.observers.append(recorder)
    if progress is not False:
        ex.observers.append(ProgressObserver(stop_ns, disable=None if progress is None else not progress))
    error: BaseException | None = None
    t_init = 0.0
    with held() as signals:
        ex.signals = signals
        try:
            ex.initialize(stop_ns)
            t_init = _time.perf_counter() - t_wall0
            ex.simulate_until(stop_ns)
        except BaseException as exc:
            error = exc
        finally:
            try:
                ex.terminate(error)
            except OrchestrationError as exc:
                error = error or exc
    wall = _time.perf_counter() - t_wall0
    early = ex.early_end
    summary = RunSummary(
        algorithm=algorithm, step_size=h_ns / NS_PER_S, start_time=ex.start_ns / NS_PER_S,
        stop_time=stop_ns / NS_PER_S, steps=ex.step_count, wall_time=wall, initialization_time=t_init,
        component_time={s.name: t for s, t in zip(ex.slaves, ex.cpu_time, strict=False)}, ok=error is None,
        error=None if error is None else str(error), early_end=early,
    )
    result = recorder.result()
    kept_until = None
    if out is not None and partial is not None:
        kept_until = recorder.kept_until
        if fmt == "parquet":
            meta = {"algorithm": algorithm, "ssd": structure.ssd_path.name, "complete": str(error is None),
                    "ended_early": str(early is not None), "interrupted": str(isinstance(error, Interrupted))}
            if early is not None:
                meta.update(end_time=repr(early.time), ended_by=early.component, end_reason=str(early))
            elif error is not None and len(result):
                meta.update(end_time=repr(float(result["time"][-1])), end_reason=str(error))
            try:
                write_parquet(partial, result, meta)
                kept_until = float(result["time"][-1]) if len(result) else None
            except OSError as exc:
                recorder.write_error = exc
        if recorder.write_error is not None and (error is None or isinstance(error, OutputError)):
            why = recorder.write_error.strerror or recorder.write_error
            error = OutputError(f"cannot write the results to {out}: {why}")
        if recorder.write_error is not None and kept_until is None:
            discard(partial)  # nothing whole to keep: no file that would look like results
        else:
            try:
                commit(partial, out)
            except OrchestrationError as exc:
                kept_until, error = None, error or exc
    run = RunResult(result, summary, out, early, kept_until)
    if error is not None:
        if isinstance(error, SspError):
            raise error
        if isinstance(error, KeyboardInterrupt):
            raise error
        if isinstance(error, Interrupted):
            raise RunInterrupted(error, run) from error
        raise RunFailed(str(error), run) from error
    return run
