"""FMUs not built with pythonfmu through the master: a C FMU compiled here with gcc against fmpy's headers.

It runs alone and matches ``fmpy.simulate_fmu``; it runs wired to the
project's plant FMU; swapping its ``source`` for another FMU with the same
connectors needs no code change; an FMI error ends the run with a message
naming component, function and time, and keeps the rows recorded so far.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import fmpy
import numpy as np
import pytest
from cfmu import CONNECTORS, build_filter_fmu, have_gcc
from fmpy.util import read_csv

from orchestration import ssd_writer as w
from orchestration import ssp
from orchestration.run import RunFailed, simulate

ROOT = Path(__file__).resolve().parent.parent
H = 0.01
ROUNDOFF = 1e-12
"""Relative tolerance between two hosts stepping one FMU over the same points: the communication
times differ in the last bit (start + n * h as a float against integer ticks)."""

PARAMS = {"tau": 0.3, "k": 2, "amp": 1.0, "thr": 0.8, "y0": 0.1}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    if not have_gcc():
        pytest.fail("gcc is needed to build the C test FMUs")
    out = tmp_path_factory.mktemp("cfmus")
    return {v: build_filter_fmu(out, v) for v in ("exact", "euler")}


def filter_connectors() -> tuple[w.ConnectorSpec, ...]:
    return tuple(w.ConnectorSpec(n, k, t) for n, k, t in CONNECTORS)


def single_ssd(folder: Path, source: str, stop: float = 2.0) -> Path:
    w.write_ssv("filter", dict(PARAMS, label="c-filter"), folder / "filter.ssv")
    spec = w.SystemSpec("single", (w.ComponentSpec("F", source, filter_connectors(), "filter.ssv"),), (),
                        stop_time=stop, base_step_size=H)
    return w.write_ssd(spec, folder / "single.ssd")


def test_c_fmu_alone_matches_fmpy_simulate(tmp_path: Path, fmus: dict[str, Path]) -> None:
    fmu = tmp_path / "Filter.fmu"
    fmu.write_bytes(fmus["exact"].read_bytes())
    structure = ssp.load(single_ssd(tmp_path, "Filter.fmu"))
    u0 = 0.5
    ours = simulate(structure, start_values=[ssp.parse_start_value(f"F.u={u0}")], progress=False).result
    ref = fmpy.simulate_fmu(str(fmu), start_time=0.0, stop_time=2.0, output_interval=H,
                            start_values=dict(PARAMS, u=u0, label="c-filter"), output=["y", "n", "above"])
    assert len(ours) == len(ref) == 201
    np.testing.assert_allclose(ours["time"], ref["time"], rtol=ROUNDOFF, atol=ROUNDOFF)
    np.testing.assert_allclose(ours["F.y"], ref["y"], rtol=ROUNDOFF)
    np.testing.assert_array_equal(ours["F.n"], ref["n"])
    np.testing.assert_array_equal(ours["F.above"], ref["above"])
    assert set(ours["F.tag"]) == {"c-filter"}  # a String parameter in, a String output back
    # and both are the filter the FMU claims to be: y(t_k+1) = y + (1 - e^(-h/tau)) (k u + amp sin t_k - y)
    a = 1.0 - math.exp(-H / PARAMS["tau"])
    y = PARAMS["y0"]
    for i in range(200):
        y = y + a * (PARAMS["k"] * u0 + PARAMS["amp"] * math.sin(i * H) - y)
        assert ours["F.y"][i + 1] == pytest.approx(y, rel=ROUNDOFF)
    assert ours["F.above"].any() and not ours["F.above"].all()  # the Boolean output switches


def test_swapping_the_source_needs_no_code_change(tmp_path: Path, fmus: dict[str, Path]) -> None:
    for f in fmus.values():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    ssd = single_ssd(tmp_path, "Filter.fmu")
    exact = simulate(ssp.load(ssd), progress=False).result
    ssd.write_text(ssd.read_text().replace('source="Filter.fmu"', 'source="EulerFilter.fmu"'))
    euler = simulate(ssp.load(ssd), progress=False).result
    assert euler.dtype.names == exact.dtype.names
    # a different integrator: visibly different, but within the Euler error O(h / tau) of the same filter
    diff = np.max(np.abs(euler["F.y"] - exact["F.y"]))
    assert 1e-6 < diff < H / PARAMS["tau"]


def test_fmi_error_names_component_function_and_time_and_keeps_rows(tmp_path: Path,
                                                                    fmus: dict[str, Path]) -> None:
    (tmp_path / "Filter.fmu").write_bytes(fmus["exact"].read_bytes())
    structure = ssp.load(single_ssd(tmp_path, "Filter.fmu"))
    out = tmp_path / "partial.csv"
    with pytest.raises(RunFailed, match=r"Component 'F': fmi2DoStep returned Error .* at t = 0\.5 s.*"
                                        r"injected failure at t = 0\.5") as info:
        simulate(structure, start_values=[ssp.parse_start_value("F.fail_at=0.5")], output_file=out,
                 progress=False)
    partial = info.value.partial.result
    assert partial["time"][-1] == pytest.approx(0.5, rel=ROUNDOFF)  # the end of the last completed step
    rows = out.read_text().splitlines()
    assert rows[0].startswith('"time","F.y"') and len(rows) == 1 + len(partial)


def run_clean(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """Python in a fresh process: the project's FMUs refuse a process that imported the checkout's core."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


@pytest.mark.fmu
def test_c_fmu_wired_to_the_plant_fmu(tmp_path: Path, fmus: dict[str, Path],
                                      built_fmus: dict[str, Path]) -> None:
    """The C filter low-passes the plant's north position; the plant still matches fmpy.simulate_fmu."""
    (tmp_path / "Filter.fmu").write_bytes(fmus["exact"].read_bytes())
    (tmp_path / "Plant.fmu").write_bytes(built_fmus["Plant"].read_bytes())
    plant = next(c for c in w.closed_loop_components({n: f"{n}.fmu" for n in w.CLOSED_LOOP_ORDER})
                 if c.name == "Plant")
    stop, tau = 1.0, 0.2
    spec = w.SystemSpec("wired", (plant, w.ComponentSpec("F", "Filter.fmu", filter_connectors())),
                        (w.ConnectionSpec("Plant", "x", "F", "u"),), stop_time=stop, base_step_size=H,
                        execution_order=("Plant", "F"))
    w.write_ssd(spec, tmp_path / "wired.ssd")
    ours = run_clean(["-m", "orchestration.cli", "run", "wired.ssd", "--output-file", "ours.csv",
                      "--start", f"F.tau={tau}", "--record", "Plant.x,Plant.z,Plant.vz,F.y,F.above",
                      "--no-progress", "--quiet"], tmp_path)
    assert ours.returncode == 0, ours.stderr
    script = ("import fmpy, fmpy.util; fmpy.util.write_csv('ref.csv', fmpy.simulate_fmu('Plant.fmu', "
              f"stop_time={stop}, output_interval={H}, output=['x', 'z', 'vz']))")
    ref = run_clean(["-c", script], tmp_path)
    assert ref.returncode == 0, ref.stderr
    r, rf = read_csv(tmp_path / "ours.csv"), read_csv(tmp_path / "ref.csv")
    np.testing.assert_allclose(r["Plant.z"], rf["z"], rtol=ROUNDOFF, atol=ROUNDOFF)
    np.testing.assert_allclose(r["Plant.vz"], rf["vz"], rtol=ROUNDOFF, atol=ROUNDOFF)
    np.testing.assert_allclose(r["Plant.x"], rf["x"], rtol=ROUNDOFF, atol=ROUNDOFF)
    assert abs(r["Plant.x"][-1] - r["Plant.x"][0]) > 10.0  # it flies: the filter sees a moving signal
    # Gauss-Seidel, plant first: the filter's input at step k is the plant's x at t_k+1
    a = 1.0 - math.exp(-H / tau)
    y = 0.0
    for i in range(len(r) - 1):
        y = y + a * (r["Plant.x"][i + 1] - y)
        assert r["F.y"][i + 1] == pytest.approx(y, rel=ROUNDOFF, abs=1e-12)
