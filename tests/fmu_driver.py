"""Drive a built FMU through ``fmpy.fmi2.FMU2Slave`` by variable name, capturing its log.

Shared by the built-FMU tests of every component.
"""

from __future__ import annotations

import shutil
import tempfile
from ctypes import byref
from pathlib import Path
from typing import Any, Iterable

from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi1 import calloc, free


class FmuRunner:
    """One instance of a co-simulation FMU, driven by name; ``log`` holds (status, message)."""

    def __init__(self, fmu: Path, instance: str = "inst", start: dict[str, Any] | None = None,
                 t0: float = 0.0) -> None:
        self.md = read_model_description(str(fmu))
        self.dir = extract(str(fmu), unzipdir=tempfile.mkdtemp(prefix="fmu_"))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = []

        def logger(env, name, status, category, message):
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
            for i, x in zip(idx, vals):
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
            shutil.rmtree(self.dir, ignore_errors=True)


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
