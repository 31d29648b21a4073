"""Probe one built FMU with hostile inputs and parameters, in a fresh interpreter.

A built FMU of this project refuses a process that has imported the source
checkout's core (pytest has), so :func:`in_fresh_process` runs a function of
this module in a new interpreter whose path holds only this folder, and
returns its picklable result; the child's exit status must be 0 (a crash of
the host at any point, exit included, fails the test).
"""

from __future__ import annotations

import atexit
import math
import os
import pickle
import re
import shutil
import subprocess
import sys
import tempfile
import time
from ctypes import byref
from pathlib import Path
from typing import Any


def names(message: str, variable: str) -> bool:
    """Whether ``message`` names ``variable`` as a whole word (``mass.m``, not ``mass.m_total``)."""
    return re.search(rf"(?<![\w.]){re.escape(variable)}(?![\w.])", message) is not None


class Instance:
    """One co-simulation instance from an already extracted FMU; ``log`` collects (status, message)."""

    def __init__(self, md: Any, unzip: str, name: str) -> None:
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self.log: list[tuple[int, str]] = []
        self.vars = {v.name: v for v in md.modelVariables}

        def logger(env: Any, inst: Any, status: int, category: Any, message: bytes) -> None:
            self.log.append((int(status), message.decode("utf-8", "replace") if message else ""))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb = cb  # one instance per process at a time: fmpy's logger proxy has one target
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(byref(cb))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)
        self.t = 0.0

    def set(self, name: str, value: Any) -> None:
        v = self.vars[name]
        if v.type == "Real":
            self.fmu.setReal([v.valueReference], [float(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean([v.valueReference], [bool(value)])
        else:
            self.fmu.setInteger([v.valueReference], [int(value)])

    def get_reals(self, names: list[str]) -> list[float]:
        return list(self.fmu.getReal([self.vars[n].valueReference for n in names]))


def probe(fmu: str, bad_values: list[float], h: float, bad_parameters: dict[str, float],
          budget_s: float) -> dict[str, Any]:
    """Every Real input set to each bad value in turn, then every bad parameter, on the built ``fmu``.

    Inputs (one instance): a good step; then for each input and value: set it,
    step (expected to be refused), record whether a logged error names the
    input and whether the outputs stayed finite and unchanged; restore the
    input and step again (expected to succeed).  Parameters (one instance each,
    refused ones are abandoned, never called again as FMI 2.0 requires after an
    initialisation failure): set before initialisation, expect the
    initialisation to fail with a message naming the parameter.
    """
    from fmpy import extract, read_model_description

    md = read_model_description(fmu)
    unzip = extract(fmu, unzipdir=tempfile.mkdtemp(prefix="probe_"))
    atexit.register(shutil.rmtree, unzip, True)  # abandoned instances keep it in use until the process ends
    inputs = [v.name for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    t_start = time.monotonic()
    cases: list[dict[str, Any]] = []
    inst = Instance(md, unzip, "inputs")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    inst.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=h)
    inst.t = h
    for name in inputs:
        good = inst.get_reals([name])[0]
        for bad in bad_values:
            before = inst.get_reals(outputs)
            n_log = len(inst.log)
            case: dict[str, Any] = {"input": name, "value": bad, "set_status": "ok", "step_refused": False}
            try:
                inst.set(name, bad)
            except Exception as exc:
                case["set_status"] = str(exc)
            try:
                inst.fmu.doStep(currentCommunicationPoint=inst.t, communicationStepSize=h)
                inst.t += h
            except Exception as exc:
                case["step_refused"] = True
                case["step_error"] = str(exc)
            msgs = [m for s, m in inst.log[n_log:] if s >= 3]
            case["named"] = any(names(m, name) for m in msgs)
            case["message"] = msgs[0] if msgs else ""
            after = inst.get_reals(outputs)
            case["outputs_finite"] = all(math.isfinite(x) for x in after)
            case["outputs_kept"] = after == before
            inst.set(name, good)
            try:
                inst.fmu.doStep(currentCommunicationPoint=inst.t, communicationStepSize=h)
                inst.t += h
                case["recovered"] = True
            except Exception as exc:
                case["recovered"] = False
                case["recover_error"] = str(exc)
            case["elapsed"] = time.monotonic() - t_start
            cases.append(case)
            if case["elapsed"] > budget_s:
                raise TimeoutError(f"probe of {fmu} over its budget of {budget_s} s (a hang?)")
    inst.fmu.terminate()
    inst.fmu.freeInstance()
    params: list[dict[str, Any]] = []
    keep: list[Any] = []
    for k, (name, bad) in enumerate(bad_parameters.items()):
        p = Instance(md, unzip, f"param{k}")
        rec: dict[str, Any] = {"parameter": name, "value": bad, "refused": False}
        try:
            p.set(name, bad)
            p.fmu.setupExperiment(startTime=0.0)
            p.fmu.enterInitializationMode()
            p.fmu.exitInitializationMode()
        except Exception as exc:
            rec["refused"] = True
            rec["error"] = str(exc)
        msgs = [m for s, m in p.log if s >= 3]
        rec["named"] = any(names(m, name) for m in msgs)
        rec["message"] = msgs[0].splitlines()[0] if msgs else ""
        if rec["refused"]:
            keep.append(p)  # returned an error status: abandoned, as the master does
        else:
            p.fmu.terminate()
            p.fmu.freeInstance()
        params.append(rec)
    return {"inputs": inputs, "cases": cases, "params": params, "elapsed": time.monotonic() - t_start}


_BOOT = """
import pickle, sys
sys.path.insert(0, sys.argv[1])
import reliability_driver
with open(sys.argv[2], "rb") as f:
    name, args, kwargs = pickle.load(f)
result = getattr(reliability_driver, name)(*args, **kwargs)
with open(sys.argv[3], "wb") as f:
    pickle.dump(result, f)
sys.stdout.flush()
"""


def in_fresh_process(fn: Any, *args: Any, timeout: float = 300.0, **kwargs: Any) -> tuple[Any, int, str]:
    """Run ``fn`` (a function of this module) in a new interpreter: (result or None, exit status, stderr)."""
    here = str(Path(__file__).resolve().parent)
    tmp = tempfile.mkdtemp(prefix="rel_iso_")
    try:
        req, res = Path(tmp) / "req.pkl", Path(tmp) / "res.pkl"
        req.write_bytes(pickle.dumps((fn.__name__, args, kwargs)))
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        proc = subprocess.run([sys.executable, "-c", _BOOT, here, str(req), str(res)], cwd=tmp, env=env,
                              capture_output=True, text=True, timeout=timeout)
        result = pickle.loads(res.read_bytes()) if res.exists() else None
        return result, proc.returncode, proc.stderr[-4000:]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def rss_bytes() -> int:
    """Resident set size of this process (bytes), from /proc."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def long_run(root: str, ssd: str, stop_time: float, step_size: float, sample_every_s: float,
             record_every_s: float, start_values: dict[str, str]) -> dict[str, Any]:
    """Run ``ssd`` with the project's master to ``stop_time`` (s), sampling this process's RSS.

    Returns the RSS (bytes) at each multiple of ``sample_every_s`` of simulated time,
    the recorded rows (one per ``record_every_s``), the wall time and any error.
    """
    import gc

    sys.path.insert(0, root)
    from orchestration import ssp
    from orchestration.builder import apply_start_values, build_execution
    from orchestration.results import TimeSeriesObserver

    structure = ssp.load(ssd)
    ex = build_execution(structure, step_size=step_size)
    apply_start_values(ex, [ssp.parse_start_value(f"{k}={v}") for k, v in start_values.items()])
    h_ns = ex.algorithm.base_step_ns
    every = round(sample_every_s * 1e9 / h_ns)
    recorder = TimeSeriesObserver(interval_steps=round(record_every_s * 1e9 / h_ns))
    samples: list[tuple[float, int]] = []

    class RssObserver:
        def attach(self, execution: Any) -> None: ...

        def record(self, execution: Any) -> None:
            if execution.step_count % every == 0:
                gc.collect()
                samples.append((execution.time, rss_bytes()))

        def finish(self, execution: Any, error: Any) -> None: ...

    ex.observers += [recorder, RssObserver()]
    error = None
    t0 = time.monotonic()
    try:
        ex.initialize(round(stop_time * 1e9))
        ex.simulate_until(round(stop_time * 1e9))
    except Exception as exc:
        error = str(exc)
    finally:
        ex.terminate(None if error is None else RuntimeError(error))
    return {"samples": samples, "result": recorder.result(), "wall": time.monotonic() - t0, "error": error}
