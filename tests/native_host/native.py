"""Drive a built FMU through the native C host (``fmu_host.c``) and through fmpy, on the same inputs.

The C host links no Python: it is the stand-in for the native co-simulation
tools (OMSimulator, libcosim, Simulink, ...) that users load the FMUs into.
The environment it runs in is made by executing, with ``bash``, the very
``export`` lines of the runtime contract that every FMU's documentation
carries (``fmus.build.RUNTIME_CONTRACT``), so the tests check the
documentation as well as the FMUs.
"""

from __future__ import annotations

import html
import math
import os
import shutil
import subprocess
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import read_model_description

HOST_SOURCE = Path(__file__).with_name("fmu_host.c")
SCALAR_TYPES = ("Real", "Integer", "Boolean")
#: environment variables of the test process that must not leak into the native host
_SCRUBBED = ("PYTHONPATH", "PYTHONHOME", "LD_PRELOAD", "PYTHONSTARTUP", "VIRTUAL_ENV")


class NativeHostError(RuntimeError):
    """The native host cannot be built or set up on this machine."""


def fmi_headers() -> Path:
    """The FMI 2.0 C headers that fmpy ships (the twins' build finds them)."""
    from fmus.build_native import NativeBuildUnavailable
    from fmus.build_native import fmi_headers as shipped

    try:
        return shipped()
    except NativeBuildUnavailable as exc:
        raise NativeHostError(str(exc)) from None


def compile_host(out_dir: Path) -> Path:
    """Compile ``fmu_host.c`` with gcc against fmpy's FMI 2.0 headers; return the executable."""
    gcc = shutil.which("gcc")
    if gcc is None:
        raise NativeHostError("gcc is not on PATH: the native-host tests need a C compiler")
    exe = Path(out_dir) / "fmu_host"
    cmd = [gcc, "-std=c99", "-D_GNU_SOURCE", "-O2", "-Wall", "-Wextra", "-Werror",
           f"-I{fmi_headers()}", str(HOST_SOURCE), "-o", str(exe), "-ldl"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeHostError(f"compiling the native host failed:\n{proc.stderr}")
    return exe


def contract_lines(contract: str) -> tuple[list[str], str]:
    """The Linux ``export`` lines and the one-line environment check of a runtime contract text."""
    exports = [ln for ln in contract.splitlines() if ln.startswith("export ")]
    checks = [ln for ln in contract.splitlines() if ln.startswith("python3 -c ")]
    if len(exports) != 2 or len(checks) != 1:
        raise NativeHostError("the runtime contract has no two 'export' lines and one check line")
    return exports, checks[0]


def _bash_env(python_bin: Path, script: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in _SCRUBBED}
    env["PATH"] = f"{python_bin}{os.pathsep}{env.get('PATH', '')}"
    return subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True)


def documented_environment(contract: str, python_bin: Path) -> dict[str, str]:
    """The environment that the contract's ``export`` lines make, ``python3`` being in ``python_bin``."""
    exports, _ = contract_lines(contract)
    proc = _bash_env(python_bin, "set -e\n" + "\n".join(exports) + "\nenv -0\n")
    if proc.returncode != 0:
        raise NativeHostError(f"the documented exports failed:\n{proc.stderr}")
    env = dict(item.split("=", 1) for item in proc.stdout.split("\0") if "=" in item)
    for key in ("LD_PRELOAD", "PYTHONPATH"):
        if not env.get(key):
            raise NativeHostError(f"the documented exports left {key} empty")
    return env


def run_environment_check(contract: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """Run the contract's one-line check in ``env`` (the tool's environment)."""
    _, check = contract_lines(contract)
    return subprocess.run(["bash", "-c", check], env=env, capture_output=True, text=True)


def fmu_documentation(fmu: Path) -> str:
    """The text of ``documentation/index.html`` inside an FMU, HTML entities decoded."""
    with zipfile.ZipFile(fmu) as z:
        return html.unescape(z.read("documentation/index.html").decode("utf-8"))


# ---------------------------------------------------------------------------- inputs
def scalar_variables(md: Any, causality: str) -> list[Any]:
    return [v for v in md.modelVariables if v.causality == causality and v.type in SCALAR_TYPES]


def _start(v: Any) -> float:
    s = v.start
    if v.type == "Boolean":
        return 1.0 if str(s).lower() in ("true", "1") else 0.0
    return float(s) if s not in (None, "") else 0.0


def excitation(md: Any, steps: int, h: float) -> tuple[list[str], np.ndarray]:
    """Deterministic inputs for every step: Reals move around their start values, others hold them.

    Row k is set before the step from t_k = k h.  The Real perturbation is
    1 % of (1 + |start|), a different frequency and phase per input, so every
    input channel carries its own signal and a crossed wire would show.
    """
    ins = scalar_variables(md, "input")
    rows = np.empty((steps, len(ins)))
    for i, v in enumerate(ins):
        s = _start(v)
        if v.type == "Real":
            w = 0.5 + 0.37 * i
            rows[:, i] = [s + 0.01 * (1.0 + abs(s)) * math.sin(w * k * h + i) for k in range(steps)]
        else:
            rows[:, i] = s
    return [v.name for v in ins], rows


# ---------------------------------------------------------------------------- the two hosts
@dataclass(frozen=True)
class HostRun:
    """One run of an FMU: the output table (first column time), its columns and the host's log."""

    returncode: int
    columns: list[str]
    table: np.ndarray
    log: str


def run_native(host: Path, fmu: Path, workdir: Path, env: dict[str, str], steps: int, h: float,
               inputs: Sequence[str] = (), rows: np.ndarray | None = None,
               outputs: Sequence[str] | None = None, logging: bool = True,
               timeout: float = 600.0, instance: str = "native") -> HostRun:
    """Run ``fmu`` for ``steps`` steps of ``h`` in the native C host; outputs default to all outputs."""
    md = read_model_description(str(fmu))
    unzip = Path(workdir) / fmu.stem
    if unzip.exists():
        shutil.rmtree(unzip)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzip)
    mid = md.coSimulation.modelIdentifier
    lib = unzip / "binaries" / "linux64" / f"{mid}.so"
    by_name = {v.name: v for v in md.modelVariables}
    outs = list(outputs) if outputs is not None else [v.name for v in scalar_variables(md, "output")]
    lines = [f"library {lib}", f"guid {md.guid}", f"resources {(unzip / 'resources').as_uri()}",
             f"instance {instance}", f"logging {int(logging)}", f"step {h!r}", f"steps {steps}"]
    lines += [f"output {by_name[n].type[0]} {by_name[n].valueReference} {n}" for n in outs]
    lines += [f"input {by_name[n].type[0]} {by_name[n].valueReference}" for n in inputs]
    if rows is not None and len(inputs):
        lines += ["row " + " ".join(repr(float(x)) for x in r) for r in rows]
    plan = unzip / "plan.txt"
    plan.write_text("\n".join(lines) + "\n", encoding="utf-8")
    proc = subprocess.run([str(host), str(plan)], env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=workdir)
    text = proc.stdout.strip().splitlines()
    columns = text[0].split(",") if text else []
    table = np.array([[float(x) for x in ln.split(",")] for ln in text[1:]], dtype=float)
    table = table.reshape(len(text) - 1, len(columns)) if columns else np.zeros((0, 0))
    return HostRun(proc.returncode, columns, table, proc.stderr)


def run_fmpy(fmu: Path, steps: int, h: float, inputs: Sequence[str] = (), rows: np.ndarray | None = None,
             outputs: Sequence[str] | None = None) -> HostRun:
    """The same calling sequence through fmpy, in a fresh interpreter (``fmu_driver.isolated``).

    Inputs are held from the last row when there are fewer rows than steps,
    as the C host does; booleans and integers are passed with their FMI type.
    """
    from fmu_driver import isolated, run_sequence

    md = read_model_description(str(fmu))
    by_name = {v.name: v for v in md.modelVariables}
    outs = list(outputs) if outputs is not None else [v.name for v in scalar_variables(md, "output")]

    def typed(name: str, x: float) -> Any:
        t = by_name[name].type
        return float(x) if t == "Real" else (int(x) if t == "Integer" else bool(x))

    seq = [{n: typed(n, x) for n, x in zip(inputs, rows[min(k, len(rows) - 1)], strict=True)}
           if rows is not None and len(inputs) else {} for k in range(steps)]
    res = isolated(run_sequence, fmu, seq, outs, h)
    if res["error"]:
        raise RuntimeError(f"fmpy run of {fmu.name} failed at step {res['failed_at']}: {res['error']}")
    t = np.arange(steps + 1, dtype=float)[:, None] * h
    log = "\n".join(f"status={s}: {m}" for s, m in res["log"])
    return HostRun(0, ["time", *outs], np.hstack([t, res["outputs"]]), log)
