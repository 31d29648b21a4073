"""Faults during a run: FMI error statuses, NaN, exceptions and divergence stop the run cleanly.

The fault-injecting C FMU (:mod:`faultfmu`) is run as two instances ``A -> B``
through ``microraptor run``.  For every injected fault the run must end with
exit status 1 and one line naming the component, the function or variable and
the simulation time; the rows up to the last good step must be on disk and
readable; every instance must be freed, and terminated wherever FMI 2.0
allows it (after ``fmi2Error``, and before initialisation ends, it allows only
``fmi2FreeInstance``; after ``fmi2Fatal``, no call at all, so that one
instance is abandoned); and the host process must exit with status 1, not crash.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from faultfmu import CONNECTORS, FAULTS, build_faulty_fmu

from orchestration import ssd_writer as w
from orchestration.cli import main
from orchestration.results import read_csv

ROOT = Path(__file__).resolve().parent.parent
H = 0.1
STOP = 1.0
FAULT_AT = 0.5
TIME_EXACT = 1e-12
"""Recorded times are integer ticks / 1e9: equal to k * H up to round-off."""


@pytest.fixture(scope="module")
def faulty(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_faulty_fmu(tmp_path_factory.mktemp("faulty"))


def connectors() -> tuple[w.ConnectorSpec, ...]:
    return tuple(w.ConnectorSpec(n, k, t) for n, k, t in CONNECTORS)


def write_pair(folder: Path, faulty: Path, names: tuple[str, str] = ("A", "B"),
               connections: tuple[w.ConnectionSpec, ...] | None = None) -> Path:
    (folder / "Faulty.fmu").write_bytes(faulty.read_bytes())
    a, b = names
    comps = (w.ComponentSpec(a, "Faulty.fmu", connectors()), w.ComponentSpec(b, "Faulty.fmu", connectors()))
    conns = connections or (w.ConnectionSpec(a, "y", b, "u"),)
    spec = w.SystemSpec("pair", comps, conns, stop_time=STOP, base_step_size=H, execution_order=names)
    return w.write_ssd(spec, folder / "pair.ssd")


def trace_of(path: Path) -> dict[str, list[str]]:
    calls: dict[str, list[str]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            name, call = line.split()
            calls.setdefault(name, []).append(call)
    return calls


def run_cli(ssd: Path, out: Path, starts: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    args = ["run", str(ssd), "--output-file", str(out), "--no-progress", "--quiet"]
    for s in starts:
        args += ["--start", s]
    code = main(args)
    _, err = capsys.readouterr()
    return code, err


# fault -> (faulty element, message pattern, time of the last recorded row, terminated after the fault?)
RUN_FAULTS = {
    "step_error": ("A", r"Component 'A': fmi2DoStep returned Error \(step 0\.5 s \+ 0\.1 s\) at t = 0\.5 s; "
                        r"last FMU message: \[Error\] injected fmi2Error in fmi2DoStep at t = 0\.5",
                   0.5, False),
    "step_discard": ("A", r"Component 'A': fmi2DoStep returned Discard \(step 0\.5 s \+ 0\.1 s\) "
                          r"at t = 0\.5 s", 0.5, True),
    "step_fatal": ("A", r"Component 'A': fmi2DoStep returned Fatal \(step 0\.5 s \+ 0\.1 s\) at t = 0\.5 s",
                   0.5, False),
    "nan_output": ("A", r"Component 'A': variable 'y' is nan at t = 0\.5 s \(diverged\)", 0.4, True),
    "get_error": ("A", r"Component 'A': fmi2GetReal returned Error for y, yf at t = 0\.5 s; last FMU "
                       r"message: \[Error\] injected: variable y cannot be computed", 0.4, False),
    "set_error": ("B", r"Component 'B': fmi2SetReal returned Error for u = [0-9.e+-]+ at t = 0\.5 s; "
                       r"last FMU message: \[Error\] injected: input u = [0-9.e+-]+ refused", 0.5, False),
    "init_error": ("A", r"Component 'A': fmi2ExitInitializationMode returned Error at t = 0 s; last FMU "
                        r"message: \[Error\] injected: parameter rate rejected at initialisation",
                   None, False),
}


@pytest.mark.parametrize("fault", list(RUN_FAULTS))
def test_fault_stops_the_run_keeps_results_and_frees_every_instance(
        tmp_path: Path, faulty: Path, fault: str, capsys: pytest.CaptureFixture[str]) -> None:
    element, pattern, last_t, terminated = RUN_FAULTS[fault]
    ssd = write_pair(tmp_path, faulty)
    trace, out = tmp_path / "trace.txt", tmp_path / "r.csv"
    code, err = run_cli(ssd, out, [f"{element}.fault={FAULTS[fault]}", f"{element}.fault_at={FAULT_AT}",
                                   "A.rate=0.5", "A.y0=1", f"A.trace={trace}", f"B.trace={trace}"], capsys)
    assert code == 1
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert re.search(pattern, err), err
    # the results up to the last good step are on disk, complete and readable, and the line says so
    r = read_csv(out)
    if last_t is None:
        assert len(r) == 0  # failed before the first point: a header, no rows
        assert f"{out} holds no rows" in err
    else:
        assert f"results up to t = {r['time'][-1]:g} s kept in {out}" in err
        n = round(last_t / H) + 1
        assert len(r) == n
        np.testing.assert_allclose(r["time"], np.arange(n) * H, rtol=0, atol=TIME_EXACT)
        # and they are the model's numbers: Euler on y' = rate y (A has no input), from y0 = 1
        assert r["A.y"] == pytest.approx(1.05 ** np.arange(n), rel=1e-12)
        assert np.all(np.isfinite(r["B.y"]))
    # every instance freed once; terminated unless FMI forbids it for the instance that failed
    calls = trace_of(trace)
    assert set(calls) == {"A", "B"}
    for name, seq in calls.items():
        healthy = name != element
        if fault == "step_fatal" and not healthy:  # FMI 2.0: no call at all after fmi2Fatal
            assert "free" not in seq and "terminate" not in seq, seq
            _abandoned_folder_goes_at_exit(name)
            continue
        assert seq.count("free") == 1 and seq[-1] == "free", (name, seq)
        may_terminate = last_t is not None and (healthy or terminated)
        assert seq.count("terminate") == (1 if may_terminate else 0), (name, seq)


def _abandoned_folder_goes_at_exit(name: str) -> None:
    """The abandoned instance's extraction folder is kept while its library is loaded, removed at exit."""
    from orchestration import slave as master  # the slave adapter keeps the abandoned instances

    mine = [d for d in master._ABANDONED_DIRS if Path(d).name.startswith(f"fmu_{name}_")]
    assert mine and all(Path(d).is_dir() for d in mine), master._ABANDONED_DIRS
    master._remove_abandoned_dirs()  # what the exit handler does
    assert not any(Path(d).exists() for d in mine) and not master._ABANDONED_DIRS


def test_failed_instantiation_frees_the_instances_already_made(tmp_path: Path, faulty: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    ssd = write_pair(tmp_path, faulty, names=("B", "A_null"))
    trace, out = tmp_path / "trace.txt", tmp_path / "r.csv"
    code, err = run_cli(ssd, out, [f"B.trace={trace}"], capsys)
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert re.search(r"Component 'A_null': fmi2Instantiate failed; last FMU message: \[Error\] injected: "
                     r"fmi2Instantiate returns NULL", err), err
    assert trace_of(trace) == {"B": ["instantiate", "free"]}  # in initialisation mode: freed, not terminated
    assert len(read_csv(out)) == 0


def test_a_warning_is_logged_and_the_run_goes_on(tmp_path: Path, faulty: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    ssd = write_pair(tmp_path, faulty)
    trace, out = tmp_path / "trace.txt", tmp_path / "r.csv"
    code, err = run_cli(ssd, out, [f"A.fault={FAULTS['step_warning']}", f"A.fault_at={FAULT_AT}",
                                   f"A.trace={trace}", f"B.trace={trace}"], capsys)
    assert code == 0, err
    assert len(read_csv(out)) == round(STOP / H) + 1
    assert all(seq == ["instantiate", "exit_init", "terminate", "free"] for seq in trace_of(trace).values())


def test_diverging_closed_loop_is_stopped_at_its_envelope(tmp_path: Path, faulty: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """A -> B -> A with positive feedback grows without bound; an mr:Envelope bound stops it."""
    y_max = 50.0
    ssd = write_pair(tmp_path, faulty, connections=(w.ConnectionSpec("A", "y", "B", "u"),
                                                    w.ConnectionSpec("B", "y", "A", "u")))
    text = ssd.read_text().replace(
        "<ssd:Annotations>",
        '<ssd:Annotations><ssc:Annotation type="org.microraptor.cosim"><mr:Envelope>'
        f'<mr:Bound element="A" variable="y" min="-{y_max}" max="{y_max}"/></mr:Envelope></ssc:Annotation>',
        1)
    ssd.write_text(text)
    trace, out = tmp_path / "trace.txt", tmp_path / "r.csv"
    code, err = run_cli(ssd, out, ["A.rate=5", "B.rate=5", "A.y0=1", "B.y0=1", f"A.trace={trace}",
                                   f"B.trace={trace}", "A.fault_at=-1"], capsys)
    assert code == 1 and len(err.strip().splitlines()) == 1
    m = re.search(r"Component 'A': variable 'y' = ([0-9.e+]+) is above its bound max = 50 at t = ([0-9.]+) s "
                  r"\(diverged; envelope declared at .*pair\.ssd:\d+\)", err)
    assert m, err
    value, t_fail = float(m.group(1)), float(m.group(2))
    r = read_csv(out)
    assert value > y_max and np.all(np.abs(r["A.y"]) <= y_max)  # stopped at the first step outside
    assert t_fail == pytest.approx(r["time"][-1] + H, abs=TIME_EXACT)
    assert r["A.y"][-1] > r["A.y"][0] * 10  # it was diverging, not failing for another reason
    assert all(seq[-2:] == ["terminate", "free"] for seq in trace_of(trace).values())


PY_FMU = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class {cls}(Fmi2Slave):
    """Raises a Python exception in do_step from t >= 0.3 s on."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if current_time >= 0.3 - 1e-9:
            raise ZeroDivisionError("injected exception in do_step")
        self.y += step_size
        return True
'''


def test_python_fmu_raising_in_do_step(tmp_path: Path) -> None:
    """A pythonfmu FMU (not ours) that raises: the run stops naming it and the time, rows kept.

    Run in a fresh process: the FMU embeds its classes in the host's interpreter.
    """
    from pythonfmu.builder import FmuBuilder

    cls = "ReliabilityRaiser"  # a module name unique to this test: pythonfmu FMUs share sys.modules
    script = tmp_path / f"{cls.lower()}_fmu.py"
    script.write_text(textwrap.dedent(PY_FMU.format(cls=cls)))
    fmu = Path(FmuBuilder.build_FMU(script, dest=tmp_path))
    spec = w.SystemSpec("raiser", (w.ComponentSpec("R", fmu.name, (w.ConnectorSpec("y", "output"),)),), (),
                        stop_time=STOP, base_step_size=H)
    w.write_ssd(spec, tmp_path / "raiser.ssd")
    proc = subprocess.run([sys.executable, "-m", "orchestration.cli", "run", "raiser.ssd", "--output-file",
                           "r.csv", "--no-progress", "--quiet"], cwd=tmp_path, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    err = proc.stderr
    assert proc.returncode == 1, (proc.returncode, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert re.search(r"Component 'R': fmi2DoStep returned (Error|Discard|Fatal) \(step 0\.3 s \+ 0\.1 s\) "
                     r"at t = 0\.3 s", err), err
    r = read_csv(tmp_path / "r.csv")
    assert r["time"][-1] == pytest.approx(0.3, abs=TIME_EXACT)
    assert r["R.y"] == pytest.approx(np.arange(4) * H, rel=1e-12)
