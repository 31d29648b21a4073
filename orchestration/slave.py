"""The slave adapter: one FMI 2.0 Co-Simulation FMU instance through fmpy, and what the master knows of a slave.

:class:`FmuSlave` has batched get/set on preallocated ctypes buffers and checks every FMI
status (errors name component, function, variable where it can be found, and time); the
:class:`Slave` protocol is what the execution and the algorithm call, so a mock stands in
for it in the tests.  What the master reads of an FMU before running it is in
:mod:`orchestration.model_description`.
"""

from __future__ import annotations

import atexit
import collections
import ctypes
import logging
import math
import shutil
import tempfile
import weakref
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from orchestration.errors import SimulationError, SspError

from .input_files import extract_archive
from .model_description import VariableInfo, default_tolerance, feedthrough_of, inspect_fmu_archive, variables_of
from .names import file_stem

log = logging.getLogger(__name__)

FMI_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
FMI2_LAST_SUCCESSFUL_TIME = 2
FMI2_TERMINATED = 3
SCHEDULES = ("gauss-seidel", "jacobi")


# --------------------------------------------------------------------------- slaves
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
    feedthrough: Mapping[str, tuple[str, ...] | None]
    """Output name -> the inputs it depends on directly (``None``: every input, the FMI 2.0 default)."""
    variable_steps: bool
    """It can take a step other than its usual one (``canHandleVariableCommunicationStepSize``)."""

    def instantiate(self) -> None:
        """Make the instance (``fmi2Instantiate``), so that start values can be set; once only."""

    def setup(self, start_time: float, stop_time: float | None) -> None: ...

    def enter_initialization(self) -> None: ...

    def exit_initialization(self) -> None: ...

    def get(self, type: str, vrs: tuple[int, ...]) -> list[Any]: ...

    def set(self, type: str, vrs: tuple[int, ...], values: Sequence[Any]) -> None: ...

    def do_step(self, t: float, h: float) -> None: ...

    def terminate(self) -> None: ...

    def free(self) -> None: ...


_ABANDONED: list[Any] = []
"""Instances that returned fmi2Fatal: never called again, never unloaded (see :meth:`FmuSlave.free`)."""
_ABANDONED_DIRS: list[str] = []
"""Their extraction folders, removed when the process ends (see :func:`_remove_abandoned_dirs`)."""


_FMI2_TRUE = ctypes.c_int(1)


def _untyped(fn: Any) -> Any:
    """The FMI function ``fn`` (a ctypes function with argument types) called with ready ctypes
    arguments: no conversion of each argument at every call (half the cost of a call per step)."""
    return ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(fn, ctypes.c_void_p).value)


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
        self.variable_steps = bool(md.coSimulation.canHandleVariableCommunicationStepSize)
        self.tolerance = default_tolerance(md, f"Component {name!r}: {self.path}")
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
        self._by_id: dict[tuple[int, str, str], Any] = {}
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
        """Instantiate (if not yet) and call ``fmi2SetupExperiment`` (start values are set in between:
        see :meth:`instantiate`)."""
        self.instantiate()
        self.time = start_time
        status = self._fmu.setupExperiment(tolerance=self.tolerance, startTime=start_time, stopTime=stop_time)
        self._check("fmi2SetupExperiment", status)

    def instantiate(self) -> None:
        """``fmi2Instantiate`` with our callbacks; a slave already instantiated stays as it is."""
        if self._state != "loaded":
            return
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
        self._cv = ctypes.c_void_p(self._c)
        self._do_step = _untyped(self._fns["fmi2DoStep"])
        self._state = "instantiated"

    def enter_initialization(self) -> None:
        self._check("fmi2EnterInitializationMode", self._fns["fmi2EnterInitializationMode"](self._c))

    def exit_initialization(self) -> None:
        self._check("fmi2ExitInitializationMode", self._fns["fmi2ExitInitializationMode"](self._c))
        self._state = "stepping"
        self._errors.clear()

    def _buffers(self, typ: str, vrs: tuple[int, ...], direction: str) -> Any:
        # Found by the tuple's identity first (the master passes the same tuples every step, and
        # hashing a long tuple each call costs more than the FMI call), else by its value.
        entry = self._by_id.get((id(vrs), typ, direction))
        if entry is not None and entry[5] is vrs:
            return entry
        key = (typ, vrs, direction)
        entry = self._cache.get(key)
        if entry is None:
            n = len(vrs)
            fname = f"fmi2{direction}{typ}"
            entry = ((ctypes.c_uint * n)(*vrs), ctypes.c_size_t(n), (_CTYPE[typ] * n)(), _untyped(self._fns[fname]),
                     fname, vrs)
            self._cache[key] = entry
        if len(self._by_id) > 256:  # a caller that builds its tuples anew each call
            self._by_id.clear()
        self._by_id[(id(vrs), typ, direction)] = entry
        return entry

    def get(self, typ: str, vrs: tuple[int, ...]) -> list[Any]:
        return self.getter(typ, vrs)()

    def getter(self, typ: str, vrs: tuple[int, ...]) -> Callable[[], list[Any]]:
        """:meth:`get` of ``typ`` and ``vrs`` as a function of nothing, its buffers found once (the
        master reads every output of every slave at every step)."""
        vr_arr, n, buf, fn, fname, _ = self._buffers(typ, vrs, "Get")
        cv = self._cv

        def read() -> list[Any]:
            status = fn(cv, vr_arr, n, buf)
            if status:
                if status != 1:
                    self._fail(fname, status, f" for {self._names(vrs, typ)}")
                self._check(fname, status)
            if typ == "Real" or typ == "Integer":
                return buf[:]
            if typ == "Boolean":
                return list(map(bool, buf))
            return [(v or b"").decode("utf-8") for v in buf]

        return read

    def set(self, typ: str, vrs: tuple[int, ...], values: Sequence[Any]) -> None:
        vr_arr, n, buf, fn, fname, _ = self._buffers(typ, vrs, "Set")
        if typ == "Real" or typ == "Integer":
            buf[:] = values
        elif typ == "Boolean":
            buf[:] = [1 if v else 0 for v in values]
        else:
            buf[:] = [str(v).encode("utf-8") for v in values]
        status = fn(self._cv, vr_arr, n, buf)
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
        status = self._do_step(self._cv, ctypes.c_double(t), ctypes.c_double(h), _FMI2_TRUE)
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
