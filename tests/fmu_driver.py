"""Drive a built FMU through ``fmpy.fmi2.FMU2Slave`` by variable name, capturing its log.

Shared by the built-FMU tests of every component.

A built FMU runs its own copy of its code in any process (the pytest process
has imported the checkout's core besides).  The built-FMU tests compare with
runs in a fresh interpreter through :func:`isolated`, which calls one of this
module's functions (for example :func:`run_sequence`) in a new process whose
import path holds only this folder, and returns its (picklable) result: the
reference of an FMU loaded once, in a process that loaded nothing else.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from collections.abc import Iterable
from ctypes import byref
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)


class FmuRunner:
    """One instance of a co-simulation FMU, driven by name; ``log`` holds (status, message)."""

    def __init__(self, fmu: Path, instance: str = "inst", start: dict[str, Any] | None = None,
                 t0: float = 0.0, log: list[tuple[int, str]] | None = None, initialize: bool = True) -> None:
        self.md = read_model_description(str(fmu))
        self.dir = extract(str(fmu), unzipdir=tempfile.mkdtemp(prefix="fmu_"))
        # The interpreter keeps importing the FMU's modules from this folder (sys.modules and
        # sys.path point there), so it is removed only when the process ends, however this
        # instance ends (an instantiation that fails included).
        atexit.register(shutil.rmtree, self.dir, True)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = [] if log is None else log
        self.names: set[str] = set()
        """The instance names the FMU passed to the logger."""

        def logger(env, name, status, category, message):
            self.names.add(name.decode("utf-8", "replace") if name else "")
            self.log.append((int(status), message.decode("utf-8", "replace") if message else ""))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(byref(cb))
        except Exception:  # pragma: no cover - proxy is optional
            pass
        self._cb = cb
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)
        self.t = t0
        if not initialize:  # instantiated only: the caller drives the rest
            return
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        if start:
            self.set(start)
        self.fmu.exitInitializationMode()

    def set(self, values: dict[str, Any]) -> None:
        by_type: dict[str, tuple[list[int], list[Any]]] = {}
        for name, val in values.items():
            v = self.vars[name]
            refs, vals = by_type.setdefault(v.type, ([], []))
            refs.append(v.valueReference)
            vals.append(val)
        for typ, (refs, vals) in by_type.items():
            if typ == "Real":
                self.fmu.setReal(refs, [float(x) for x in vals])
            elif typ == "Boolean":
                self.fmu.setBoolean(refs, [bool(x) for x in vals])
            elif typ == "Integer":
                self.fmu.setInteger(refs, [int(x) for x in vals])
            else:
                self.fmu.setString(refs, [str(x).encode() for x in vals])

    def get(self, names: Iterable[str]) -> list[Any]:
        names = list(names)
        out: list[Any] = [None] * len(names)
        by_type: dict[str, tuple[list[int], list[int]]] = {}
        for i, name in enumerate(names):
            v = self.vars[name]
            idx, refs = by_type.setdefault(v.type, ([], []))
            idx.append(i)
            refs.append(v.valueReference)
        for typ, (idx, refs) in by_type.items():
            if typ == "Real":
                vals: list[Any] = list(self.fmu.getReal(refs))
            elif typ == "Boolean":
                vals = [bool(x) for x in self.fmu.getBoolean(refs)]
            elif typ == "Integer":
                vals = list(self.fmu.getInteger(refs))
            else:
                vals = list(self.fmu.getString(refs))
            for i, x in zip(idx, vals, strict=False):
                out[i] = x
        return out

    def step(self, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def close(self) -> None:
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()


class SlaveRunner:
    """The same API over the in-process wrapper class (no build)."""

    def __init__(self, cls: type, start: dict[str, Any] | None = None, t0: float = 0.0) -> None:
        self.slave = cls(instance_name="inproc")
        self.names = {v.name: v for v in self.slave.vars.values()}
        self.t = t0
        self.slave.setup_experiment(t0)
        self.slave.enter_initialization_mode()
        if start:
            self.set(start)
        self.slave.exit_initialization_mode()

    def set(self, values: dict[str, Any]) -> None:
        for name, val in values.items():
            self.names[name].setter(val)

    def get(self, names: Iterable[str]) -> list[Any]:
        return [self.names[n].getter() for n in names]

    def step(self, h: float) -> bool:
        ok = self.slave.do_step(self.t, h)
        self.t += h
        return ok

    @property
    def log(self) -> list[tuple[int, str]]:
        return [(int(m.status), m.msg) for m in self.slave.log_queue]


def run_sequence(fmu: str | Path, inputs: list[dict[str, Any]], outputs: list[str], h: float = 0.01,
                 start: dict[str, Any] | None = None, t0: float = 0.0) -> dict[str, Any]:
    """Instantiate ``fmu``, apply ``inputs[k]`` before step k, record ``outputs`` at every point.

    Returns ``{"outputs": array (len(inputs)+1, len(outputs)) of the rows recorded, "log": [(status,
    message)], "error": None or the message of the exception that stopped it, "failed_at": step}``.
    """
    import numpy as np

    log: list[tuple[int, str]] = []
    rows: list[list[Any]] = []
    error, failed_at = None, None
    runner = None
    try:
        runner = FmuRunner(Path(fmu), start=start, t0=t0, log=log)
        rows.append(runner.get(outputs))
        for k, u in enumerate(inputs):
            failed_at = k
            runner.set(u)
            runner.step(h)
            rows.append(runner.get(outputs))
        failed_at = None
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}"
    finally:
        if runner is not None:
            runner.close()
    return {"outputs": np.array(rows, dtype=float) if rows else np.zeros((0, len(outputs))),
            "log": log, "error": error, "failed_at": failed_at}


def instance_name_round_trip(fmu: str | Path, name: str) -> dict[str, Any]:
    """Instantiate ``fmu`` as ``name``, step it, have it refuse an input (so it logs an error).

    Returns ``{"error": None or what stopped it, "names": the instance names its messages carried,
    "refused": whether the step with a NaN input was refused}``.
    """
    runner, error, refused = None, None, False
    try:
        runner = FmuRunner(Path(fmu), instance=name)
        runner.step(0.01)
        first_input = next(v.name for v in runner.md.modelVariables if v.causality == "input")
        try:
            runner.set({first_input: float("nan")})
            runner.step(0.01)
        except Exception:
            refused = True
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}"
    names = runner.names if runner is not None else set()
    if runner is not None:
        runner.close()
    return {"error": error, "names": names, "refused": refused}


def simulate_default(fmu: str | Path) -> dict[str, Any]:
    """``fmpy.simulate_fmu`` on the FMU's DefaultExperiment, as {name: array}."""
    from fmpy import simulate_fmu

    res = simulate_fmu(str(fmu))
    return {name: res[name] for name in res.dtype.names}


def simulate_for(fmu: str | Path, stop_time: float, output_interval: float) -> Any:
    """``fmpy.simulate_fmu`` from 0 to ``stop_time`` (fmpy's default: extract, run, delete)."""
    from fmpy import simulate_fmu

    return simulate_fmu(str(fmu), stop_time=stop_time, output_interval=output_interval)


_BOOT = """
import pickle, sys
sys.path.insert(0, sys.argv[1])
import fmu_driver
with open(sys.argv[2], "rb") as f:
    name, args, kwargs = pickle.load(f)
result = getattr(fmu_driver, name)(*args, **kwargs)
with open(sys.argv[3], "wb") as f:
    pickle.dump(result, f)
"""


def fresh_env() -> dict[str, str]:
    """This process's environment without PYTHONPATH: a child must not import the checkout's core first."""
    import os

    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def isolated(fn: Any, *args: Any, timeout: float = 600.0, **kwargs: Any) -> Any:
    """Call ``fn`` (a function of this module) in a fresh interpreter; return its result."""
    import pickle
    import subprocess
    import sys

    here = str(Path(__file__).resolve().parent)
    with tempfile.TemporaryDirectory(prefix="fmu_iso_") as tmp:
        req, res = Path(tmp) / "req.pkl", Path(tmp) / "res.pkl"
        req.write_bytes(pickle.dumps((fn.__name__, args, kwargs)))
        proc = subprocess.run([sys.executable, "-c", _BOOT, here, str(req), str(res)], cwd=tmp, env=fresh_env(),
                              capture_output=True, text=True, timeout=timeout)
        if proc.returncode != 0 or not res.exists():
            raise RuntimeError(f"isolated {fn.__name__} failed (exit {proc.returncode}, result "
                               f"{'written' if res.exists() else 'not written'}):\n{proc.stderr[-4000:]}")
        return pickle.loads(res.read_bytes())


def time_fmu_steps(fmu: str | Path, inputs: list[dict[str, Any]], outputs: list[str], h: float = 0.01
                   ) -> list[float]:
    """Wall time (s) of each set-inputs / doStep / get-outputs cycle (for benchmarks)."""
    import time

    runner = FmuRunner(Path(fmu))
    runner.step(h)
    times = []
    try:
        for u in inputs:
            t0 = time.perf_counter()
            runner.set(u)
            runner.step(h)
            runner.get(outputs)
            times.append(time.perf_counter() - t0)
    finally:
        runner.close()
    return times
