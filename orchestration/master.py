"""Fixed-step co-simulation master over fmpy, in libcosim's separation.

Failures (see also :meth:`Execution.terminate`): an FMI status above Warning,
a non-finite Real output or an output outside its ``mr:Bound`` ends the run
with a :class:`~orchestration.errors.SimulationError` naming the component, the
function or variable and the time; the observers are told first, so the
rows recorded so far are kept.

FMI 2.0 statuses of ``fmi2DoStep`` (sections 2.1.3 and 4.2.3):

- ``fmi2Warning``: logged (component, function, time); the run goes on.
- ``fmi2Discard`` with ``fmi2GetBooleanStatus(fmi2Terminated)`` true: the FMU asks
  to end the simulation.  The run ends normally at the grid point the step
  started from, the last communication point every FMU completed (nothing
  later is recorded); :attr:`Execution.early_end` says when and at whose request,
  with the FMU's ``fmi2LastSuccessfulTime``.
- ``fmi2Discard`` otherwise: an error (this master does not retry a step).
- ``fmi2Pending`` (an asynchronous step): refused; the step is cancelled
  (``fmi2CancelStep``) and the instance freed.

Steps land on the grid exactly: the step ``h`` handed to an FMU at ``t`` is the
one for which ``fl(t + h)`` is the master's next grid time for that FMU (its
step multiple's next point, the last one the stop time given to
``fmi2SetupExperiment``); see :mod:`microraptor.timegrid`, shared with
:class:`microraptor.closed_loop.ReferenceLoop`.  ``fmi2SetupExperiment`` gets the
tolerance of the FMU's own ``DefaultExperiment`` when it declares one.

- **Slave adapter** (:class:`FmuSlave`): one FMI 2.0 Co-Simulation instance
  through ``fmpy.fmi2.FMU2Slave``, with batched get/set on preallocated ctypes
  buffers and every FMI status checked (errors name component, function,
  variable where it can be found, and time).  Anything with the same methods
  (see :class:`Slave`) can stand in for it, e.g. a mock slave in the tests.
- **Execution** (:class:`Execution`): owns the slaves, their connections, the
  observers and the time, kept as integer nanoseconds (``t = t0 + n * h``,
  never accumulated as floats).
- **Algorithm** (:class:`FixedStepAlgorithm`): fixed base step ``h`` and a
  step multiple (decimation) ``d_i`` per slave; slave ``i`` steps at base steps
  ``n`` with ``n % d_i == 0`` over ``d_i * h`` (a last step that would pass the
  stop time is cut at it).

Call order of :class:`FixedStepAlgorithm`
------------------------------------------
``initialize``
    1. each slave, in execution order: start values (parameter bindings and
       start values; only variables with initial exact/approx or causality
       input), ``fmi2SetupExperiment``, ``fmi2EnterInitializationMode``;
    2. initial outputs propagated: all outputs are read once, then, in as
       many passes as there are slaves, each pass, in order, sets a slave's
       connected inputs from its sources' current outputs and reads its outputs back (this reaches the fixed
       point of any acyclic chain of direct feed-through);
    3. ``fmi2ExitInitializationMode`` on each slave, then all outputs read: these
       are the outputs at ``t0`` that the first step uses; observers record ``t0``.
``do_step`` (base step ``n``, ``t = t0 + n h``)
    - ``gauss-seidel``: for each slave in order with ``n % d_i == 0``: set its
      inputs from the latest outputs, ``fmi2DoStep(t, h_i)`` with ``fl(t + h_i)``
      the grid time ``t0 + (n + d_i) h``, read its outputs, so later slaves in the
      order see them in the same step;
    - ``jacobi``: the inputs of every due slave are set from the outputs
      published at ``t``, then every due slave steps; outputs are published
      when a slave's step ends (at ``n + 1`` with ``(n + 1) % d_i == 0``, or at
      the stop time).
    Observers record after each base step.

The controller/allocator double meeting (docs/readings.md)
---------------------------------------------------
The controller and the allocator exchange signals both ways in one step (stage
1 feeds the inner loops, which feed stage 2).  This master does not iterate:
it runs the fixed Gauss-Seidel order scenario, controller, allocator, plant
(the ``mr:ExecutionOrder`` annotation of the SSD, or the order of its
elements), so the controller reads ``alpha_c, beta_c, mu_c`` from the
allocator's previous step (a one-step delay on these three signals) while the
allocator reads the controller's ``Vdot_des, ..., l_c, m_c, n_c`` of the same
step.  Under Jacobi every connection has that one-step delay.
"""

from __future__ import annotations

import atexit
import collections
import ctypes
import logging
import math
import shutil
import tempfile
import time as _time
import weakref
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from microraptor.timegrid import communication_step
from orchestration.errors import SimulationError, SspError

from .input_files import extract_archive, open_archive, read_document, read_member
from .interrupts import Interrupted, Signals
from .names import file_stem
from .ssp import (
    NS_PER_S,
    Bound,
    ParameterValue,
    SystemStructure,
    did_you_mean,
    refuse_doctype,
    seconds_to_ns,
    secure_parser,
)

log = logging.getLogger(__name__)

FMI2_INTEGER_MIN, FMI2_INTEGER_MAX = -(2**31), 2**31 - 1
FMI_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
FMI2_LAST_SUCCESSFUL_TIME = 2
FMI2_TERMINATED = 3
SCHEDULES = ("gauss-seidel", "jacobi")
VAR_TYPES = ("Real", "Integer", "Boolean", "String")


# --------------------------------------------------------------------------- slaves
@dataclass(frozen=True)
class VariableInfo:
    """A model variable: FMI name, value reference, base type and attributes."""

    name: str
    vr: int
    type: str
    causality: str = "local"
    variability: str = "continuous"
    initial: str | None = None
    start: Any = None
    unit: str | None = None
    description: str | None = None


def variables_of(md: Any) -> dict[str, VariableInfo]:
    """Name -> :class:`VariableInfo` of every model variable of an fmpy model description.

    Enumerations are Integers for the master; ``unit`` is the variable's own or its declared type's.
    """
    out: dict[str, VariableInfo] = {}
    for v in md.modelVariables:
        unit = v.unit or (getattr(v.declaredType, "unit", None) if v.declaredType is not None else None)
        out[v.name] = VariableInfo(v.name, v.valueReference, "Integer" if v.type == "Enumeration" else v.type,
                                   v.causality, v.variability, v.initial, v.start, unit, v.description)
    return out


def read_variables(path: Path, where: str) -> dict[str, VariableInfo]:
    """The variables of the FMU at ``path`` (file or extracted folder), read securely; no FMU code runs.

    Raises
    ------
    SspError
        Not an FMU, a hostile or unreadable model description, or not FMI 2.0 Co-Simulation;
        the message starts with ``where``.
    """
    from fmpy import read_model_description

    inspect_fmu_archive(path, where)
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises plain exceptions for bad archives/XML
        raise SspError(f"{where}: cannot read the FMU {path}: {exc}") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise SspError(f"{where}: {path} is not an FMI 2.0 Co-Simulation FMU")
    return variables_of(md)


class EndRequested(Exception):
    """Raised by a slave's ``do_step``: the FMU asks to end the simulation (FMI 2.0 section 4.2.3).

    ``fmi2DoStep`` returned ``fmi2Discard`` and ``fmi2GetBooleanStatus(fmi2Terminated)`` is true.
    Not an error: :meth:`Execution.step` ends the run and records an :class:`EarlyEnd`.

    Parameters
    ----------
    component
        The slave's name.
    step_start
        Communication point of the discarded step (s).
    last_successful_time
        The FMU's ``fmi2LastSuccessfulTime`` (s), None if it gave none.
    """

    def __init__(self, component: str, step_start: float, last_successful_time: float | None) -> None:
        super().__init__(f"Component {component!r} asks to end the simulation (fmi2Terminated) in its step "
                         f"from t = {step_start:.9g} s")
        self.component = component
        self.step_start = step_start
        self.last_successful_time = last_successful_time


@dataclass(frozen=True)
class EarlyEnd:
    """A run that ended before its stop time because an FMU asked it to (``fmi2Terminated``).

    ``time`` (s) is where the run ended: the grid point the requesting FMU's step started
    from, the last communication point every FMU completed, and the time of the last
    recorded row.  ``last_successful_time`` (s) is what the FMU reported
    (``fmi2LastSuccessfulTime``), None if it reported nothing.
    """

    time: float
    component: str
    last_successful_time: float | None = None

    @property
    def status(self) -> str:
        """One short line for a table cell: ``ended early at t = 0.5 s at the request of 'C'``."""
        return f"ended early at t = {self.time:.9g} s at the request of {self.component!r}"

    def __str__(self) -> str:
        last = ("" if self.last_successful_time is None
                else f"; its last successful time {self.last_successful_time:.9g} s")
        return (f"ended early at t = {self.time:.9g} s: Component {self.component!r} asked to end the "
                f"simulation (fmi2Terminated{last})")


class Slave(Protocol):
    """What the algorithm needs of a slave (an FMU instance, or a mock in tests).

    ``do_step`` raises :class:`EndRequested` when the FMU asks to end the simulation, and
    :class:`~orchestration.errors.SimulationError` when the step failed.
    """

    name: str
    variables: Mapping[str, VariableInfo]

    def setup(self, start_time: float, stop_time: float | None) -> None: ...

    def enter_initialization(self) -> None: ...

    def exit_initialization(self) -> None: ...

    def get(self, type: str, vrs: tuple[int, ...]) -> list[Any]: ...

    def set(self, type: str, vrs: tuple[int, ...], values: Sequence[Any]) -> None: ...

    def do_step(self, t: float, h: float) -> None: ...

    def terminate(self) -> None: ...

    def free(self) -> None: ...


def settable_before_init(v: VariableInfo) -> bool:
    """FMI 2.0: settable after instantiation: not constant, and initial exact/approx or an input."""
    return v.variability != "constant" and (v.initial in ("exact", "approx") or v.causality == "input")


def coerce(value: Any, typ: str, where: str) -> Any:
    """Convert a parameter/start value to the FMI base type ``typ``; raise naming ``where``.

    A Real must be finite and an Integer must fit ``fmi2Integer``, a C ``int`` (FMI 2.0
    section 2.1.2): a value beyond it would wrap silently in the FMU's call.
    """
    converted = _converted(value, typ)
    if converted is None:
        raise SspError(f"{where}: value {value!r} does not fit the variable's type {typ}")
    if typ == "Real" and not math.isfinite(converted):
        raise SspError(f"{where}: value {value!r} is not a finite Real")
    if typ == "Integer" and not FMI2_INTEGER_MIN <= converted <= FMI2_INTEGER_MAX:
        raise SspError(f"{where}: value {value!r} is outside the range of an FMI 2.0 Integer "
                       f"({FMI2_INTEGER_MIN} .. {FMI2_INTEGER_MAX})")
    return converted


def _converted(value: Any, typ: str) -> Any:
    """``value`` as the Python value of FMI type ``typ``, or None where it is not one."""
    try:
        if typ == "Real":
            return None if isinstance(value, str) else float(value)
        if typ == "Integer":
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                return None
            return int(value)
        if typ == "Boolean":
            if isinstance(value, bool):
                return value
            if isinstance(value, (int, float)) and value in (0, 1):
                return bool(value)
            return None
        if typ == "String":
            return str(value)
    except (TypeError, ValueError, OverflowError):
        pass
    return None


def inspect_fmu_archive(path: Path, where: str) -> None:
    """Refuse an FMU file that is not a zip, has no ``modelDescription.xml`` or a hostile one.

    The archive is checked from its central directory (:mod:`orchestration.input_files`:
    size, members, ratio, duplicate names) and the model description is parsed with the
    secure parser of :mod:`orchestration.ssp` (no DTD, no entities, no network) before
    fmpy reads it, so neither a decompression bomb nor an entity-expansion bomb is ever
    expanded.  ``where`` prefixes the message.

    Raises
    ------
    SspError
        Naming ``where`` and the file.
    """
    from lxml import etree

    if path.is_dir():
        md_path = path / "modelDescription.xml"
        if not md_path.exists():
            raise SspError(f"{where}: {path} has no modelDescription.xml")
        data = _named(where, lambda: read_document(md_path, "modelDescription.xml"))
    else:
        def read() -> bytes:
            with open_archive(path, "FMU") as zf:
                if "modelDescription.xml" not in zf.NameToInfo:
                    raise SspError(f"{path} is not an FMU (no modelDescription.xml at its root)")
                return read_member(zf, "modelDescription.xml", path)

        data = _named(where, read)
    refuse_doctype(data, f"{where}: {path}: modelDescription.xml")
    try:
        doc = etree.fromstring(data, secure_parser()).getroottree()
    except etree.XMLSyntaxError as exc:
        raise SspError(f"{where}: {path}: modelDescription.xml:{exc.lineno}: not well-formed XML: "
                       f"{exc.msg}") from None
    if doc.docinfo.doctype:
        raise SspError(f"{where}: {path}: modelDescription.xml: a DOCTYPE declaration is not allowed")


def _named(where: str, read: Callable[[], bytes]) -> bytes:
    """``read()``, its refusal prefixed with ``where`` (the component the file belongs to)."""
    try:
        return read()
    except SspError as exc:
        raise SspError(f"{where}: {exc}") from None


def feedthrough_of(md: Any) -> dict[str, tuple[str, ...] | None]:
    """Output name -> the inputs it depends on directly (``None``: all inputs, FMI 2.0 default)."""
    out: dict[str, tuple[str, ...] | None] = {}
    for u in md.outputs or ():
        if u.variable is None:
            continue
        deps = u.dependencies
        out[u.variable.name] = None if deps is None else tuple(
            d.name for d in deps if d.causality == "input")
    for v in md.modelVariables:
        if v.causality == "output" and v.name not in out:
            out[v.name] = None
    return out


_ABANDONED: list[Any] = []
"""Instances that returned fmi2Fatal: never called again, never unloaded (see :meth:`FmuSlave.free`)."""
_ABANDONED_DIRS: list[str] = []
"""Their extraction folders, removed when the process ends (see :func:`_remove_abandoned_dirs`)."""


def _remove_abandoned_dirs() -> None:
    """At exit: delete the extraction folders of abandoned instances.

    Their libraries stay loaded to the end, and a loaded library's file can be unlinked
    (POSIX); where it cannot (Windows), the folder is left (ignore_errors).
    """
    while _ABANDONED_DIRS:
        shutil.rmtree(_ABANDONED_DIRS.pop(), ignore_errors=True)


atexit.register(_remove_abandoned_dirs)
_LIVE_SLAVES: weakref.WeakValueDictionary[str, Any] = weakref.WeakValueDictionary()
_SHARED_LOGGER: Any = None


def _dispatch_message(component: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
    name = instance.decode("utf-8", "replace") if instance else ""
    slave = _LIVE_SLAVES.get(name)
    text = message.decode("utf-8", "replace") if message else ""
    if slave is not None:
        slave._on_message(status, text)
    else:
        log.warning("%s (no live instance of that name): [%s] %s", name, status, text)


def _shared_logger() -> Any:
    """The one FMI logger callback of this process, routing each message by its instance name.

    fmpy's ``addLoggerProxy`` (which formats the printf-style arguments that
    ctypes cannot pass) keeps one target for the whole process, so a callback
    per instance would send every instance's messages to the last one
    registered, and would crash once that instance's callback was freed.
    """
    global _SHARED_LOGGER
    if _SHARED_LOGGER is None:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE

        _SHARED_LOGGER = fmi2CallbackLoggerTYPE(_dispatch_message)
    return _SHARED_LOGGER


_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int,
          "String": ctypes.c_char_p}

MAX_REASON_CHARS = 400
"""Longest FMU message quoted in an error line (characters)."""


def _from_pythonfmu(text: str) -> bool:
    """pythonfmu's own message for a Python exception that reached it (the FMU's reason, if any, came before).

    It reads ``Fatal py exception encountered: [doStep] PyObject_CallMethod`` and, on the next line, the
    exception, or ``unknown error`` when pythonfmu had lost it.
    """
    return text.lstrip().startswith("Fatal py exception encountered")


def _quoted(text: str, first_line: bool) -> str:
    """An FMU message for an error line: its first line (a traceback may follow), or all of it on one line."""
    if first_line:
        text = next((ln for ln in text.splitlines() if ln.strip()), "")
    text = " ".join(text.split())
    return text if len(text) <= MAX_REASON_CHARS else text[:MAX_REASON_CHARS - 3] + "..."


def _default_tolerance(md: Any, where: str) -> float | None:
    """The ``tolerance`` of the model description's DefaultExperiment (None if it declares none)."""
    de = getattr(md, "defaultExperiment", None)
    raw = getattr(de, "tolerance", None) if de is not None else None
    if raw is None:
        return None
    try:
        tol = float(raw)
    except (TypeError, ValueError):
        tol = math.nan
    if not (math.isfinite(tol) and tol > 0.0):
        log.warning("%s: DefaultExperiment tolerance %r is not a positive number; fmi2SetupExperiment is "
                    "given none", where, raw)
        return None
    return tol


class FmuSlave:
    """One FMI 2.0 Co-Simulation FMU instance through fmpy.

    Parameters
    ----------
    name
        Instance name (the SSD element name); used in every error message.
    fmu_path
        The ``.fmu`` file (or an already extracted folder).
    unzip_dir
        Where to extract (default: a temporary folder removed by :meth:`free`).
    logging_on
        Pass ``loggingOn`` to the FMU.
    """

    def __init__(self, name: str, fmu_path: str | Path, *, unzip_dir: str | Path | None = None,
                 logging_on: bool = True) -> None:
        from fmpy import read_model_description

        self.name = name
        self.path = Path(fmu_path)
        self.time = 0.0
        self.log_tail: collections.deque[str] = collections.deque(maxlen=20)
        self._messages = 0
        self._errors: collections.deque[tuple[int, str, str]] = collections.deque(maxlen=20)
        """Error and Fatal messages since the FMU last completed a step or its initialisation:
        (number of the message, status label, text)."""
        self.failed_status: int | None = None
        """FMI status of the call that failed (2 Discard, 3 Error, 4 Fatal, 5 Pending), None while healthy."""
        inspect_fmu_archive(self.path, f"Component {name!r}")
        try:
            md = read_model_description(str(self.path), validate=False)
        except Exception as exc:  # fmpy raises plain exceptions for bad archives/XML
            raise SspError(f"Component {name!r}: cannot read the FMU {self.path}: {exc}") from exc
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            raise SspError(f"Component {name!r}: {self.path} is not an FMI 2.0 Co-Simulation FMU")
        self.model_description = md
        self.variables: dict[str, VariableInfo] = variables_of(md)
        self.feedthrough = feedthrough_of(md)
        self.tolerance = _default_tolerance(md, f"Component {name!r}: {self.path}")
        """The tolerance of the FMU's DefaultExperiment, passed to fmi2SetupExperiment (None: not defined)."""
        self._tmp: str | None = None
        self._fmu: Any = None
        self._state = "loaded"
        if self.path.is_dir():
            unzip = str(self.path)
        else:
            if unzip_dir is None:  # the folder's name is derived: an element may be called anything
                self._tmp = tempfile.mkdtemp(prefix=f"fmu_{file_stem(name)}_")
                unzip_dir = self._tmp
            try:
                unzip = str(extract_archive(self.path, unzip_dir, "FMU"))
            except SspError as exc:
                self.free()
                raise SspError(f"Component {name!r}: cannot extract the FMU: {exc}") from None
        self._unzip = unzip
        self._logging_on = logging_on
        self._fmu: Any = None
        self._c: Any = None
        self._cache: dict[tuple[str, tuple[int, ...], str], Any] = {}
        self._state = "loaded"

    # -- FMI plumbing ---------------------------------------------------------
    def _on_message(self, status: int, text: str) -> None:
        label = FMI_STATUS[status] if 0 <= status < len(FMI_STATUS) else str(status)
        self.log_tail.append(f"[{label}] {text}")
        self._messages += 1
        if status >= 3:
            self._errors.append((self._messages, label, text))
        (log.warning if status >= 1 else log.debug)("%s: [%s] %s", self.name, label, text)

    def _reason(self) -> str:
        """The FMU's own account of a failure, for the error line: ``"; last FMU ...: [Error] ..."``.

        The FMU's last Error or Fatal message since it last completed a step or its initialisation
        (its first line: a traceback may follow), so a value that the FMU refused, naming it, when
        it was set is still the reason when a later call fails.  pythonfmu's own "Fatal py exception
        encountered: ..." (logged after the FMU's reason, and "unknown error" when pythonfmu lost the
        exception) is quoted only when the FMU logged no error itself; without either, the last
        message of any level.  "last FMU message" when the one quoted is the last the FMU logged,
        "last FMU error" when messages of a lower level or pythonfmu's came after it.
        """
        own = [e for e in self._errors if not _from_pythonfmu(e[2])]
        if own or self._errors:
            number, label, text = own[-1] if own else self._errors[-1]
            which = "message" if number == self._messages else "error"
            return f"; last FMU {which}: [{label}] {_quoted(text, first_line=bool(own))}"
        return f"; last FMU message: {self.log_tail[-1]}" if self.log_tail else ""

    def _fail(self, function: str, status: int, detail: str = "") -> None:
        self.failed_status = status
        label = FMI_STATUS[status] if 0 <= status < len(FMI_STATUS) else f"illegal status {status}"
        raise SimulationError(
            f"Component {self.name!r}: {function} returned {label}{detail} at t = {self.time:.9g} s"
            f"{self._reason()}"
        )

    def _check(self, function: str, status: int) -> None:
        if status == 1:
            log.warning("%s: %s returned Warning at t = %.9g s", self.name, function, self.time)
        elif status != 0:
            self._fail(function, status)

    def setup(self, start_time: float, stop_time: float | None) -> None:
        """Instantiate and call ``fmi2SetupExperiment`` (start values must be set in between: see
        :meth:`instantiate`)."""
        if self._state == "loaded":
            self.instantiate()
        self.time = start_time
        status = self._fmu.setupExperiment(tolerance=self.tolerance, startTime=start_time, stopTime=stop_time)
        self._check("fmi2SetupExperiment", status)

    def instantiate(self) -> None:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
        )

        md = self.model_description
        try:
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzip,
                                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=self.name)
        except Exception as exc:
            raise SimulationError(f"Component {self.name!r}: cannot load the FMU binary: {exc}") from exc
        cb = fmi2CallbackFunctions()
        cb.logger = _shared_logger()
        _LIVE_SLAVES[self.name] = self
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(cb))
        except Exception:  # the proxy formats varargs; without it messages arrive unformatted
            pass
        self._callbacks = cb
        try:
            self._fmu.instantiate(callbacks=cb, loggingOn=self._logging_on)
        except Exception as exc:
            raise SimulationError(f"Component {self.name!r}: fmi2Instantiate failed{self._reason()}") from exc
        self._c = self._fmu.component
        self._fns = self._fmu._functions
        self._state = "instantiated"

    def enter_initialization(self) -> None:
        self._check("fmi2EnterInitializationMode", self._fns["fmi2EnterInitializationMode"](self._c))

    def exit_initialization(self) -> None:
        self._check("fmi2ExitInitializationMode", self._fns["fmi2ExitInitializationMode"](self._c))
        self._state = "stepping"
        self._errors.clear()

    def _buffers(self, typ: str, vrs: tuple[int, ...], direction: str) -> Any:
        key = (typ, vrs, direction)
        entry = self._cache.get(key)
        if entry is None:
            n = len(vrs)
            fname = f"fmi2{direction}{typ}"
            entry = ((ctypes.c_uint * n)(*vrs), n, (_CTYPE[typ] * n)(), self._fns[fname], fname)
            self._cache[key] = entry
        return entry

    def get(self, typ: str, vrs: tuple[int, ...]) -> list[Any]:
        vr_arr, n, buf, fn, fname = self._buffers(typ, vrs, "Get")
        status = fn(self._c, vr_arr, n, buf)
        if status:
            if status != 1:
                self._fail(fname, status, f" for {self._names(vrs, typ)}")
            self._check(fname, status)
        if typ == "Real" or typ == "Integer":
            return buf[:]
        if typ == "Boolean":
            return [v != 0 for v in buf]
        return [(v or b"").decode("utf-8") for v in buf]

    def set(self, typ: str, vrs: tuple[int, ...], values: Sequence[Any]) -> None:
        vr_arr, n, buf, fn, fname = self._buffers(typ, vrs, "Set")
        if typ == "Real" or typ == "Integer":
            buf[:] = values
        elif typ == "Boolean":
            buf[:] = [1 if v else 0 for v in values]
        else:
            buf[:] = [str(v).encode("utf-8") for v in values]
        status = fn(self._c, vr_arr, n, buf)
        if status:
            if status != 1:
                self._fail(fname, status, f" for {self._culprit(typ, vrs, values)}")
            self._check(fname, status)

    def _names(self, vrs: Iterable[int], typ: str) -> str:
        by_vr = {(v.type, v.vr): v.name for v in self.variables.values()}
        return ", ".join(by_vr.get((typ, vr), f"vr {vr}") for vr in vrs)

    def _culprit(self, typ: str, vrs: tuple[int, ...], values: Sequence[Any]) -> str:
        """Find which variable a failed batched set refused, by setting them one at a time."""
        fn = self._fns[f"fmi2Set{typ}"]
        for vr, v in zip(vrs, values, strict=False):
            one = (_CTYPE[typ] * 1)()
            one[0] = (1 if v else 0) if typ == "Boolean" else (str(v).encode() if typ == "String" else v)
            if fn(self._c, (ctypes.c_uint * 1)(vr), 1, one) > 1:
                return f"{self._names([vr], typ)} = {v!r}"
        return self._names(vrs, typ)

    def do_step(self, t: float, h: float) -> None:
        """``fmi2DoStep(t, h)``; see the module docstring for what each status does.

        Raises
        ------
        EndRequested
            ``fmi2Discard`` with ``fmi2Terminated`` true: the FMU asks to end the simulation.
        SimulationError
            Any other status above Warning (``fmi2Pending``: the step is cancelled first).
        """
        self.time = t
        status = self._fns["fmi2DoStep"](self._c, t, h, 1)
        if status:
            if status == 2 and self._status_true(FMI2_TERMINATED):
                self._errors.clear()
                raise EndRequested(self.name, t, self._real_status(FMI2_LAST_SUCCESSFUL_TIME))
            if status == 5:
                self._fns["fmi2CancelStep"](self._c)
                self._fail("fmi2DoStep", status, f" (step {t:.9g} s + {h:.9g} s: an asynchronous step, which "
                                                 "this master does not support; cancelled)")
            if status != 1:
                self._fail("fmi2DoStep", status, f" (step {t:.9g} s + {h:.9g} s)")
            self._check("fmi2DoStep", status)
        if self._errors:
            self._errors.clear()
        self.time = t + h

    def _status_true(self, kind: int) -> bool:
        """``fmi2GetBooleanStatus(kind)``; false when the FMU cannot tell (any status but OK)."""
        value = ctypes.c_int(0)
        return self._fns["fmi2GetBooleanStatus"](self._c, kind, ctypes.byref(value)) == 0 and bool(value.value)

    def _real_status(self, kind: int) -> float | None:
        """``fmi2GetRealStatus(kind)``, None when the FMU cannot tell (any status but OK)."""
        value = ctypes.c_double(math.nan)
        if self._fns["fmi2GetRealStatus"](self._c, kind, ctypes.byref(value)) != 0:
            return None
        return value.value if math.isfinite(value.value) else None

    def terminate(self) -> None:
        """``fmi2Terminate``, where FMI 2.0 allows it: once initialised, and not after Error or Fatal.

        After ``fmi2Error`` or ``fmi2Fatal`` FMI 2.0 allows no call but
        ``fmi2FreeInstance`` (Error: also ``fmi2Reset``); after ``fmi2Discard``
        of a step, ``fmi2Terminate`` is allowed.  Before initialisation ends,
        only ``fmi2FreeInstance`` is; after a cancelled asynchronous step
        (``fmi2Pending``) the instance is only freed.
        """
        if self.failed_status in (3, 4, 5):
            return
        if self._state == "stepping":
            status = self._fns["fmi2Terminate"](self._c)
            self._state = "terminated"
            self._check("fmi2Terminate", status)

    def free(self) -> None:
        """``fmi2FreeInstance`` and unload the library; after ``fmi2Fatal``, neither.

        FMI 2.0 allows no call at all on an instance that returned ``fmi2Fatal``
        (pythonfmu, for one, has already destroyed it, and freeing it again
        crashes the host at exit), so that instance and its library are kept
        loaded, untouched, until the process ends.  Each instance has its own
        extracted copy of the library, so the other instances are unaffected.
        """
        if self.failed_status == 4 and self._fmu is not None:
            _ABANDONED.append(self._fmu)
            if self._tmp is not None:
                _ABANDONED_DIRS.append(self._tmp)
                self._tmp = None
            self._fmu = None
            self._state = "abandoned"
            log.warning("%s: returned fmi2Fatal; the instance is abandoned, not freed (FMI 2.0)", self.name)
            return
        if self._fmu is not None and self._state != "freed":
            try:
                self._fmu.freeInstance()
            finally:
                self._state = "freed"
                self._fmu = None
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None


# --------------------------------------------------------------------------- execution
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
        A :class:`FixedStepAlgorithm`.
    check_finite
        After each read of a slave's Real outputs, stop with a
        :class:`SimulationError` naming the first non-finite one (a diverging run).
    """

    algorithm: FixedStepAlgorithm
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

    def read_outputs(self, i: int, at_ns: int | None = None) -> None:
        """Read the exposed variables of slave ``i`` (their time is ``at_ns``, default now)."""
        slave = self.slaves[i]
        vals = self.values[i]
        for typ, vrs in self._out_vrs[i].items():
            vals[typ] = got = slave.get(typ, vrs)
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


@dataclass
class FixedStepAlgorithm:
    """Fixed base step (integer ns), Gauss-Seidel or Jacobi; see the module docstring for the call order.

    Parameters
    ----------
    base_step_ns
        Base communication step (ns).
    schedule
        ``"gauss-seidel"`` or ``"jacobi"``.
    order
        Gauss-Seidel order by slave name (default: the order slaves were added).
    """

    base_step_ns: int
    schedule: str = "gauss-seidel"
    order: Sequence[str] | None = None

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise SspError(f"unknown algorithm {self.schedule!r} (use {' or '.join(SCHEDULES)})")
        if int(self.base_step_ns) != self.base_step_ns or self.base_step_ns <= 0:
            raise SspError(f"base step {self.base_step_ns} ns must be a positive integer")

    def setup(self, ex: Execution) -> None:
        n = len(ex.slaves)
        self._order = [ex.index(s) for s in self.order] if self.order else list(range(n))
        if sorted(self._order) != list(range(n)):
            raise SspError("the execution order must name every component exactly once")
        # per destination slave and type: vrs tuple and (src slave, type, position, transform)
        self._plans = self._make_plans(ex, ex.links)
        self._init_plans = self._make_plans(ex, [lk for lk in ex.links if not lk.delayed])
        # per slave and type: the input values last set while stepping (an FMU keeps the value of
        # an input until it is set again, so an unchanged batch is not sent again)
        self._sent: list[dict[str, list[Any]]] = [{} for _ in range(n)]
        self._stop_ns: int | None = None
        self._uniform = all(d == 1 for d in ex.decimation)
        self._ends = [ex.start_ns] * n  # Jacobi: where each slave's step in progress ends (ns)

    @staticmethod
    def _make_plans(ex: Execution, links: Sequence[_Link]) -> list[Any]:
        """Per destination slave and type: input vrs and their sources (slave, type, position, transform)."""
        plans: list[dict[str, tuple[list[int], list[tuple[int, str, int, Any]]]]] = [{} for _ in ex.slaves]
        for lk in links:
            pos = ex._out_vrs[lk.src][lk.src_var.type].index(lk.src_var.vr)
            vrs, srcs = plans[lk.dst].setdefault(lk.dst_var.type, ([], []))
            vrs.append(lk.dst_var.vr)
            srcs.append((lk.src, lk.src_var.type, pos, lk.transform))
        return [{t: (tuple(v), s) for t, (v, s) in p.items()} for p in plans]

    def _check_last_steps(self, ex: Execution, stop_ns: int) -> None:
        """Refuse a stop time inside the step of an FMU that cannot shorten its last step.

        A slave whose step multiple does not divide the run ends with a step cut at the stop
        time (FMI 2.0 section 2.1.6: no FMU computes past it), which needs
        ``canHandleVariableCommunicationStepSize``.
        """
        for i in self._order:
            span = ex.decimation[i] * self.base_step_ns
            if (stop_ns - ex.start_ns) % span == 0:
                continue
            md = getattr(ex.slaves[i], "model_description", None)
            cs = getattr(md, "coSimulation", None)
            if cs is not None and not cs.canHandleVariableCommunicationStepSize:
                raise SspError(
                    f"Component {ex.slaves[i].name!r}: stop time {stop_ns / NS_PER_S:.9g} s is not a whole number "
                    f"of its steps of {span / NS_PER_S:.9g} s from t = {ex.start_ns / NS_PER_S:.9g} s, and its FMU "
                    "cannot shorten the last one (canHandleVariableCommunicationStepSize is false)")

    def _set_inputs(self, ex: Execution, i: int, plans: Any = None) -> None:
        """Set slave ``i``'s connected inputs from the current outputs.

        While stepping (no ``plans``), a batch equal to the one last set is skipped: the FMU
        still holds it.
        """
        values = ex.values
        slave = ex.slaves[i]
        sent = self._sent[i] if plans is None else None
        for typ, (vrs, srcs) in (plans or self._plans)[i].items():
            vals = [values[s][t][p] if tf is None else tf(values[s][t][p]) for s, t, p, tf in srcs]
            if sent is not None:
                if sent.get(typ) == vals:
                    continue
                sent.pop(typ, None)  # a refused set leaves nothing to compare with
            slave.set(typ, vrs, vals)
            if sent is not None:
                sent[typ] = vals

    def initialize(self, ex: Execution, stop_ns: int | None) -> None:
        t0 = ex.start_ns / NS_PER_S
        stop = None if stop_ns is None else stop_ns / NS_PER_S
        self._stop_ns = stop_ns
        if stop_ns is not None:
            self._check_last_steps(ex, stop_ns)
        for i in self._order:
            slave = ex.slaves[i]
            if hasattr(slave, "instantiate") and getattr(slave, "_state", None) == "loaded":
                slave.instantiate()
            by_type: dict[str, tuple[list[int], list[Any]]] = {}
            for name, value in ex.start_values[i].items():
                v = slave.variables[name]
                vrs, vals = by_type.setdefault(v.type, ([], []))
                vrs.append(v.vr)
                vals.append(value)
            for typ, (vrs, vals) in by_type.items():
                slave.set(typ, tuple(vrs), vals)
            slave.setup(t0, stop)
            slave.enter_initialization()
        for i in self._order:
            ex.read_outputs(i)
        for _ in range(len(self._order)):
            for i in self._order:
                self._set_inputs(ex, i, self._init_plans)
                ex.read_outputs(i)
        for i in self._order:
            ex.slaves[i].exit_initialization()
        for i in self._order:
            ex.read_outputs(i)

    def _steps(self, t_ns: int, due_multiples: Iterable[int]) -> dict[int, tuple[int, float]]:
        """Step multiple ``d`` -> (end of the step (ns), step h (s)) from ``t_ns``.

        The step ends at the next grid point of multiple ``d``, or at the stop time if that comes
        first; ``h`` is the step for which ``fl(t + h)`` is that end time exactly
        (:func:`microraptor.timegrid.communication_step`).
        """
        stop = self._stop_ns
        out: dict[int, tuple[int, float]] = {}
        for d in due_multiples:
            if d not in out:
                end = t_ns + d * self.base_step_ns
                if stop is not None and end > stop:
                    end = stop
                try:
                    out[d] = (end, communication_step(t_ns, end)[1])
                except ValueError as exc:
                    raise SimulationError(f"step of {d} base steps at t = {t_ns / NS_PER_S!r} s: {exc}") from None
        return out

    def do_step(self, ex: Execution) -> None:
        n = ex.step_count
        t_ns = ex.start_ns + n * self.base_step_ns
        t = t_ns / NS_PER_S
        dec = ex.decimation
        cpu = ex.cpu_time
        clock = _time.perf_counter
        slaves = ex.slaves
        due = self._order if self._uniform else [i for i in self._order if n % dec[i] == 0]
        steps = self._steps(t_ns, (1,) if self._uniform else [dec[i] for i in due])
        if self.schedule == "gauss-seidel":
            for i in due:
                end, h = steps[dec[i]]
                t_a = clock()
                self._set_inputs(ex, i)
                slaves[i].do_step(t, h)
                ex.read_outputs(i, end)
                cpu[i] += clock() - t_a
            ex.step_count = n + 1
        else:
            ends = self._ends
            for i in due:
                t_a = clock()
                self._set_inputs(ex, i)
                cpu[i] += clock() - t_a
            for i in due:
                end, h = steps[dec[i]]
                t_a = clock()
                slaves[i].do_step(t, h)
                ends[i] = end
                cpu[i] += clock() - t_a
            ex.step_count = n + 1
            now = t_ns + self.base_step_ns
            for i in self._order:
                if ends[i] == now:  # the slave's step ends here: publish its outputs
                    t_a = clock()
                    ex.read_outputs(i)
                    cpu[i] += clock() - t_a


# --------------------------------------------------------------------------- from an SSD
@dataclass(frozen=True)
class FmuCheck:
    """Outcome of checking an SSD against its FMUs' model descriptions (no FMU code is run)."""

    errors: tuple[str, ...]
    warnings: tuple[str, ...]


_KIND_CAUSALITY = {
    "input": ("input",), "output": ("output",), "inout": ("input", "output"),
    "parameter": ("parameter",), "calculatedParameter": ("calculatedParameter",),
}


def _check_component(comp: Any, variables: Mapping[str, VariableInfo]) -> tuple[list[str], list[str]]:
    errors, warnings = [], []
    for c in comp.connectors:
        v = variables.get(c.name)
        if v is None:
            errors.append(f"{c.location}: Component {comp.name!r}: the FMU has no variable for connector "
                          f"{c.name!r}")
            continue
        if v.causality not in _KIND_CAUSALITY.get(c.kind, ()):
            errors.append(f"{c.location}: Component {comp.name!r}: connector {c.name!r} of kind {c.kind!r} "
                          f"but the FMU variable has causality {v.causality!r}")
        ctype = "Integer" if c.type == "Enumeration" else c.type
        if ctype is not None and ctype != v.type:
            errors.append(f"{c.location}: Component {comp.name!r}: connector {c.name!r} is {c.type} but the "
                          f"FMU variable is {v.type}")
    for name, pv in comp.parameters.items():
        v = variables.get(name)
        if v is None:
            settable = [n for n, x in variables.items() if settable_before_init(x)]
            warnings.append(f"{pv.origin}: parameter {name!r} matches no variable of Component "
                            f"{comp.name!r}{did_you_mean(name, settable)}")
            continue
        if not settable_before_init(v):
            errors.append(f"{pv.origin}: {comp.name}.{name} (causality {v.causality}, variability "
                          f"{v.variability}) cannot be parameterised")
            continue
        try:
            coerce(pv.value, v.type, f"{pv.origin}: {comp.name}.{name}")
        except SspError as exc:
            errors.append(str(exc))
    return errors, warnings


def algebraic_loop(structure: SystemStructure,
                   feedthrough: Mapping[str, Mapping[str, tuple[str, ...] | None]]) -> list[Any] | None:
    """The first cycle of connections through direct feed-through that no ``mr:Delay`` breaks.

    ``feedthrough[element][output]`` lists the inputs the output depends on
    directly (``None``: every input); an element missing from the mapping has
    no feed-through.  Returns the connections of the cycle, in order, or None.
    """
    live = [c for c in structure.connections if not c.delayed]
    succ: dict[int, list[int]] = {k: [] for k in range(len(live))}
    for a, ca in enumerate(live):
        ft = feedthrough.get(ca.end_element, {})
        for b, cb in enumerate(live):
            if cb.start_element != ca.end_element or cb.start_connector not in ft:
                continue
            deps = ft[cb.start_connector]
            if deps is None or ca.end_connector in deps:
                succ[a].append(b)
    color = [0] * len(live)  # 0 new, 1 on the path, 2 done
    path: list[int] = []

    def visit(a: int) -> list[int] | None:
        color[a] = 1
        path.append(a)
        for b in succ[a]:
            if color[b] == 1:
                return path[path.index(b):]
            if color[b] == 0:
                found = visit(b)
                if found:
                    return found
        path.pop()
        color[a] = 2
        return None

    for a in range(len(live)):
        if color[a] == 0:
            cycle = visit(a)
            if cycle:
                return [live[k] for k in cycle]
    return None


def loop_message(cycle: Sequence[Any]) -> str:
    """One line naming the file, the line and every connection of an unbroken algebraic loop."""
    first = cycle[0]
    chain = " -> ".join(f"{c.start_element}.{c.start_connector}" for c in cycle)
    return (f"{first.location}: algebraic loop {chain} -> {first.start_element}.{first.start_connector}: "
            "every FMU on it declares direct feed-through (ModelStructure), and no connection of it "
            "declares how to break it (annotate one with mr:Delay)")


def ignored(unbound: str) -> str:
    """The warning for a parameter value that matches nothing and is ignored."""
    return f"{unbound} (ignored)" if unbound.endswith("?") else f"{unbound}; ignored"


def unbound_error(unbound: str, option: str) -> str:
    """The error for a parameter value that matches nothing (``option`` ignores it instead)."""
    guess = "" if unbound.endswith("?") else "a misspelt name? "
    return f"{unbound} ({guess}{option} ignores it)"


def unbound_elements(structure: SystemStructure) -> list[str]:
    """One line for each system-level value whose name matches no element, with the closest element names."""
    names = [c.name for c in structure.components]
    out = []
    for u in structure.unbound:
        value_name = u.rsplit(": ", 1)[-1]
        out.append(f"{u}: matches no element{did_you_mean(value_name.split('.', 1)[0], names)}")
    return out


def check_against_fmus(structure: SystemStructure, *, lenient_parameters: bool = False,
                       only: Iterable[str] | None = None) -> FmuCheck:
    """Check connectors, parameter bindings and algebraic loops against each FMU's modelDescription.xml.

    Parameters that match no variable are errors, or warnings with ``lenient_parameters``.
    ``only`` checks these components' FMUs alone (e.g. a replaced one), and not the loops,
    which need every FMU.
    """
    from fmpy import read_model_description

    errors: list[str] = []
    unbound = unbound_elements(structure) if only is None else []
    warnings: list[str] = []
    feedthrough: dict[str, Any] = {}
    chosen = None if only is None else set(only)
    for comp in structure.components:
        if chosen is not None and comp.name not in chosen:
            continue
        try:
            inspect_fmu_archive(comp.path, f"{comp.location}: Component {comp.name!r}")
        except SspError as exc:
            errors.append(str(exc))
            continue
        try:
            md = read_model_description(str(comp.path), validate=True)
        except Exception as exc:
            errors.append(f"{comp.location}: Component {comp.name!r}: invalid FMU {comp.source!r}: {exc}")
            continue
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            errors.append(f"{comp.location}: Component {comp.name!r}: {comp.source!r} is not an FMI 2.0 "
                          "Co-Simulation FMU")
            continue
        variables = variables_of(md)
        feedthrough[comp.name] = feedthrough_of(md)
        e, w = _check_component(comp, variables)
        errors += e
        unbound += w
    if lenient_parameters:
        warnings += [ignored(u) for u in unbound]
    else:
        errors += [unbound_error(u, "--lenient-parameters") for u in unbound]
    if not errors and chosen is None:
        cycle = algebraic_loop(structure, feedthrough)
        if cycle:
            errors.append(loop_message(cycle))
    return FmuCheck(tuple(errors), tuple(warnings))


def build_execution(
    structure: SystemStructure,
    *,
    algorithm: str = "gauss-seidel",
    step_size: float | None = None,
    start_time: float | None = None,
    slave_factory: Callable[[Any], Any] | None = None,
    check_finite: bool = True,
    lenient_parameters: bool = False,
) -> Execution:
    """Load every component's FMU, apply the parameter bindings and connect them.

    Parameters
    ----------
    structure
        A loaded :class:`~orchestration.ssp.SystemStructure`.
    algorithm
        ``"gauss-seidel"`` (in ``structure.order``) or ``"jacobi"``.
    step_size
        Base step (s); default the SSD's ``osp:FixedStepAlgorithm`` base step.
    start_time
        Start time (s); default the SSD's DefaultExperiment start time.
    slave_factory
        ``component -> slave``; default :class:`FmuSlave` on the component's source.
    check_finite
        Stop at the first non-finite Real output (see :class:`Execution`).
    lenient_parameters
        Ignore (with a warning) parameter bindings that match no variable, as
        the SSP standard permits; by default they are errors, since a
        misspelt name would otherwise silently leave the default in place.

    Raises
    ------
    SspError
        No step size, a bad FMU file, connectors or bindings that do not fit the
        FMUs, an algebraic loop that no ``mr:Delay`` breaks, a bad ``mr:Bound``.
    """
    de = structure.default_experiment
    h = step_size if step_size is not None else de.base_step_size
    if h is None:
        raise SspError(f"{structure.ssd_path}: no step size: give one, or an osp:FixedStepAlgorithm "
                       "baseStepSize in ssd:DefaultExperiment")
    if not h > 0:
        raise SspError(f"step size {h} s must be positive")
    base_ns = seconds_to_ns(h)
    t0 = de.start_time if start_time is None else start_time
    ex = Execution(FixedStepAlgorithm(base_ns, algorithm, structure.order), seconds_to_ns(t0),
                   check_finite=check_finite)
    factory = slave_factory or (lambda comp: FmuSlave(comp.name, comp.path))
    unbound = unbound_elements(structure)
    try:
        for comp in structure.components:
            try:
                slave = factory(comp)
            except SspError as exc:
                raise SspError(f"{comp.location}: {exc}") from None
            ex.add_slave(slave, structure.decimation(comp.name, base_ns))
            errors, warnings = _check_component(comp, slave.variables)
            if errors:
                raise SspError(errors[0])
            unbound += warnings
            for name, pv in comp.parameters.items():
                if name in slave.variables:
                    ex.set_start_value(comp.name, name, pv.value, pv.origin)
        if unbound and not lenient_parameters:
            raise SspError(unbound_error(unbound[0], "lenient_parameters"))
        for u in unbound:
            log.warning("%s", ignored(u))
        for c in structure.connections:
            try:
                ex.connect(c.start_element, c.start_connector, c.end_element, c.end_connector, c.transform,
                           c.delayed)
            except SspError as exc:
                raise SspError(f"{c.location}: {exc}") from exc
        cycle = algebraic_loop(structure, {s.name: getattr(s, "feedthrough", {}) for s in ex.slaves})
        if cycle:
            raise SspError(loop_message(cycle))
        for b in structure.bounds:
            ex.add_bound(b)
    except BaseException:
        for s in ex.slaves:
            s.free()
        raise
    return ex


def apply_start_values(ex: Execution, values: Iterable[ParameterValue]) -> None:
    """Set ``Element.name`` start values (command line) on a built execution."""
    names = {s.name: None for s in ex.slaves}
    from .ssp import _split_hierarchical

    for pv in values:
        target = _split_hierarchical(pv.name, names)
        if target is None:
            hint = did_you_mean(pv.name.split(".", 1)[0], names)
            raise SspError(f"{pv.origin}: {pv.name!r} names no component (use Element.variable){hint}")
        ex.set_start_value(target[0], target[1], pv.value, pv.origin)
