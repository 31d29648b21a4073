"""The execution: the slaves, their connections, the observers and the time (integer nanoseconds).

Time is ``t = t0 + n * h``, never accumulated as floats.  Failures and FMI statuses: see
:mod:`orchestration.algorithm`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

from orchestration.errors import SimulationError, SspError

from .interrupts import Interrupted, Signals
from .model_description import VAR_TYPES, VariableInfo, coerce, settable_before_init
from .slave import EarlyEnd, EndRequested, FmuSlave
from .ssp import (
    NS_PER_S,
    Bound,
    did_you_mean,
)

log = logging.getLogger(__name__)


def _reader(slave: Any, typ: str, vrs: tuple[int, ...]) -> Callable[[], list[Any]]:
    """The slave's read of ``vrs``: an FMU's :meth:`~.slave.FmuSlave.getter`, any other slave's
    ``get`` (the :class:`~.slave.Slave` protocol asks for nothing more)."""
    if isinstance(slave, FmuSlave):
        return slave.getter(typ, vrs)
    return lambda: slave.get(typ, vrs)  # type: ignore[no-any-return]


@dataclass
class _Link:
    src: int
    src_var: VariableInfo
    dst: int
    dst_var: VariableInfo
    transform: Callable[[Any], Any] | None
    delayed: bool = False


class Observer(Protocol):
    """Reads the execution; called by :class:`Execution`."""

    def attach(self, execution: Execution) -> None: ...

    def record(self, execution: Execution) -> None: ...

    def finish(self, execution: Execution, error: BaseException | None) -> None: ...


@dataclass
class Execution:
    """Owns the slaves, connections, observers and the integer time (ns).

    Parameters
    ----------
    start_ns
        Start time in integer nanoseconds.
    algorithm
        A :class:`~orchestration.algorithm.FixedStepAlgorithm` (the algorithm knows the
        execution; the execution calls its ``setup``, ``initialize`` and ``do_step`` and reads
        its ``base_step_ns``).
    check_finite
        After each read of a slave's Real outputs, stop with a
        :class:`SimulationError` naming the first non-finite one (a diverging run).
    """

    algorithm: Any
    start_ns: int = 0
    check_finite: bool = True
    slaves: list[Any] = field(default_factory=list)
    decimation: list[int] = field(default_factory=list)
    links: list[_Link] = field(default_factory=list)
    observers: list[Any] = field(default_factory=list)
    start_values: list[dict[str, Any]] = field(default_factory=list)
    cpu_time: list[float] = field(default_factory=list)
    step_count: int = 0
    initialized: bool = False
    early_end: EarlyEnd | None = None
    """Set when an FMU asked to end the simulation (see :class:`EarlyEnd`); the run then steps no more."""
    signals: Signals | None = None
    """Signals noted during the run (:func:`orchestration.interrupts.held`): checked at every
    communication point, where a noted SIGINT or SIGTERM stops the run (:class:`Interrupted`)."""

    def __post_init__(self) -> None:
        self.bounds: list[tuple[int, int, Bound]] = []  # (slave, position among its Real outputs, bound)
        self._bound_specs: list[tuple[int, str, Bound]] = []
        self._exposed: list[dict[str, list[int]]] = []
        self.values: list[dict[str, list[Any]]] = []
        """Per slave and type, its exposed variables' latest values: lists made once and updated in
        place, so that the algorithm and the observers bind to them when the run starts."""
        self._readers: dict[int, list[tuple[str, tuple[int, ...], Callable[[], list[Any]]]]] = {}
        self._out_pos: list[dict[tuple[str, int], int]] = []
        self._index: dict[str, int] = {}
        self.stop_ns: int | None = None

    # -- building -------------------------------------------------------------
    def add_slave(self, slave: Any, decimation: int = 1) -> int:
        """Add a slave with a step multiple ``decimation`` (>= 1); returns its index."""
        if slave.name in self._index:
            raise SspError(f"duplicate slave name {slave.name!r}")
        if int(decimation) != decimation or decimation < 1:
            raise SspError(f"Component {slave.name!r}: step multiple {decimation} must be a positive integer")
        self._index[slave.name] = len(self.slaves)
        self.slaves.append(slave)
        self.decimation.append(int(decimation))
        self.start_values.append({})
        self.cpu_time.append(0.0)
        self._exposed.append({t: [] for t in VAR_TYPES})
        return self._index[slave.name]

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise SspError(f"no component named {name!r}") from None

    def variable(self, slave: str | int, var: str) -> VariableInfo:
        i = slave if isinstance(slave, int) else self.index(slave)
        try:
            return self.slaves[i].variables[var]
        except KeyError:
            names = self.slaves[i].variables
            raise SspError(f"Component {self.slaves[i].name!r} has no variable {var!r}"
                           f"{did_you_mean(var, names)}") from None

    def connect(self, src: str, src_var: str, dst: str, dst_var: str,
                transform: Callable[[Any], Any] | None = None, delayed: bool = False) -> None:
        """Connect output ``src.src_var`` to input ``dst.dst_var`` (types must agree).

        ``delayed`` (an ``mr:Delay`` connection) breaks an algebraic loop: the
        initial propagation leaves the input at its start value.
        """
        si, di = self.index(src), self.index(dst)
        sv, dv = self.variable(si, src_var), self.variable(di, dst_var)
        label = f"{src}.{src_var} -> {dst}.{dst_var}"
        if sv.type != dv.type:
            raise SspError(f"connection {label}: type mismatch {sv.type} -> {dv.type}")
        if dv.causality != "input":
            raise SspError(f"connection {label}: {dst}.{dst_var} has causality {dv.causality!r}, not input")
        if any(lk.dst == di and lk.dst_var.vr == dv.vr and lk.dst_var.type == dv.type for lk in self.links):
            raise SspError(f"connection {label}: {dst}.{dst_var} already has a source")
        self.links.append(_Link(si, sv, di, dv, transform, delayed))
        self.expose(si, [src_var])

    def add_bound(self, bound: Bound) -> None:
        """Stop the run (diverged) when ``bound.element.bound.variable`` leaves its bound."""
        i = self.index(bound.element)
        try:
            v = self.variable(i, bound.variable)
        except SspError as exc:
            raise SspError(f"{bound.location}: mr:Bound: {exc}") from None
        if v.type != "Real":
            raise SspError(f"{bound.location}: mr:Bound {bound.element}.{bound.variable}: only Real "
                           "variables "
                           f"can be bounded (it is {v.type})")
        self.expose(i, [bound.variable])
        self._bound_specs.append((i, bound.variable, bound))

    def set_start_value(self, slave: str, var: str, value: Any, where: str = "start value") -> None:
        """Set a variable before initialisation (a parameter binding or a start value)."""
        i = self.index(slave)
        variables = self.slaves[i].variables
        if var not in variables:
            settable = [n for n, x in variables.items() if settable_before_init(x)]
            raise SspError(f"{where}: Component {slave!r} has no variable {var!r}{did_you_mean(var, settable)}")
        v = variables[var]
        if not settable_before_init(v):
            raise SspError(f"{where}: {slave}.{var} (causality {v.causality}, variability {v.variability}, "
                           f"initial {v.initial}) cannot be set")
        self.start_values[i][var] = coerce(value, v.type, f"{where}: {slave}.{var}")

    def expose(self, slave: str | int, names: Iterable[str]) -> list[tuple[int, str, int]]:
        """Have the algorithm read these variables after each step of ``slave``.

        Returns handles ``(slave index, type, position)`` into :attr:`values`.
        Must be called before :meth:`initialize`.
        """
        if self.initialized:
            raise SimulationError("variables must be exposed before the execution is initialised")
        i = slave if isinstance(slave, int) else self.index(slave)
        handles = []
        for n in names:
            v = self.variable(i, n)
            lst = self._exposed[i][v.type]
            if v.vr not in lst:
                lst.append(v.vr)
            handles.append((i, v.type, lst.index(v.vr)))
        return handles

    # -- time -----------------------------------------------------------------
    @property
    def time_ns(self) -> int:
        return self.start_ns + self.step_count * self.algorithm.base_step_ns

    @property
    def time(self) -> float:
        """Current time (s), computed from integer ticks."""
        return self.time_ns / NS_PER_S

    # -- running --------------------------------------------------------------
    def initialize(self, stop_ns: int | None = None) -> None:
        for obs in self.observers:
            obs.attach(self)
        self._out_vrs = [{t: tuple(self._exposed[i][t]) for t in VAR_TYPES if self._exposed[i][t]}
                         for i in range(len(self.slaves))]
        self.values = [{t: [None] * len(v) for t, v in o.items()} for o in self._out_vrs]
        self.bounds = [(i, self._out_vrs[i]["Real"].index(self.variable(i, name).vr), b)
                       for i, name, b in self._bound_specs]
        self._bounds_of = [[(p, b) for j, p, b in self.bounds if j == i] for i in range(len(self.slaves))]
        self.stop_ns = stop_ns
        self.algorithm.setup(self)
        self.algorithm.initialize(self, stop_ns)
        self.initialized = True
        log.info("%d components initialised at t = %.9g s", len(self.slaves), self.time)
        for obs in self.observers:
            obs.record(self)

    def output_position(self, i: int, var: VariableInfo) -> int:
        """Where slave ``i``'s exposed variable ``var`` sits in ``values[i][var.type]``."""
        return self._out_vrs[i][var.type].index(var.vr)

    def read_outputs(self, i: int, at_ns: int | None = None) -> None:
        """Read the exposed variables of slave ``i`` (their time is ``at_ns``, default now)."""
        slave = self.slaves[i]
        vals = self.values[i]
        readers = self._readers.get(i)
        if readers is None:  # made at the first read, once the slave is instantiated
            readers = self._readers[i] = [(typ, vrs, _reader(slave, typ, vrs)) for typ, vrs in self._out_vrs[i].items()]
        for typ, vrs, read in readers:
            vals[typ][:] = got = read()
            if typ == "Real" and self.check_finite and not math.isfinite(sum(got)):
                bad = next(k for k, x in enumerate(got) if not math.isfinite(x))
                name = next(v.name for v in slave.variables.values() if v.type == "Real" and v.vr == vrs[bad])
                t = (self.time_ns if at_ns is None else at_ns) / NS_PER_S
                raise SimulationError(f"Component {slave.name!r}: variable {name!r} is {got[bad]} at "
                                      f"t = {t:.9g} s (diverged)")
        if self.bounds:
            for pos, b in self._bounds_of[i]:
                x = vals["Real"][pos]
                side = b.violated_by(x)
                if side is not None:
                    t = (self.time_ns if at_ns is None else at_ns) / NS_PER_S
                    limit = b.min if side == "min" else b.max
                    raise SimulationError(
                        f"Component {slave.name!r}: variable {b.variable!r} = {x:.6g} is "
                        f"{'below' if side == 'min' else 'above'} its bound {side} = {limit:g} at "
                        f"t = {t:.9g} s (diverged; envelope declared at {b.location})")

    def step(self) -> bool:
        """Advance one base step; False (nothing recorded) if an FMU asked to end the simulation in it.

        The run then ends at the step's start, the last communication point every FMU
        completed: :attr:`early_end` says so, and a later call refuses to step.
        """
        if self.early_end is not None:
            raise SimulationError(f"the run {self.early_end}; it cannot step on")
        try:
            self.algorithm.do_step(self)
        except EndRequested as req:
            self.early_end = EarlyEnd(self.time, req.component, req.last_successful_time)
            log.info("%s", self.early_end)
            return False
        self.step_count += 1  # the execution owns time: the algorithm stepped the slaves from it
        for obs in self.observers:
            obs.record(self)
        return True

    def simulate_until(self, stop_ns: int, progress: Callable[[int], None] | None = None) -> None:
        """Step until ``time_ns == stop_ns`` (a whole number of base steps ahead) or an FMU ends the run."""
        h = self.algorithm.base_step_ns
        remaining = stop_ns - self.time_ns
        if remaining < 0 or remaining % h:
            raise SimulationError(f"stop time {stop_ns / NS_PER_S} s is not a whole number of base steps "
                                  f"({h / NS_PER_S} s) after t = {self.time} s")
        if self.stop_ns is not None and stop_ns > self.stop_ns:
            raise SimulationError(f"cannot simulate until t = {stop_ns / NS_PER_S:.9g} s: past the stop time "
                                  f"{self.stop_ns / NS_PER_S:.9g} s given to fmi2SetupExperiment")
        for _ in range(remaining // h):
            if self.signals is not None and self.signals.received is not None:
                raise Interrupted(self.signals.received, self.time)
            if not self.step():
                return
            if progress is not None:
                progress(self.step_count)

    def terminate(self, error: BaseException | None = None) -> None:
        """Tell observers, then terminate and free every slave (errors while freeing are logged).

        Each slave is terminated where FMI 2.0 allows it (see :meth:`FmuSlave.terminate`:
        not before initialisation ends, not after ``fmi2Error`` or ``fmi2Fatal``) and
        freed, except an instance that returned ``fmi2Fatal`` (see :meth:`FmuSlave.free`).
        """
        for obs in self.observers:
            try:
                obs.finish(self, error)
            except Exception:  # an observer must not hide the run's own error
                log.exception("observer failed while finishing")
        for slave in self.slaves:
            try:
                slave.terminate()  # each slave knows whether FMI still allows fmi2Terminate
            except Exception:
                if error is None:
                    raise
                log.warning("terminating %s after the run failed also failed", slave.name, exc_info=True)
            finally:
                try:
                    slave.free()
                except Exception:
                    log.exception("freeing %s failed", slave.name)
