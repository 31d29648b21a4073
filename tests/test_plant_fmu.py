"""Plant FMU: the wrapper in-process (no build) and the built FMU through fmpy."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from fmu_driver import SlaveRunner, isolated, run_sequence, simulate_default
from wrappers import wrapper_class

from microraptor.signals import PLANT_INPUTS, PLANT_OUTPUTS

OUT = [s.name for s in PLANT_OUTPUTS]
ROUND_OFF = 1e-12


def _inputs(k: int) -> dict[str, float]:
    """A deterministic manoeuvre: thrust, nozzle, vane, surface and disturbance changes."""
    t = 0.01 * k
    return {
        "T_L_cmd": 4.0 + 2.0 * math.sin(t), "T_R_cmd": 4.0 - 1.0 * math.sin(0.7 * t),
        "T_F_cmd": 3.0 * (1 + math.sin(0.5 * t)), "delta_L_cmd": -0.2 * math.sin(0.3 * t),
        "delta_R_cmd": -0.1, "delta_F_cmd": 0.05 * math.cos(t), "delta_a_cmd": 0.01 * math.sin(2 * t),
        "delta_e_cmd": 0.02, "fan_on": k > 50, "F_xd": 1.0, "F_yd": -0.5, "F_zd": 0.2 * math.sin(t),
    }


def _run(runner, n: int) -> np.ndarray:
    rows = [runner.get(OUT)]
    for k in range(n):
        runner.set(_inputs(k))
        runner.step(0.01)
        rows.append(runner.get(OUT))
    return np.array(rows, dtype=float)


def test_in_process_wrapper_flies_and_matches_core():
    Plant = wrapper_class("Plant")

    from microraptor.plant import Plant as Core
    from microraptor.trim import trim

    r = SlaveRunner(Plant)
    traj = _run(r, 200)
    assert np.all(np.isfinite(traj))
    core = Core(state=trim((20.0, 0.0, 0.0), fan_on=False).state)
    for k in range(200):
        u = _inputs(k)
        core.step([u[s.name] for s in PLANT_INPUTS[:8]] + [float(u["fan_on"])],
                  [u["F_xd"], u["F_yd"], u["F_zd"]], 0.01)
    np.testing.assert_allclose(traj[-1], core.outputs(), rtol=ROUND_OFF, atol=ROUND_OFF)


@pytest.mark.fmu
def test_built_fmu_validates_clean(built_fmus):
    assert validate_fmu(str(built_fmus["Plant"])) == []
    with zipfile.ZipFile(built_fmus["Plant"]) as z:
        names = z.namelist()
        md = z.read("modelDescription.xml").decode()
    assert "documentation/index.html" in names
    assert "resources/microraptor/plant.py" in names
    assert '<Unit name="N.m">' in md or '<Unit name="N">' in md
    assert 'unit="rad/s"' in md and "<InitialUnknowns>" in md


@pytest.mark.fmu
def test_built_fmu_matches_in_process_wrapper(built_fmus):
    Plant = wrapper_class("Plant")

    n = 300
    res = isolated(run_sequence, str(built_fmus["Plant"]), [_inputs(k) for k in range(n)], OUT)
    assert res["error"] is None, res["error"]
    b = _run(SlaveRunner(Plant), n)
    np.testing.assert_allclose(res["outputs"], b, rtol=ROUND_OFF, atol=ROUND_OFF)


@pytest.mark.fmu
def test_built_fmu_rejects_nan_input_naming_it(built_fmus):
    seq = [_inputs(0), {**_inputs(1), "delta_e_cmd": float("nan")}]
    res = isolated(run_sequence, str(built_fmus["Plant"]), seq, OUT)
    assert res["failed_at"] == 1 and "discard" in res["error"].lower()
    assert any(status >= 3 and "delta_e_cmd" in msg for status, msg in res["log"])
    assert np.all(np.isfinite(res["outputs"]))


@pytest.mark.fmu
def test_built_fmu_rejects_bad_parameter_at_initialisation(built_fmus):
    res = isolated(run_sequence, str(built_fmus["Plant"]), [], OUT, start={"h_max": -1.0})
    assert res["error"] is not None
    assert any("h_max" in msg for _, msg in res["log"]), res["log"]


@pytest.mark.fmu
def test_default_experiment_flies_trimmed_open_loop(built_fmus):
    res = isolated(simulate_default, str(built_fmus["Plant"]))
    assert res["time"][-1] == pytest.approx(10.0)
    for name in OUT:
        assert np.all(np.isfinite(res[name])), name
    # Trimmed level cruise: stays at 20 m/s and holds altitude to millimetres over 10 s.
    assert np.max(np.abs(res["vx"] - 20.0)) < 1e-6
    assert np.max(np.abs(res["z"])) < 1e-3
    assert res["x"][-1] == pytest.approx(200.0, abs=1e-3)


def test_exception_in_step_is_logged_with_traceback_and_reported():
    Plant = wrapper_class("Plant")

    class Broken(Plant):
        def step(self, t, h):
            raise ZeroDivisionError("boom in the physics")

    r = SlaveRunner(Broken)
    assert r.step(0.01) is False  # -> fmi2Discard through pythonfmu
    msgs = [m for s, m in r.log if s == 3]
    assert msgs and "boom in the physics" in msgs[-1] and "Traceback" in msgs[-1]


@pytest.mark.fmu
def test_built_fmu_runs_beside_the_checkout_core(built_fmus):
    """This process has imported the checkout's core and wrapper: the built FMU runs its own copy."""
    from fmu_driver import FmuRunner

    import microraptor.plant

    built = FmuRunner(built_fmus["Plant"])
    try:
        got = _run(built, 20)
    finally:
        built.close()
    np.testing.assert_array_equal(got, _run(SlaveRunner(wrapper_class("Plant")), 20))
    checkout = Path(__file__).resolve().parent.parent
    assert Path(microraptor.plant.__file__).is_relative_to(checkout)  # the checkout's core is still the one imported
