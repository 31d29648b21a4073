"""One co-simulation run of a system structure: build, initialise, step, record, summarise."""

from __future__ import annotations

import time as _time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from orchestration.errors import OrchestrationError, SimulationError, SspError

from .interrupts import Interrupted, held
from .master import EarlyEnd, apply_start_values, build_execution
from .results import ProgressObserver, RunSummary, TimeSeriesObserver, output_format, write_parquet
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


def partial_path(output: Path) -> Path:
    """Where a run writes its results until it ends: ``<output>.partial``, renamed to ``output`` then.

    A run that ends, completed, failed or interrupted, leaves ``output``; a process that
    dies (a crash, SIGKILL) leaves the ``.partial`` file, which says so by its name.
    """
    return output.with_name(output.name + ".partial")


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
) -> RunResult:
    """Run ``structure`` from its (or the given) start time to ``stop_time``.

    Parameters
    ----------
    stop_time, step_size, start_time
        Seconds; default the SSD's DefaultExperiment and its ``osp:FixedStepAlgorithm`` base step.
    algorithm
        ``"gauss-seidel"`` or ``"jacobi"``.
    output_file
        ``.csv`` (streamed while running) or ``.parquet`` (written at the end), both
        into :func:`partial_path` first and renamed when the run ends; on a failure or
        an interrupt the rows recorded so far are kept in it.  SIGINT and SIGTERM
        (main thread) stop the run at the next communication point
        (:class:`RunInterrupted`).
    variables
        ``{element: [variable, ...]}`` to record; default every output of every component.
        Unknown names are errors naming the closest names.
    start_values
        ``Element.variable`` values set before initialisation (command line); unknown names are errors.
    progress
        Progress bar: ``None`` shows one on a terminal for runs over a few seconds.
    lenient_parameters
        Ignore parameter bindings that match no variable (default: an error).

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
    t_wall0 = _time.perf_counter()
    ex = build_execution(structure, algorithm=algorithm, step_size=step_size, start_time=start_time,
                         slave_factory=slave_factory, lenient_parameters=lenient_parameters)
    stop_ns = seconds_to_ns(t_stop)
    h_ns = ex.algorithm.base_step_ns
    if stop_ns <= ex.start_ns or (stop_ns - ex.start_ns) % h_ns:
        for s in ex.slaves:
            s.free()
        raise SspError(f"stop time {t_stop} s must be after the start time {ex.start_ns / NS_PER_S} s by a "
                       f"whole number of steps of {h_ns / NS_PER_S} s")
    try:
        _check_recorded(ex, variables)
        apply_start_values(ex, start_values)
    except OrchestrationError:
        for s in ex.slaves:
            s.free()
        raise
    out = Path(output_file) if output_file is not None else None
    partial = partial_path(out) if out is not None else None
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
    if out is not None and partial is not None:
        if fmt == "parquet":
            meta = {"algorithm": algorithm, "ssd": structure.ssd_path.name, "complete": str(error is None),
                    "ended_early": str(early is not None), "interrupted": str(isinstance(error, Interrupted))}
            if early is not None:
                meta.update(end_time=repr(early.time), ended_by=early.component, end_reason=str(early))
            elif error is not None and len(result):
                meta.update(end_time=repr(float(result["time"][-1])), end_reason=str(error))
            write_parquet(partial, result, meta)
        if partial.exists():
            partial.replace(out)
    run = RunResult(result, summary, out, early)
    if error is not None:
        if isinstance(error, SspError):
            raise error
        if isinstance(error, KeyboardInterrupt):
            raise error
        if isinstance(error, Interrupted):
            raise RunInterrupted(error, run) from error
        raise RunFailed(str(error), run) from error
    return run
