"""The native twins: the same FMU as the Python one, as C alone, with its state saved and restored.

A twin must be swappable by its source alone, so its model description is compared with its
Python FMU's variable by variable, and its outputs with the Python FMU's over whole flights.
It must need nothing at run time but the C library and libm (read off its ELF header), run in
the native C host with no Python variables in the environment, load any number of times in
one process, and implement FMU state get/set and serialisation (FMI 2.0 section 2.1.8).
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

sys.path.insert(0, str(Path(__file__).resolve().parent / "native_host"))
from fmu_driver import FmuRunner, fresh_env  # noqa: E402
from native import compile_host, run_native  # noqa: E402

from fmus.build_native import MODELS  # noqa: E402
from orchestration.results import read_csv  # noqa: E402

TWINS = [m.name for m in MODELS]
SCENARIO_CASES = (
    {"scenario": 1, "disturbance_on": True, "seed": 3},
    {"scenario": 1, "disturbance_on": True, "seed": 11, "fan_schedule": True},
    {"scenario": 2, "disturbance_on": True, "seed": 7},
    {"scenario": 3},
)


def test_the_build_writes_a_twin_of_every_fmu(twins: dict[str, Path]) -> None:
    assert sorted(twins) == sorted(TWINS) == ["Allocator", "Controller", "Plant", "Scenario"]


@pytest.mark.parametrize("name", TWINS)
def test_twin_passes_fmpy_validate(twins, name):
    assert validate_fmu(str(twins[name])) == []


@pytest.mark.parametrize("name", TWINS)
def test_twin_and_its_python_fmu_pass_fmutools_check(twins, built_fmus, name):
    """fmu-manipulation-toolbox's conformity (XSD) and semantic checks of FMI 2.0, on both forms."""
    code = "import sys; from fmu_manipulation_toolbox.cli.fmutool import fmutool; sys.exit(fmutool())"
    for fmu in (twins[name], built_fmus[name]):
        proc = subprocess.run([sys.executable, "-c", code, "-input", str(fmu), "-check"],
                              capture_output=True, text=True, timeout=300)
        out = proc.stdout + proc.stderr
        assert proc.returncode == 0, out
        assert "seems to be compliant with FMI-2.0" in out and "No semantic error" in out, out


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


@pytest.mark.parametrize("name", ["Scenario", "Plant", "Controller", "Allocator"])
def test_every_start_value_in_the_model_description_is_the_fmus_own(twins, built_fmus, name):
    """FMI 2.0 section 2.2.7: ``start`` is the variable's initial value.  A host that applies the start
    values (libcosim does) must set the value the FMU holds already, to the bit, or a swap of the
    Python FMU for its twin (which reads its defaults from the model description) shows."""
    forms = [built_fmus[name]] + ([twins[name]] if name in twins else [])
    for fmu in forms:
        md = read_model_description(str(fmu))
        held = [v for v in md.modelVariables if v.type == "Real" and v.start is not None
                and v.causality in ("parameter", "input")]
        slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="starts")
        slave.instantiate()
        try:
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            values = slave.getReal([v.valueReference for v in held])
        finally:
            slave.terminate()
            slave.freeInstance()
        assert len(held) > 5
        assert {v.name: float(v.start) for v in held} == dict(zip((v.name for v in held), values, strict=True))


@pytest.mark.parametrize("name", TWINS)
def test_twin_builds_from_its_sources_alone_and_flies_the_same(twins, tmp_path, name):
    """FMI 2.0 section 4.3.1: the files of ``<SourceFiles>`` compile, with the standard's headers, into
    the binary (what a tool does for a platform the FMU has no binary for).  Rebuilt so, with plain
    ``cc`` flags, the twin flies as built."""
    from fmus.build_native import compiler, fmi_headers

    md = read_model_description(str(twins[name]))
    files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert files == [f"{md.coSimulation.modelIdentifier}.c"]
    unpacked = tmp_path / "unpacked"
    with zipfile.ZipFile(twins[name]) as z:
        z.extractall(unpacked)
    library = next((unpacked / "binaries").rglob("*.so"))
    library.unlink()
    cmd = [*compiler(), "-O3", "-fPIC", "-shared", "-I", str(fmi_headers()),
           *(str(unpacked / "sources" / f) for f in files), "-o", str(library), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rebuilt = tmp_path / f"{name}.fmu"
    with zipfile.ZipFile(rebuilt, "w") as z:
        for f in sorted(unpacked.rglob("*")):
            if f.is_file():
                z.write(f, f.relative_to(unpacked).as_posix())
    runs = [simulate_fmu(str(f), stop_time=5.0, step_size=0.01, output_interval=0.01) for f in (twins[name], rebuilt)]
    for n in runs[0].dtype.names:
        if n.endswith("_solve_time"):
            continue  # a clock's reading
        np.testing.assert_allclose(runs[1][n].astype(float), runs[0][n].astype(float), rtol=1e-12, atol=1e-12,
                                   err_msg=n)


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


PLANT_CASES = (
    {},  # trimmed cruise at 20 m/s, fan off
    {"vx0": 0.0, "trim_fan_on": True},  # trimmed hover on the fan
    {"vx0": 12.0, "vz0": -1.0, "trim_fan_on": True, "mass.m": 5.5},  # climbing, another vehicle
    {"trim_initial": False, "theta0": 0.1, "vx0": 15.0},  # untrimmed, under the commands below
)


def _plant_commands() -> np.ndarray:
    t = np.linspace(0.0, 20.0, 201)
    names = ("T_L_cmd", "T_R_cmd", "T_F_cmd", "delta_L_cmd", "delta_R_cmd", "delta_F_cmd", "delta_a_cmd",
             "delta_e_cmd", "fan_on", "F_xd", "F_yd", "F_zd")
    rows = [(ti, 8 + 2 * np.sin(ti), 8 + 2 * np.cos(ti), 4 + 3 * np.sin(0.5 * ti), -0.1, -0.12,
             0.1 * np.sin(2 * ti), 0.02 * np.sin(3 * ti), 0.05, float(ti > 5), 0.3, -0.2, 0.1) for ti in t]
    return np.array(rows, dtype=[("time", float)] + [(n, float) for n in names])


@pytest.mark.parametrize("start", PLANT_CASES, ids=("cruise", "hover", "climb-heavier", "untrimmed-driven"))
def test_plant_twin_flies_the_python_plant(twins, built_fmus, start):
    """Trim (two SQP starts and the polish) and 20 s of steps, as the Python plant: to round-off."""
    driven = start.get("trim_initial") is False
    runs = [simulate_fmu(str(f), stop_time=20.0, step_size=0.01, output_interval=0.01, start_values=start,
                         input=_plant_commands() if driven else None)
            for f in (built_fmus["Plant"], twins["Plant"])]
    assert len(runs[0]) == len(runs[1]) == 2001
    for n in runs[0].dtype.names:
        a, b = (r[n].astype(float) for r in runs)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12, err_msg=n)
    if driven:  # the commands moved the vehicle: the comparison is not of two constants
        assert np.ptp(runs[1]["phi"]) > 0.1 and np.ptp(runs[1]["delta_F"]) > 0.01


def _controller_inputs(kind: str) -> np.ndarray:
    """20 s of reference and measured state; ``transition`` slows through hover (V = 0 at 10 s),
    turns the course through +-pi and pitches up, so every low-speed blend and the wrap are crossed."""
    t = np.linspace(0.0, 20.0, 401)
    hover = kind == "transition"
    V = 20 * np.abs(np.cos(np.pi * t / 20)) if hover else 18 + 2 * np.sin(0.3 * t)
    gam, chi = 0.1 * np.sin(0.4 * t), 0.3 * np.sin(0.2 * t) + (3.0 if hover else 0.0)
    cols = dict(
        x_c=20 * t, y_c=2 * np.sin(0.1 * t), z_c=-50 - 0.5 * t, vx_c=20 + 0 * t, vy_c=0.2 * np.cos(0.1 * t),
        vz_c=-0.5 + 0 * t, ax_c=0 * t, ay_c=-0.02 * np.sin(0.1 * t), az_c=0.1 * np.sin(t),
        x=20 * t - 1 + np.sin(t), y=np.cos(0.7 * t), z=-50 - 0.5 * t + 0.3 * np.sin(0.5 * t),
        vx=V * np.cos(gam) * np.cos(chi), vy=V * np.cos(gam) * np.sin(chi), vz=-V * np.sin(gam), V=V, gamma=gam,
        chi=chi, alpha=0.05 + 0.03 * np.sin(t), beta=0.02 * np.sin(1.3 * t), mu=0.2 * np.sin(0.5 * t),
        phi=0.2 * np.sin(0.5 * t), theta=0.1 + 0.8 * hover * np.sin(np.pi * t / 40) ** 2, psi=chi + 0.02,
        p=0.1 * np.cos(0.5 * t), q=0.05 * np.sin(t), r=0.03 * np.cos(0.2 * t),
        alpha_c=0.06 + 0.02 * np.sin(0.9 * t), beta_c=0 * t, mu_c=0.15 * np.sin(0.5 * t))
    return np.array(list(zip(t, *cols.values(), strict=True)), dtype=[("time", float)] + [(n, float) for n in cols])


PLAIN_EQ_1_4 = {"dob.enabled": 0, "attitude.rate_ff": 0, "rate.zoh_comp": 0}


@pytest.mark.parametrize(("kind", "start", "h"), [
    ("cruise", {}, 0.01), ("transition", {}, 0.01), ("transition", {}, 0.02),
    ("transition", PLAIN_EQ_1_4, 0.01), ("cruise", {"mass.Ixx": 0.9, "rate.K_p": 14.0}, 0.01),
])
def test_controller_twin_flies_the_python_controller(twins, built_fmus, kind, start, h):
    """Both halves of a cycle on driven inputs, each step's period the communication step, as the Python controller."""
    runs = [simulate_fmu(str(f), stop_time=20.0, step_size=h, output_interval=h, start_values=start,
                         input=_controller_inputs(kind))
            for f in (built_fmus["Controller"], twins["Controller"])]
    assert len(runs[0]) == len(runs[1]) == round(20.0 / h) + 1
    for n in runs[0].dtype.names:
        np.testing.assert_allclose(runs[1][n], runs[0][n], rtol=1e-12, atol=1e-12, err_msg=n)
    assert np.ptp(runs[1]["l_c"]) > 0.5 and np.ptp(runs[1]["chi_k"]) > 0.5  # the demands moved


@pytest.mark.parametrize(("name", "seconds"), [("Scenario", 30.0), ("Plant", 10.0), ("Controller", 10.0),
                                               ("Allocator", 2.0)])
def test_twin_in_the_c_host_with_no_python_environment(twins, built_fmus, tmp_path, name, seconds):
    host = compile_host(tmp_path)
    env = {"PATH": "/usr/bin:/bin"}  # no PYTHONPATH, PYTHONHOME, LD_PRELOAD, VIRTUAL_ENV: nothing of Python
    run = run_native(host, twins[name], tmp_path, env, steps=round(seconds / 0.01), h=0.01)
    assert run.returncode == 0, run.log
    md = read_model_description(str(built_fmus[name]))
    ref = simulate_fmu(str(built_fmus[name]), stop_time=seconds, step_size=0.01, output_interval=0.01)
    assert run.table.shape == (round(seconds / 0.01) + 1,
                               1 + len([v for v in md.modelVariables if v.causality == "output"]))
    for j, name in enumerate(run.columns[1:], start=1):
        if name.endswith("_solve_time"):
            continue  # a clock's reading
        np.testing.assert_allclose(run.table[:, j], ref[name].astype(float), rtol=1e-12, atol=1e-12,
                                   err_msg=name)


def _push_plant(k: int) -> dict[str, float]:
    return {"delta_a_cmd": 0.05 * np.sin(0.01 * k)}  # a roll command of its own


def _push_controller(k: int) -> dict[str, float]:
    return {"q": 0.05 * np.sin(0.02 * k), "vz": 0.3 * np.cos(0.01 * k)}


def _push_allocator(k: int) -> dict[str, float]:
    return {"m_c": 0.3 * np.sin(0.05 * k), "Vdot_des": 0.2 * np.cos(0.02 * k)}


@pytest.mark.parametrize(("name", "starts", "push", "steps", "watched"), [
    ("Plant", [{"vx0": v, "trim_fan_on": True} for v in (10.0, 15.0, 20.0)], _push_plant, 500,
     ["x", "z", "phi", "V"]),
    ("Controller", [{"attitude.K_y": g} for g in (2.0, 3.0, 4.0)], _push_controller, 300,  # its memory
     ["q_c", "m_c", "az_des"]),
    ("Scenario", [{"disturbance_on": True, "seed": s} for s in (1, 2, 3)], None, 700, ["F_xd", "F_yd", "F_zd"]),
    ("Allocator", [{"V": v} for v in (12.0, 16.0, 20.0)], _push_allocator, 200,  # its memory and solvers
     ["alpha_c", "Tz_c", "T_L_cmd", "delta_L_cmd"]),
])
def test_twin_loads_many_times_in_one_process(twins, name, starts, push, steps, watched):
    """Three instances and a fourth like the second, stepped interleaved: no instance sees another's state."""
    runners = [FmuRunner(twins[name], f"i{k}", st) for k, st in enumerate(starts)]
    alone = FmuRunner(twins[name], "alone", starts[1])
    try:
        for k in range(steps):
            for r in (*runners, alone):
                if push is not None:
                    r.set(push(k))
                r.step(0.01)
        got = [r.get(watched) for r in runners]
        assert got[1] == alone.get(watched)
        assert got[0] != got[1] != got[2]
    finally:
        for r in (*runners, alone):
            r.close()


@pytest.mark.parametrize(("name", "start", "push", "names"), [
    ("Scenario", {"scenario": 2, "disturbance_on": True, "seed": 5}, {},
     ["x_c", "y_c", "vy_c", "ay_c", "F_xd", "F_yd", "F_zd"]),
    ("Plant", {"vx0": 15.0, "trim_fan_on": True}, {"delta_a_cmd": 0.01, "F_yd": 0.2},
     ["x", "y", "z", "phi", "theta", "psi", "V", "T_F", "delta_a"]),
    ("Controller", {}, {"V": 3.0, "vx": 3.0, "q": 0.1, "psi": 0.4},
     ["Vdot_des", "chidot_des", "q_c", "l_c", "m_c", "n_c", "ax_des", "az_des", "chi_k"]),
    ("Allocator", {}, {"V": 15.0, "Vdot_des": 0.3, "m_c": 0.2, "n_c": 0.05},
     ["alpha_c", "Tz_c", "T_L_cmd", "T_R_cmd", "delta_L_cmd", "delta_F_cmd", "delta_e_cmd", "stage2_iterations"]),
])
def test_twin_state_saved_serialised_and_replayed_bit_for_bit(twins, name, start, push, names):
    r = FmuRunner(twins[name], "s", start)
    try:
        r.set(push)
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
        with pytest.raises(FMICallException):  # FMI 2.0 section 2.1.8: a state of another FMU is refused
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
    _refused(twins["Scenario"], start, words)


@pytest.mark.parametrize(("name", "start", "words"), [
    ("Plant", {"mass.m": -1.0}, "vehicle parameter 'mass.m' = -1 must be > 0"),
    ("Plant", {"engines.T_min": 30.0}, "engines.T_min must be in [0, engines.T_max)"),
    ("Plant", {"mass.Ixz": 10.0}, "inertia tensor is not positive definite"),
    ("Plant", {"h_max": 1.0}, "parameter 'h_max' = 1 is above its maximum 0.1"),
    ("Plant", {"engines.T_max": 0.5, "engines.T_min": 0.0},
     "no trim found at v_ned = (20, 0, 0) m/s within the limits"),
    ("Controller", {"rate.K_p": -1.0}, "controller parameter 'rate.K_p' = -1 must be > 0"),
    ("Controller", {"low_speed.V_course_lo": 9.0}, "low_speed.V_course_lo must be in [0, low_speed.V_course_hi)"),
    ("Controller", {"mass.Ixz": 10.0}, "inertia tensor is not positive definite"),
    ("Controller", {"dob.tau": float("inf")}, "parameter 'dob.tau' = inf is not finite"),
    ("Allocator", {"stage2.w_slack": -1.0}, "stage2: w_slack and gain_eps must be positive"),
    ("Allocator", {"self_correction.tau": 0.0}, "self_correction: need factor >= 1, cap >= 1, tau > 0"),
    ("Allocator", {"stage1.range.beta.lo": 1.0}, "stage1.range.beta: lo must be below hi"),
    ("Allocator", {"mass.m": -1.0}, "vehicle parameter 'mass.m' = -1 must be > 0"),
])
def test_twin_refuses_bad_parameters_in_its_python_fmus_words(twins, built_fmus, name, start, words):
    """The words of the Python FMU's refusals (the same checks, from the same expressions)."""
    _refused(twins[name], start, words)
    python_log: list[tuple[int, str]] = []
    with pytest.raises(FMICallException):
        FmuRunner(built_fmus[name], "bad", start, log=python_log)
    assert any(words.split(" = ")[0] in m for _, m in python_log), python_log


def _refused(fmu: Path, start: dict, words: str) -> None:
    log: list[tuple[int, str]] = []
    with pytest.raises(FMICallException):
        FmuRunner(fmu, "bad", start, log=log)
    assert any(words in m for _, m in log), log


@pytest.mark.parametrize(("variant", "seconds"), [("example1_strategy1_disturbed", 60.0), ("example2", 40.0)])
def test_the_paper_system_with_the_twins_swapped_in_flies_as_the_python_one(twins, ssp_archives, tmp_path,
                                                                             variant, seconds):
    """``microraptor run --replace`` of all four twins: the same flight, through the master, to round-off
    (example 2 takes the fan on and off)."""
    swaps = [a for n in sorted(twins) for a in ("--replace", f"{n}={twins[n]}")]
    runs = {}
    for label, extra in (("python", []), ("twins", swaps)):
        out = tmp_path / f"{label}.csv"
        proc = subprocess.run([sys.executable, "-m", "orchestration.cli", "run", str(ssp_archives[variant]),
                               "--stop-time", str(seconds), "--output-file", str(out), "--no-progress", "--quiet",
                               *extra], capture_output=True, text=True, env=fresh_env(), cwd=tmp_path, timeout=600)
        assert proc.returncode == 0, proc.stderr
        runs[label] = read_csv(out)
    a, b = runs["python"], runs["twins"]
    assert len(a) == len(b) == round(seconds / 0.01) + 1
    for n in a.dtype.names:
        if n.endswith("_solve_time"):  # wall-clock time, not a result
            continue
        x, y = np.asarray(a[n], float), np.asarray(b[n], float)
        np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-9, err_msg=n)
    for n in ("Plant.x", "Plant.y", "Plant.z"):
        assert np.max(np.abs(np.asarray(a[n], float) - np.asarray(b[n], float))) <= 1e-6
    assert np.ptp(np.asarray(b["Plant.x"], float)) > 100.0  # a flight, not a rest


@pytest.mark.parametrize("name", ["Controller", "Plant"])
def test_twin_shows_its_outputs_in_initialization_mode_as_its_python_fmu(twins, built_fmus, name):
    """FMI 2.0 section 4.2.4 allows fmi2GetReal of outputs in Initialization Mode.  A plant's outputs
    at t0 follow from its parameters and are published there; a controller's answer inputs a master
    may still be setting, so it shows its start values until the mode ends.  The twin does as the
    Python FMU, so a master propagating initial values gets the same start either way."""
    md = read_model_description(str(built_fmus[name]))
    outputs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    refs = [v.valueReference for v in outputs]
    seen = []
    for fmu in (built_fmus[name], twins[name]):
        slave = FMU2Slave(guid=read_model_description(str(fmu)).guid, unzipDirectory=extract(str(fmu)),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="init")
        slave.instantiate()
        try:
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            in_mode = list(slave.getReal(refs))
            slave.exitInitializationMode()
            seen.append((in_mode, list(slave.getReal(refs))))
        finally:
            slave.terminate()
            slave.freeInstance()
    for python, twin in zip(seen[0], seen[1], strict=True):
        np.testing.assert_allclose(twin, python, rtol=1e-12, atol=1e-12)
    starts = [float(v.start or 0.0) for v in outputs]
    assert (seen[1][0] == starts) == (name == "Controller")
    assert seen[1][1] != starts  # the initialisation did publish


def test_twins_under_libcosim_fly_as_the_python_fmus(twins, ssp_archives, tmp_path):
    """A second engine: libcosim runs example 1 with each twin swapped in by its element's ``source``
    alone (an SSD edited, nothing else), and the flight is its run of the Python FMUs to round-off."""
    import re

    original = ssp_archives["example1_strategy1"].with_suffix("")
    swapped = tmp_path / "swapped"
    shutil.copytree(original, swapped)
    (swapped / "resources" / "native").mkdir()
    ssd = (swapped / "SystemStructure.ssd").read_text(encoding="utf-8")
    for name, fmu in twins.items():
        shutil.copy(fmu, swapped / "resources" / "native" / f"{name}.fmu")
        ssd, n = re.subn(f'source="resources/{name}.fmu"', f'source="resources/native/{name}.fmu"', ssd)
        assert n == 1
    (swapped / "SystemStructure.ssd").write_text(ssd, encoding="utf-8")
    variables = ["Plant.x", "Plant.y", "Plant.z", "Plant.V", "Plant.theta", "Plant.T_F", "Controller.m_c"]
    runs = []
    for folder in (original, swapped):
        out = tmp_path / f"{folder.name}.npz"
        proc = subprocess.run([sys.executable, "-m", "orchestration.libcosim_run", str(folder), "30", str(out),
                               *variables], capture_output=True, text=True, env=fresh_env(), cwd=tmp_path,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        runs.append(np.load(out))
    assert runs[0]["time"].size == runs[1]["time"].size > 2900
    for v in variables:
        np.testing.assert_allclose(runs[1][v], runs[0][v], rtol=1e-9, atol=1e-9, err_msg=v)


@pytest.mark.parametrize("form", ["python", "twin"])
def test_a_fixed_parameter_set_after_initialisation_is_refused(twins, built_fmus, form):
    """FMI 2.0 section 4.2.4: in Step Mode fmi2SetReal takes inputs and tunable parameters only; the
    controller's gains are fixed.  The twin answers fmi2Error; a Python FMU cannot return an error
    from a set (pythonfmu would make it fatal), so it logs the refusal and refuses the next step.
    Neither takes the value: a host never believes a gain applied that did not."""
    log: list[tuple[int, str]] = []
    r = FmuRunner(twins["Controller"] if form == "twin" else built_fmus["Controller"], "fixed", {}, log=log)
    try:
        r.step(0.01)
        words = "parameter 'rate.K_p' cannot be set after initialisation"
        if form == "twin":
            with pytest.raises(FMICallException):
                r.set({"rate.K_p": 3.0})
        else:
            r.set({"rate.K_p": 3.0})
            with pytest.raises(FMICallException):
                r.step(0.01)
        assert any(words in m for _, m in log), log
        assert r.get(["rate.K_p"]) == [10.0]
    finally:
        r.close()


@pytest.mark.parametrize(("name", "value", "words"), [
    ("Plant", float("nan"), "input 'F_yd' = nan is not finite at t = 0.03 s"),
    ("Controller", float("inf"), "input 'q' = inf is not finite at t = 0.03 s"),
    ("Controller", 1e9, "input 'q' = 1e+09 exceeds the plausible magnitude 10000 at t = 0.03 s"),
])
def test_twin_refuses_a_bad_input_at_its_step_naming_it_and_the_time(twins, built_fmus, name, value, words):
    """A non-finite or implausible input is refused in the step (fmi2Discard), in the words of the
    Python FMU (which writes the value in Python's spelling), and a good value resumes the run."""
    variable = words.split("'")[1]
    for fmu in (twins[name], built_fmus[name]):
        log: list[tuple[int, str]] = []
        r = FmuRunner(fmu, "bad", {}, log=log)
        try:
            for _ in range(3):
                r.step(0.01)
            r.set({variable: value})
            with pytest.raises(FMICallException):
                r.step(0.01)
            said = [m.replace(f"= {value!r}", f"= {value:g}") for _, m in log]
            assert any(words in m for m in said), log
            r.set({variable: 0.0})
            r.step(0.01)  # the fault is over
        finally:
            r.close()


@pytest.mark.parametrize(("name", "starts"), [
    ("Plant", ({"vx0": 0.0, "trim_fan_on": True}, {"vx0": 3.0, "trim_fan_on": True})),
    ("Controller", ({"attitude.K_y": 2.0}, {"attitude.K_y": 4.0})),
    ("Allocator", ({"V": 12.0}, {"V": 18.0})),
])
def test_instances_of_one_loaded_twin_initialise_and_step_in_parallel_threads(twins, name, starts):
    """Hosts such as libcosim load an FMU's library once, instantiate it many times and call the
    instances from a thread pool.  Eight instances of one library, initialised and stepped at once
    (fmpy's calls release the GIL), give what each gives alone: no instance shares state with
    another, the trim's solver memory (static in the generated code) included."""
    import threading

    md = read_model_description(str(twins[name]))
    folder = extract(str(twins[name]))  # one folder: every instance maps the same library
    refs = {v.name: v for v in md.modelVariables}
    watched = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"][:6]

    def fly(k: int, start: dict, barrier: threading.Barrier | None) -> list[float]:
        s = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=f"t{k}")
        s.instantiate()
        try:
            s.setupExperiment(startTime=0.0)
            if barrier is not None:
                barrier.wait()
            s.enterInitializationMode()
            for n, x in start.items():
                (s.setBoolean if refs[n].type == "Boolean" else s.setReal)([refs[n].valueReference], [x])
            s.exitInitializationMode()
            for i in range(200):
                s.doStep(currentCommunicationPoint=0.01 * i, communicationStepSize=0.01)
            return list(s.getReal(watched))
        finally:
            s.terminate()
            s.freeInstance()

    alone = [fly(0, st, None) for st in starts]
    barrier = threading.Barrier(8)
    got: dict[int, list[float]] = {}
    errors: list[BaseException] = []

    def work(k: int) -> None:
        try:
            got[k] = fly(k, starts[k % 2], barrier)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    for _ in range(3):
        threads = [threading.Thread(target=work, args=(k,)) for k in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert errors == []
        assert all(got[k] == alone[k % 2] for k in range(8))
    assert alone[0] != alone[1]


@pytest.mark.parametrize("name", TWINS)
def test_twin_refuses_calls_outside_the_fmi_state_machine(twins, name):
    """FMI 2.0 section 4.2.4 (the co-simulation state machine): a call its state does not allow, a value
    reference that is not the type's, and a step size that is not positive are refused with fmi2Error
    and a logged reason; instantiation refuses another FMU's GUID, Model Exchange and no callbacks;
    fmi2FreeInstance(NULL) is harmless; after fmi2Reset the instance initialises again."""
    import ctypes

    from fmpy.fmi2 import fmi2CallbackFunctions

    md = read_model_description(str(twins[name]))
    log: list[tuple[int, str]] = []
    r = FmuRunner(twins[name], "sm", log=log, initialize=False)
    s, folder = r.fmu, r.dir

    def said(words: str) -> bool:
        found = any(words in m for _, m in log)
        log.clear()
        return found

    refused = {
        "fmi2DoStep outside step mode": lambda: s.doStep(0.0, 0.01),
        "fmi2ExitInitializationMode outside Initialization Mode": s.exitInitializationMode,
        "valueReference 1000000 is not a Real variable": lambda: s.getReal([1_000_000]),
        "is not a Boolean variable": lambda: s.getBoolean([0]),
    }
    for words, call in refused.items():
        with pytest.raises(FMICallException, match="status 3"):
            call()
        assert said(words), words
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    for words, call in {"fmi2SetupExperiment after initialisation": lambda: s.setupExperiment(startTime=1.0),
                        "h = -0.01 s at t = 0 s must be a positive number": lambda: s.doStep(0.0, -0.01),
                        "h = nan s at t = 0 s must be a positive number": lambda: s.doStep(0.0, math.nan)}.items():
        with pytest.raises(FMICallException, match="status 3"):
            call()
        assert said(words), words
    s.doStep(0.0, 0.01)
    s.reset()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 0.01)
    s.terminate()
    s.freeInstance()
    lib = ctypes.CDLL(str(next(Path(folder, "binaries").rglob("*.so"))))
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2FreeInstance(None)
    cb = fmi2CallbackFunctions()
    guid = md.guid.encode()
    assert lib.fmi2Instantiate(b"x", 1, b"{00000000-0000-0000-0000-000000000000}", None, ctypes.byref(cb), 0, 0) is None
    assert lib.fmi2Instantiate(b"x", 0, guid, None, ctypes.byref(cb), 0, 0) is None  # fmi2ModelExchange
    assert lib.fmi2Instantiate(b"x", 1, guid, None, None, 0, 0) is None


def _closed_loop(archive: Path) -> tuple[list[str], dict[str, FmuRunner], list[tuple[str, str, str, str]]]:
    """The four twins of ``archive`` instantiated in Initialization Mode with its parameters, and its wiring."""
    from orchestration.ssp import load

    s = load(str(archive))
    order = [c.name for c in s.components]
    runners: dict[str, FmuRunner] = {}
    for c in s.components:
        r = FmuRunner(c.path, c.name, initialize=False)
        r.fmu.setupExperiment(startTime=0.0)
        r.fmu.enterInitializationMode()
        r.set({p.name: p.value for p in c.parameters.values()})
        runners[c.name] = r
    wires = [(k.start_element, k.start_connector, k.end_element, k.end_connector) for k in s.connections]
    return order, runners, wires


def _sweep(order: list[str], runners: dict[str, FmuRunner], wires: list[tuple[str, str, str, str]],
           h: float | None) -> None:
    """One Gauss-Seidel pass: each component takes its inputs from the outputs as they are now, then steps."""
    for name in order:
        for src, typ, src_vrs, dst_vrs in _plan(runners, wires, name):
            get, put = (("getReal", "setReal") if typ == "Real" else ("getBoolean", "setBoolean") if typ == "Boolean"
                        else ("getInteger", "setInteger"))
            getattr(runners[name].fmu, put)(dst_vrs, getattr(runners[src].fmu, get)(src_vrs))
        if h is not None:
            runners[name].step(h)


_PLANS: dict[tuple[int, str], list[tuple[str, str, list[int], list[int]]]] = {}


def _plan(runners: dict[str, FmuRunner], wires: list[tuple[str, str, str, str]], name: str
          ) -> list[tuple[str, str, list[int], list[int]]]:
    """``name``'s inputs grouped by source and type: (source, type, source references, own references)."""
    key = (id(runners[name]), name)
    if key not in _PLANS:
        groups: dict[tuple[str, str], tuple[list[int], list[int]]] = {}
        for src, var, dst, dst_var in wires:
            if dst == name:
                v = runners[src].vars[var]
                a, b = groups.setdefault((src, v.type), ([], []))
                a.append(v.valueReference)
                b.append(runners[name].vars[dst_var].valueReference)
        _PLANS[key] = [(src, typ, a, b) for (src, typ), (a, b) in groups.items()]
    return _PLANS[key]


def test_the_four_twins_save_at_100_s_of_example_1_and_replay_to_the_end_bit_for_bit(twins, native_archives):
    """FMI 2.0 section 2.1.8: ``fmi2GetFMUstate`` of all four at 100 s of Example 1 (strategy 1,
    disturbed), on to the end, ``fmi2SetFMUstate`` of the four saved states (one through its
    serialised bytes), and the replay gives every recorded output again, bit for bit."""
    order, runners, wires = _closed_loop(native_archives["example1_strategy1_disturbed"])
    watched = {"Plant": ["x", "y", "z", "V", "theta", "T_L", "delta_F"], "Allocator": ["Tz_c", "T_L_cmd"],
               "Controller": ["m_c"], "Scenario": ["F_xd"]}
    try:
        for _ in range(2):
            _sweep(order, runners, wires, None)  # initialisation: the inputs settle through the loop
        for r in runners.values():
            r.fmu.exitInitializationMode()
        h, save_at, stop = 0.01, 10000, 28000

        def run_on(k0: int) -> list[list[float]]:
            rows = []
            for _ in range(k0, stop):
                _sweep(order, runners, wires, h)
                rows.append([v for n, names in watched.items() for v in runners[n].get(names)])
            return rows

        for _ in range(save_at):
            _sweep(order, runners, wires, h)
        states = {n: r.fmu.getFMUstate() for n, r in runners.items()}
        blob = runners["Allocator"].fmu.serializeFMUstate(states["Allocator"])
        t_saved = {n: r.t for n, r in runners.items()}
        first = run_on(save_at)
        assert abs(first[-1][0] - first[0][0]) > 100.0  # the flight went on (x, m)
        for n, r in runners.items():
            if n == "Allocator":
                r.fmu.freeFMUstate(states[n])
                states[n] = r.fmu.deSerializeFMUstate(blob)
            r.fmu.setFMUstate(states[n])
            r.t = t_saved[n]
        again = run_on(save_at)
        assert again == first
        for n, r in runners.items():
            r.fmu.freeFMUstate(states[n])
    finally:
        for r in runners.values():
            r.close()
