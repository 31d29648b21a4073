"""The native twins: the same FMU as the Python one, as C alone, with its state saved and restored.

A twin must be swappable by its source alone, so its model description is compared with its
Python FMU's variable by variable, and its outputs with the Python FMU's over whole flights.
It must need nothing at run time but the C library and libm (read off its ELF header), run in
the native C host with no Python variables in the environment, load any number of times in
one process, and implement FMU state get/set and serialisation (FMI 2.0 section 2.1.8).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

sys.path.insert(0, str(Path(__file__).resolve().parent / "native_host"))
from fmu_driver import FmuRunner  # noqa: E402
from native import compile_host, run_native  # noqa: E402

from fmus.build_native import MODELS, build_twins  # noqa: E402

TWINS = [m.name for m in MODELS]
SCENARIO_CASES = (
    {"scenario": 1, "disturbance_on": True, "seed": 3},
    {"scenario": 1, "disturbance_on": True, "seed": 11, "fan_schedule": True},
    {"scenario": 2, "disturbance_on": True, "seed": 7},
    {"scenario": 3},
)


@pytest.fixture(scope="module")
def twins(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler: the build skips the native twins")
    out = tmp_path_factory.mktemp("native")
    built = {p.stem: p for p in build_twins(next(iter(built_fmus.values())).parent, out, quiet=True)}
    assert sorted(built) == sorted(TWINS)
    return built


@pytest.mark.parametrize("name", TWINS)
def test_twin_passes_fmpy_validate(twins, name):
    assert validate_fmu(str(twins[name])) == []


@pytest.mark.parametrize("name", TWINS)
def test_twin_has_the_python_fmus_variables(twins, built_fmus, name):
    native, python = read_model_description(str(twins[name])), read_model_description(str(built_fmus[name]))
    assert (native.modelName, native.coSimulation.modelIdentifier) == (python.modelName,
                                                                        python.coSimulation.modelIdentifier)
    assert native.guid != python.guid  # another implementation of the model description
    fields = ("name", "valueReference", "type", "causality", "variability", "initial", "start", "unit",
              "min", "max", "description")
    assert [[getattr(v, f) for f in fields] for v in native.modelVariables] == \
        [[getattr(v, f) for f in fields] for v in python.modelVariables]
    cs = native.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and not cs.needsExecutionTool


@pytest.mark.parametrize("name", TWINS)
def test_twin_needs_only_libc_and_libm(twins, name):
    readelf = shutil.which("readelf")
    if readelf is None:
        pytest.skip("no readelf")
    with zipfile.ZipFile(twins[name]) as z:
        lib = next(n for n in z.namelist() if n.startswith("binaries/linux64/"))
        data = z.read(lib)
    so = Path(twins[name]).with_suffix(".check.so")
    so.write_bytes(data)
    dynamic = subprocess.run([readelf, "-d", str(so)], capture_output=True, text=True, check=True).stdout
    needed = sorted(line.split("[")[1].split("]")[0] for line in dynamic.splitlines() if "(NEEDED)" in line)
    assert set(needed) <= {"libc.so.6", "libm.so.6"}, needed


@pytest.mark.parametrize("start", SCENARIO_CASES, ids=lambda s: "-".join(f"{k}{v}" for k, v in s.items()))
def test_scenario_twin_flies_the_python_scenario(twins, built_fmus, start):
    runs = [simulate_fmu(str(f), stop_time=280.0, step_size=0.01, output_interval=0.01, start_values=start)
            for f in (built_fmus["Scenario"], twins["Scenario"])]
    assert len(runs[0]) == len(runs[1]) == 28001
    for n in runs[0].dtype.names:
        a, b = (r[n].astype(float) for r in runs)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12, err_msg=n)
    # the disturbance is on where asked, and draws 3 factors per 3-s hold
    assert (np.ptp(runs[1]["F_zd"]) > 0) == bool(start.get("disturbance_on"))


def test_scenario_twin_in_the_c_host_with_no_python_environment(twins, built_fmus, tmp_path):
    host = compile_host(tmp_path)
    env = {"PATH": "/usr/bin:/bin"}  # no PYTHONPATH, PYTHONHOME, LD_PRELOAD, VIRTUAL_ENV: nothing of Python
    run = run_native(host, twins["Scenario"], tmp_path, env, steps=3000, h=0.01)
    assert run.returncode == 0, run.log
    md = read_model_description(str(built_fmus["Scenario"]))
    ref = simulate_fmu(str(built_fmus["Scenario"]), stop_time=30.0, step_size=0.01, output_interval=0.01)
    assert run.table.shape == (3001, 1 + len([v for v in md.modelVariables if v.causality == "output"]))
    for j, name in enumerate(run.columns[1:], start=1):
        np.testing.assert_allclose(run.table[:, j], ref[name].astype(float), rtol=1e-12, atol=1e-12,
                                   err_msg=name)


def test_scenario_twin_loads_many_times_in_one_process(twins):
    seeds = (1, 2, 3)
    runners = [FmuRunner(twins["Scenario"], f"s{k}", {"disturbance_on": True, "seed": s})
               for k, s in enumerate(seeds)]
    alone = FmuRunner(twins["Scenario"], "alone", {"disturbance_on": True, "seed": 2})
    try:
        for _ in range(700):  # interleaved: no instance sees another's state
            for r in (*runners, alone):
                r.step(0.01)
        forces = [r.get(["F_xd", "F_yd", "F_zd"]) for r in runners]
        assert forces[1] == alone.get(["F_xd", "F_yd", "F_zd"])
        assert forces[0] != forces[1] != forces[2]
    finally:
        for r in (*runners, alone):
            r.close()


def test_scenario_twin_state_saved_serialised_and_replayed_bit_for_bit(twins):
    r = FmuRunner(twins["Scenario"], "s", {"scenario": 2, "disturbance_on": True, "seed": 5})
    names = ["x_c", "y_c", "vy_c", "ay_c", "F_xd", "F_yd", "F_zd"]
    try:
        for _ in range(1000):
            r.step(0.01)
        t_saved = r.t
        state = r.fmu.getFMUstate()
        blob = r.fmu.serializeFMUstate(state)
        r.fmu.freeFMUstate(state)
        first = []
        for _ in range(1500):
            r.step(0.01)
            first.append(r.get(names))
        restored = r.fmu.deSerializeFMUstate(blob)
        r.fmu.setFMUstate(restored)
        r.fmu.freeFMUstate(restored)
        r.t = t_saved
        again = []
        for _ in range(1500):
            r.step(0.01)
            again.append(r.get(names))
        assert again == first
        with pytest.raises(Exception):  # FMI 2.0 section 2.1.8: a state of another FMU is refused
            r.fmu.deSerializeFMUstate(bytes(blob[:-1]))
    finally:
        r.close()


@pytest.mark.parametrize(("start", "words"), [
    ({"example2.t_2": 10.0}, "example2 needs t_2 > t_1"),
    ({"disturbance.hold": 0.0}, "scenario parameter 'disturbance.hold' = 0 must be > 0"),
    ({"seed": -1}, "parameter 'seed' = -1 is below its minimum 0"),
    ({"example1.V_mean": float("nan")}, "parameter 'example1.V_mean' = nan is not finite"),
])
def test_scenario_twin_refuses_bad_parameters_naming_them(twins, start, words):
    log: list[tuple[int, str]] = []
    with pytest.raises(Exception):
        FmuRunner(twins["Scenario"], "bad", start, log=log)
    assert any(words in m for _, m in log), log
