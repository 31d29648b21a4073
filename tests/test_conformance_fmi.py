"""The master against the FMI 2.0 Co-Simulation text, one test per clause, each citing its section.

Every test runs the ``Strict`` C FMU of :mod:`cfmu` (compiled here with gcc), which checks
its communication points strictly.
The runs are a few steps long, except the exact-step one (1,000 steps of a C FMU).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cfmu import STRICT_CONNECTORS, STRICT_TOLERANCE, build_strict_fmu, have_gcc

from orchestration import ssd_writer as w
from orchestration import ssp
from orchestration.run import simulate

H = 0.1
STOP = 1.0
NS = 1_000_000_000


@pytest.fixture(scope="module")
def strict(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    if not have_gcc():
        pytest.fail("gcc is needed to build the C test FMUs")
    out = tmp_path_factory.mktemp("strict")
    return {"variable": build_strict_fmu(out), "fixed": build_strict_fmu(out, variable_steps=False)}


def connectors() -> tuple[w.ConnectorSpec, ...]:
    return tuple(w.ConnectorSpec(n, k, t) for n, k, t in STRICT_CONNECTORS)


def write_system(folder: Path, fmu: Path, names: tuple[str, ...] = ("A", "S", "B"), *,
                 hints: dict[str, float] | None = None, start: float = 0.0, stop: float = STOP,
                 step: float = H) -> Path:
    """``names`` in a chain (each one's ``t_end`` into the next one's ``u``), run in that order."""
    (folder / fmu.name).write_bytes(fmu.read_bytes())
    comps = tuple(w.ComponentSpec(n, fmu.name, connectors(), step_size_hint=(hints or {}).get(n)) for n in names)
    conns = tuple(w.ConnectionSpec(a, "t_end", b, "u") for a, b in zip(names, names[1:], strict=False))
    spec = w.SystemSpec("strict", comps, conns, start_time=start, stop_time=stop, base_step_size=step,
                        execution_order=names)
    return w.write_ssd(spec, folder / "strict.ssd")


def starts(**values: object) -> list[ssp.ParameterValue]:
    return [ssp.parse_start_value(f"{k.replace('__', '.')}={v}") for k, v in values.items()]


def grid(n: int, step: float = H) -> np.ndarray:
    return np.array([round(k * step * NS) / NS for k in range(n)])


# ----------------------------------------------------------------------------- 2.1.6 stop time
def test_every_step_ends_exactly_on_the_next_grid_point_and_the_last_on_the_stop_time(
        tmp_path: Path, strict: dict[str, Path]) -> None:
    """FMI 2.0 section 2.1.6: with ``stopTimeDefined``, computing past ``stopTime`` is an error
    of the FMU.  On the grid 0.029 s, 0.029001 s, ..., 0.03 s (step 1e-6 s), the nominal step
    lands ``t + h`` off the grid at some points and the last one at 0.030000000000000002 s,
    past the stop time; the master's steps land every ``fl(t + h)`` on the grid the FMU checks.
    """
    step_ns, t0_ns, stop_ns = 1000, 29_000_000, 30_000_000
    nominal = [(t0_ns + k * step_ns) / NS + step_ns / NS for k in range(1000)]
    exact = [(t0_ns + (k + 1) * step_ns) / NS for k in range(1000)]
    assert nominal[-1] == 0.030000000000000002 > 0.03  # what the FMU would have been handed
    assert sum(a != b for a, b in zip(nominal, exact, strict=True)) > 100
    ssd = write_system(tmp_path, strict["variable"], names=("S",), start=0.029, stop=0.03, step=1e-6)
    run = simulate(ssp.load(ssd), start_values=starts(S__grid_ns=step_ns), progress=False)
    assert run.summary.ok
    assert run.result["S.n"][-1] == 1000
    assert run.result["S.t_end"][-1] == 0.03 == stop_ns / NS  # the stop time, to the bit
    np.testing.assert_array_equal(run.result["S.t_end"], [t0_ns / NS, *exact])


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_slower_element_steps_on_its_own_grid_and_its_last_step_is_cut_at_the_stop_time(
        tmp_path: Path, strict: dict[str, Path], algorithm: str) -> None:
    """FMI 2.0 section 2.1.6: no FMU computes past ``stopTime``.  An element stepping every
    third base step lands on every multiple exactly; its last step, which a whole multiple
    would take past the stop time (10 base steps), is cut at it, and its outputs published there.
    """
    ssd = write_system(tmp_path, strict["variable"], names=("F", "S"), hints={"S": 3 * H})
    run = simulate(ssp.load(ssd), algorithm=algorithm,
                   start_values=starts(F__grid_ns=round(H * NS), S__grid_ns=round(3 * H * NS)), progress=False)
    r = run.result
    assert run.summary.ok and r["S.n"][-1] == 4  # steps from 0, 0.3, 0.6 and 0.9 (cut at 1.0)
    np.testing.assert_array_equal(r["F.t_end"], grid(11))
    # where S's steps ended, as each row sees it: Gauss-Seidel reads S's outputs when its step is
    # taken, Jacobi publishes them when the step ends (the cut one at the stop time)
    seen = {"gauss-seidel": [0.0, 0.3, 0.3, 0.3, 0.6, 0.6, 0.6, 0.9, 0.9, 0.9, 1.0],
            "jacobi": [0.0, 0.0, 0.0, 0.3, 0.3, 0.3, 0.6, 0.6, 0.6, 0.9, 1.0]}
    np.testing.assert_array_equal(r["S.t_end"], seen[algorithm])


def test_a_stop_time_inside_the_step_of_a_fixed_step_fmu_is_refused(tmp_path: Path,
                                                                     strict: dict[str, Path]) -> None:
    """FMI 2.0 section 2.1.6 with ``canHandleVariableCommunicationStepSize="false"`` (section 4.3.1):
    the cut last step that 2.1.6 asks for is a step size the FMU cannot take, so the run is refused
    before any FMU code runs, naming the component, its step and the stop time.
    """
    ssd = write_system(tmp_path, strict["fixed"], names=("F", "S"), hints={"S": 3 * H})
    with pytest.raises(ssp.SspError, match=r"Component 'S': stop time 1 s is not a whole number of its steps "
                                           r"of 0\.3 s from t = 0 s, and its FMU cannot shorten the last one"):
        simulate(ssp.load(ssd), progress=False)
    assert simulate(ssp.load(ssd), stop_time=0.9, progress=False).summary.ok  # a whole number of steps runs


def test_the_default_experiment_tolerance_reaches_fmi2_setup_experiment(tmp_path: Path,
                                                                         strict: dict[str, Path]) -> None:
    """FMI 2.0 sections 2.1.6 (``fmi2SetupExperiment(toleranceDefined, tolerance, ...)``) and 2.2.5
    (``DefaultExperiment tolerance``): the master passes the FMU's declared tolerance.
    """
    ssd = write_system(tmp_path, strict["variable"], names=("S",))
    run = simulate(ssp.load(ssd), stop_time=0.2, progress=False)
    assert set(run.result["S.tol"]) == {STRICT_TOLERANCE}  # the FMU answers -1 when none is defined
