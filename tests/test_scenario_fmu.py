"""Scenario FMU: the wrapper in-process (no build) and the built FMU through fmpy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from fmu_driver import SlaveRunner, isolated, run_sequence, simulate_default
from wrappers import wrapper_class

from microraptor.scenario import Scenario as Core
from microraptor.signals import SCENARIO_OUTPUTS

OUT = [s.name for s in SCENARIO_OUTPUTS]
ROUND_OFF = 1e-12
H = 0.01
START = {"scenario": 1, "disturbance_on": True, "seed": 5, "fan_schedule": True}


def _run(runner, n: int) -> np.ndarray:
    rows = [runner.get(OUT)]
    for _ in range(n):
        runner.step(H)
        rows.append(runner.get(OUT))
    return np.array(rows, dtype=float)


def _core(n: int, t0: float = 0.0, **kw) -> np.ndarray:
    sc = Core(**kw)
    return np.array([[sc.outputs(t0 + k * H)[name] for name in OUT] for k in range(n + 1)])


@pytest.mark.parametrize("scenario", [1, 2, 3])
def test_in_process_wrapper_matches_core(scenario):
    Scenario = wrapper_class("Scenario")

    start = dict(START, scenario=scenario)
    got = _run(SlaveRunner(Scenario, start=start), 400)
    want = _core(400, scenario=scenario, disturbance_on=True, seed=5, fan_schedule=True)
    np.testing.assert_allclose(got, want, rtol=ROUND_OFF, atol=ROUND_OFF)


def test_in_process_wrapper_parameters_reach_the_core():
    Scenario = wrapper_class("Scenario")

    r = SlaveRunner(Scenario, start={"scenario": 2, "example2.altitude": 25.0}, t0=0.0)
    assert r.get(["z_c"])[0] == -25.0
    r = SlaveRunner(Scenario, start={"fan_schedule": True, "fan.t_off": 0.0, "fan.t_on": 1.0})
    assert r.get(["fan_on"])[0] is False


@pytest.mark.fmu
def test_built_fmu_validates_clean(built_fmus):
    assert validate_fmu(str(built_fmus["Scenario"])) == []


@pytest.mark.fmu
def test_built_fmu_matches_in_process_wrapper(built_fmus):
    Scenario = wrapper_class("Scenario")

    # a fresh interpreter: a built FMU refuses to share one with the checkout's modules
    res = isolated(run_sequence, str(built_fmus["Scenario"]), [{}] * 1000, OUT, h=H, start=START, t0=55.0)
    assert res["error"] is None, res["error"]
    a = res["outputs"]   # across the fan-off event at 60 s
    b = _run(SlaveRunner(Scenario, start=START, t0=55.0), 1000)
    np.testing.assert_allclose(a, b, rtol=ROUND_OFF, atol=ROUND_OFF)
    assert a[0, OUT.index("fan_on")] == 1.0 and a[-1, OUT.index("fan_on")] == 0.0


@pytest.mark.fmu
def test_default_experiment_plays_example1(built_fmus):
    res = isolated(simulate_default, str(built_fmus["Scenario"]))
    assert res["time"][-1] == pytest.approx(280.0)
    for name in OUT:
        assert np.all(np.isfinite(np.asarray(res[name], dtype=float))), name
    t = res["time"]
    np.testing.assert_allclose(res["vx_c"], 15 * np.sin(t / 30 - 0.5 * math.pi) + 16, atol=1e-9)
    assert res["z_c"][-1] == pytest.approx(-80.0)
    assert np.all(res["F_xd"] == 0.0)
