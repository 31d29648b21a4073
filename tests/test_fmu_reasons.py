"""An FMU that refuses says why, and the Plant alone trims for what it is given."""

from __future__ import annotations

import functools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmu_driver import fresh_env

# (FMU, variable, value, what the reason must say)
REFUSALS = [
    ("Plant", "vx0", "nan", "parameter 'vx0' = nan is not finite"),
    ("Scenario", "scenario", "7", "parameter 'scenario' = 7 is above its maximum 3"),
    ("Plant", "mass.m", "-1", "'mass.m' = -1"),
]
GENERIC = "PyObject_CallMethod"  # pythonfmu's own words when it lost the reason


@pytest.mark.fmu
@pytest.mark.parametrize(("fmu", "name", "value", "reason"), REFUSALS)
def test_fmpy_simulate_shows_the_reason_without_debug_logging(built_fmus, tmp_path, fmu, name, value, reason):
    """FMI 2.0 section 2.1.5: loggingOn switches debug logging; an error still reaches the logger."""
    fmpy_cli = Path(sys.executable).with_name("fmpy")  # the command users run
    proc = subprocess.run([str(fmpy_cli), "simulate", str(built_fmus[fmu]),
                           "--start-values", name, value, "--fmi-logging"], cwd=tmp_path, env=fresh_env(),
                          capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0, out[-2000:]
    assert reason in out, out[-3000:]
    assert "fmi2ExitInitializationMode" in out  # refused at the end of initialisation, as fmi2Fatal
    for line in out.splitlines():
        assert not (GENERIC in line and "unknown error" in line), line


@pytest.mark.fmu
@pytest.mark.parametrize(("fmu", "name", "value", "reason"), REFUSALS)
def test_a_logging_host_gets_the_reason_before_the_failure(built_fmus, fmu, name, value, reason):
    log = _refused_log(str(built_fmus[fmu]), name, value)
    errors = [m for status, m in log if status >= 3]
    assert errors and reason in errors[0], log


def _refused_log(fmu: str, name: str, value: str) -> list[tuple[int, str]]:
    from fmu_driver import FmuRunner

    md = read_model_description(fmu)
    typ = next(v.type for v in md.modelVariables if v.name == name)
    log: list[tuple[int, str]] = []
    try:
        FmuRunner(fmu, start={name: float(value) if typ == "Real" else int(value)}, log=log)
    except Exception:
        return log
    raise AssertionError(f"{name} = {value} was accepted")


# ---------------------------------------------------------------------------- the Plant alone
TRIM_RUN = 5.0  # s of open-loop flight from the trim


@pytest.mark.fmu
@pytest.mark.parametrize("start", [{"vx0": 25.0}, {"mass.m": 6.0}, {"vx0": 15.0, "mass.m": 4.5}])
def test_the_plant_alone_flies_the_trim_of_its_parameters(built_fmus, start):
    """Inputs the host never sets hold the trim for the given speed and mass: the flight stays steady."""
    res = _simulate_plant(str(built_fmus["Plant"]), tuple(start.items()))
    default = _simulate_plant(str(built_fmus["Plant"]), ())
    v0 = start.get("vx0", 20.0)
    assert res["V"][0] == pytest.approx(v0, rel=1e-12)
    for name in ("V", "alpha", "theta", "gamma"):
        assert np.ptp(res[name]) < 1e-9, f"{name} drifts by {np.ptp(res[name]):.3g} from the trim"
    assert np.abs(res["q"]).max() < 1e-9 and abs(res["z"][-1]) < 1e-6
    # a real re-trim: speed or weight moves the trimmed angle of attack
    assert abs(res["alpha"][0] - default["alpha"][0]) > math.radians(0.5)


@pytest.mark.fmu
def test_the_plants_declared_input_starts_are_the_default_trim(built_fmus):
    """FMI fixes an input's start in the model description: it stays the 20 m/s trim."""
    from microraptor.plant import CMD_NAMES
    from microraptor.trim import trim

    md = read_model_description(str(built_fmus["Plant"]))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "input" and v.type == "Real"}
    for name, value in zip(CMD_NAMES, trim((20.0, 0.0, 0.0), fan_on=False).commands, strict=False):
        if name in starts:
            assert starts[name] == pytest.approx(float(value), rel=1e-12, abs=1e-15), name


@functools.cache
def _simulate_plant(fmu: str, start: tuple[tuple[str, float], ...]) -> dict[str, np.ndarray]:
    from fmpy import simulate_fmu

    res = simulate_fmu(fmu, start_values=dict(start), stop_time=TRIM_RUN, output_interval=0.1)
    return {n: np.asarray(res[n]) for n in res.dtype.names}

