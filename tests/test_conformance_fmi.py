"""The master against the FMI 2.0 Co-Simulation text, one test per clause, each citing its section.

Every test runs the ``Strict`` C FMU of :mod:`cfmu` (compiled here with gcc), which checks
its communication points strictly and answers ``fmi2DoStep`` with the status it is told to.
The runs are a few steps long, except the exact-step one (1,000 steps of a C FMU).
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
import pytest
from cfmu import STRICT_CONNECTORS, STRICT_MODES, STRICT_TOLERANCE, build_strict_fmu, have_gcc

from orchestration import ssd_writer as w
from orchestration import ssp
from orchestration.cli import main
from orchestration.results import read_csv, read_parquet
from orchestration.run import RunFailed, simulate
from orchestration.slave import EarlyEnd

H = 0.1
STOP = 1.0
AT = 0.5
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


def trace_of(path: Path) -> dict[str, list[str]]:
    calls: dict[str, list[str]] = {}
    for line in path.read_text().splitlines() if path.exists() else ():
        name, call = line.split()
        calls.setdefault(name, []).append(call)
    return calls


def grid(n: int, step: float = H) -> np.ndarray:
    return np.array([round(k * step * NS) / NS for k in range(n)])


# ----------------------------------------------------------------------------- 4.2.3 fmi2Discard
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_discard_with_terminated_ends_the_run_at_the_last_common_point(
        tmp_path: Path, strict: dict[str, Path], algorithm: str) -> None:
    """FMI 2.0 section 4.2.3: ``fmi2DoStep`` returned ``fmi2Discard`` and
    ``fmi2GetBooleanStatus(fmi2Terminated)`` is true: the slave wants to terminate the
    simulation (``fmi2LastSuccessfulTime`` says when).  The run ends normally at the step's
    start, the last communication point every FMU completed, with every row up to it kept,
    and says when and at whose request: in the RunResult, the summary and the Parquet metadata.
    """
    ssd = write_system(tmp_path, strict["variable"])
    trace, out = tmp_path / "trace.txt", tmp_path / "r.parquet"
    values = starts(S__mode=STRICT_MODES["terminate"], S__at=AT,
                    **{f"{n}__trace": trace for n in "ASB"}, **{f"{n}__grid_ns": round(H * NS) for n in "ASB"})
    run = simulate(ssp.load(ssd), algorithm=algorithm, output_file=out, start_values=values, progress=False)
    assert run.ended_early == EarlyEnd(AT, "S", AT)
    assert run.summary.ok and run.summary.early_end == run.ended_early and run.summary.steps == 5
    assert "ended early at t = 0.5 s: Component 'S' asked to end the simulation" in run.summary.format()
    n = round(AT / H) + 1  # the rows 0, 0.1, ..., 0.5
    np.testing.assert_array_equal(run.result["time"], grid(n))
    kept = read_parquet(out)
    np.testing.assert_array_equal(kept["time"], grid(n))
    # the rows are the FMUs' own: each stepped exactly to the grid, nothing past 0.5 s is recorded
    for name in "ASB":
        np.testing.assert_array_equal(kept[f"{name}.t_end"], grid(n))
        np.testing.assert_array_equal(kept[f"{name}.n"], np.arange(n))
    import pyarrow.parquet as pq

    meta = {k.decode(): v.decode() for k, v in pq.read_schema(out).metadata.items()}
    assert meta["complete"] == "True" and meta["ended_early"] == "True"
    assert float(meta["end_time"]) == AT and meta["ended_by"] == "S"
    # every instance terminated and freed (FMI 2.0 allows fmi2Terminate after fmi2Discard)
    assert trace_of(trace) == {n: ["terminate", "free"] for n in "ASB"}


def test_an_fmu_that_shortens_its_step_ends_the_run_and_the_command_line_exits_0(
        tmp_path: Path, strict: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """FMI 2.0 section 4.2.3: a slave that computed only part of the step (up to its own end,
    ``fmi2LastSuccessfulTime`` inside the step) and wants to terminate returns ``fmi2Discard``
    with ``fmi2Terminated`` true.  ``microraptor run`` exits 0 and its summary says so.
    """
    ssd = write_system(tmp_path, strict["variable"], names=("S",))
    out = tmp_path / "r.csv"
    code = main(["run", str(ssd), "--output-file", str(out), "--no-progress",
                 "--start", f"S.mode={STRICT_MODES['shorten']}", "--start", "S.at=0.55"])
    printed, err = capsys.readouterr()
    assert code == 0, err
    assert re.search(r"ended early at t = 0\.5 s: Component 'S' asked to end the simulation \(fmi2Terminated; "
                     r"its last successful time 0\.55 s\)", printed), printed
    assert "5 steps of 0.1 s" in printed
    np.testing.assert_array_equal(read_csv(out)["time"], grid(6))


def test_a_campaign_row_says_the_run_ended_early_when_and_at_whose_request(
        tmp_path: Path, strict: dict[str, Path]) -> None:
    """FMI 2.0 section 4.2.3: an early end at a slave's request is a completed run, so a
    campaign counts it as no failure; its row's status says it ended early and its ``error``
    cell when and at whose request, and the row covers the time that was simulated.
    """
    from orchestration import campaign as cp

    ssd = write_system(tmp_path, strict["variable"], names=("S",))
    spec = cp.RunSpec("c", 0, "v", 0, 1, str(ssd),
                      (("S.mode", STRICT_MODES["terminate"]), ("S.at", AT)), cp.Metrics())
    row = cp.execute_run(spec)
    assert row["status"] == cp.STATUS_ENDED_EARLY, row
    assert row["error"] == "ended early at t = 0.5 s at the request of 'S'"
    assert row["sim_time"] == AT and row["steps"] == 5


def test_discard_without_terminated_stays_an_error(tmp_path: Path, strict: dict[str, Path],
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """FMI 2.0 section 4.2.3: ``fmi2Discard`` without ``fmi2Terminated`` means the step was not
    computed as asked; this master does not retry it, so the run fails, in one line naming the
    component, the function, the step and the time, with the rows up to the step kept.
    """
    ssd = write_system(tmp_path, strict["variable"], names=("S", "B"))
    out = tmp_path / "r.csv"
    code = main(["run", str(ssd), "--output-file", str(out), "--no-progress", "--quiet",
                 "--start", f"S.mode={STRICT_MODES['discard']}", "--start", f"S.at={AT}"])
    _, err = capsys.readouterr()
    assert code == 1
    assert len(err.strip().splitlines()) == 1, err
    assert re.search(r"Component 'S': fmi2DoStep returned Discard \(step 0\.5 s \+ 0\.1 s\) at t = 0\.5 s; "
                     r"last FMU message: \[Warning\] step from t = 0\.5 s discarded", err), err
    np.testing.assert_array_equal(read_csv(out)["time"], grid(6))


# ----------------------------------------------------------------------------- 2.1.3 status codes
def test_warning_is_logged_and_the_run_goes_on(tmp_path: Path, strict: dict[str, Path],
                                               caplog: pytest.LogCaptureFixture) -> None:
    """FMI 2.0 section 2.1.3: ``fmi2Warning``, "everything worked fine, but a warning
    message was logged": the master logs it, naming the component, the function and the
    time, and the run goes on to its stop time.
    """
    ssd = write_system(tmp_path, strict["variable"], names=("S", "B"))
    with caplog.at_level(logging.WARNING, logger="orchestration.slave"):
        run = simulate(ssp.load(ssd), start_values=starts(S__mode=STRICT_MODES["warning"], S__at=AT),
                       progress=False)
    assert run.ended_early is None and run.summary.ok
    np.testing.assert_array_equal(run.result["time"], grid(11))
    np.testing.assert_array_equal(run.result["S.n"], np.arange(11))
    logged = [r.getMessage() for r in caplog.records]
    for t in ("0.5", "0.6", "0.9"):
        assert f"S: fmi2DoStep returned Warning at t = {t} s" in logged, logged
        assert f"S: [Warning] injected warning at t = {t}" in logged, logged
    assert not any("at t = 0.4 s" in m for m in logged)


def test_pending_is_refused_clearly(tmp_path: Path, strict: dict[str, Path],
                                    capsys: pytest.CaptureFixture[str]) -> None:
    """FMI 2.0 sections 2.1.3 and 4.2.3: ``fmi2Pending`` means the slave runs the step
    asynchronously.  This master steps synchronously: it cancels the step (``fmi2CancelStep``),
    frees the instance without ``fmi2Terminate``, and fails in one line that says so.
    """
    ssd = write_system(tmp_path, strict["variable"], names=("S", "B"))
    trace, out = tmp_path / "trace.txt", tmp_path / "r.csv"
    code = main(["run", str(ssd), "--output-file", str(out), "--no-progress", "--quiet",
                 "--start", f"S.mode={STRICT_MODES['pending']}", "--start", f"S.at={AT}",
                 "--start", f"S.trace={trace}", "--start", f"B.trace={trace}"])
    _, err = capsys.readouterr()
    assert code == 1
    assert len(err.strip().splitlines()) == 1, err
    assert ("Component 'S': fmi2DoStep returned Pending (step 0.5 s + 0.1 s: an asynchronous step, which "
            "this master does not support; cancelled) at t = 0.5 s") in err, err
    assert trace_of(trace) == {"S": ["cancel", "free"], "B": ["terminate", "free"]}
    np.testing.assert_array_equal(read_csv(out)["time"], grid(6))


def test_pending_with_the_python_api_is_a_run_failure(tmp_path: Path, strict: dict[str, Path]) -> None:
    """FMI 2.0 section 2.1.3: the refusal of ``fmi2Pending`` is a failed run, not an early end."""
    ssd = write_system(tmp_path, strict["variable"], names=("S",))
    with pytest.raises(RunFailed, match="returned Pending") as info:
        simulate(ssp.load(ssd), start_values=starts(S__mode=STRICT_MODES["pending"], S__at=0.2), progress=False)
    assert info.value.partial.ended_early is None and not info.value.partial.summary.ok
    np.testing.assert_array_equal(info.value.partial.result["time"], grid(3))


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
    assert run.summary.ok and run.ended_early is None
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
