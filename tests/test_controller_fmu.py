"""Controller FMU: the wrapper in-process (no build) and the built FMU through fmpy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from fmu_driver import SlaveRunner, isolated, run_sequence, simulate_default
from wrappers import wrapper_class

from microraptor.ndi import FlightState, NDIController, ReferenceState, outputs_dict
from microraptor.signals import CONTROLLER_DIAGNOSTICS, CONTROLLER_INPUTS, CONTROLLER_OUTPUTS

OUT = [s.name for s in CONTROLLER_OUTPUTS + CONTROLLER_DIAGNOSTICS]
IN = [s.name for s in CONTROLLER_INPUTS]
ROUND_OFF = 1e-12
H = 0.01


def _inputs(k: int) -> dict[str, float]:
    """A deterministic, varying flight: transition-like speeds, turning, climbing, wind-angle commands."""
    t = H * k
    V = 8.0 + 3.0 * math.sin(0.5 * t)
    gam, chi = 0.1 * math.sin(0.3 * t), 0.4 * math.sin(0.2 * t)
    vel = (V * math.cos(gam) * math.cos(chi), V * math.cos(gam) * math.sin(chi), -V * math.sin(gam))
    d = {"x_c": 10.0 * t, "y_c": 1.0, "z_c": -40.0 - 0.5 * t, "vx_c": 10.0, "vy_c": 0.2, "vz_c": -0.5,
         "ax_c": 0.1 * math.cos(t), "ay_c": 0.0, "az_c": 0.0,
         "x": 10.0 * t - 0.5, "y": 0.5, "z": -40.0, "vx": vel[0], "vy": vel[1], "vz": vel[2], "V": V,
         "gamma": gam, "chi": chi, "alpha": 0.1 + 0.05 * math.sin(t), "beta": 0.02, "mu": 0.1 * math.sin(t),
         "phi": 0.1 * math.sin(t), "theta": gam + 0.1, "psi": chi, "p": 0.05 * math.cos(t), "q": 0.02,
         "r": -0.01, "alpha_c": 0.12, "beta_c": 0.0, "mu_c": 0.15 * math.sin(0.7 * t)}
    return d


def _run(runner, n: int) -> np.ndarray:
    rows = []
    for k in range(n):
        runner.set(_inputs(k))
        runner.step(H)
        rows.append(runner.get(OUT))
    return np.array(rows, dtype=float)


def test_in_process_wrapper_matches_core():
    Controller = wrapper_class("Controller")

    got = _run(SlaveRunner(Controller), 300)
    core = NDIController(dt=H)
    want = []
    for k in range(300):
        u = _inputs(k)
        outer, inner = core.step(ReferenceState.from_mapping(u), FlightState.from_mapping(u),
                                 u["alpha_c"], u["beta_c"], u["mu_c"])
        o = outputs_dict(outer, inner)
        want.append([o[n] for n in OUT[:9]] + list(outer.a_des) + [outer.gamma_k, outer.chi_k])
    np.testing.assert_allclose(got, np.array(want), rtol=ROUND_OFF, atol=ROUND_OFF)


def test_gain_parameter_reaches_the_core():
    Controller = wrapper_class("Controller")

    a = SlaveRunner(Controller)
    b = SlaveRunner(Controller, start={"rate.K_q": 5.0})
    for r in (a, b):
        r.step(H)
    qa, qb = a.get(["m_c"])[0], b.get(["m_c"])[0]
    assert qb != qa and math.isfinite(qb)


@pytest.mark.fmu
def test_built_fmu_validates_clean(built_fmus):
    assert validate_fmu(str(built_fmus["Controller"])) == []


@pytest.mark.fmu
def test_built_fmu_matches_in_process_wrapper(built_fmus):
    Controller = wrapper_class("Controller")

    # a fresh interpreter: a built FMU refuses to share one with the checkout's modules
    res = isolated(run_sequence, str(built_fmus["Controller"]), [_inputs(k) for k in range(300)], OUT, h=H)
    assert res["error"] is None, res["error"]
    b = _run(SlaveRunner(Controller), 300)
    np.testing.assert_allclose(res["outputs"][1:], b, rtol=ROUND_OFF, atol=ROUND_OFF)


@pytest.mark.fmu
def test_built_fmu_rejects_nan_input_naming_it(built_fmus):
    res = isolated(run_sequence, str(built_fmus["Controller"]), [{}, {"alpha_c": float("nan")}], OUT, h=H)
    assert res["error"] is not None and res["failed_at"] == 1
    assert any(status >= 3 and "alpha_c" in msg for status, msg in res["log"])
    assert np.all(np.isfinite(res["outputs"]))


@pytest.mark.fmu
def test_default_experiment_answers_default_inputs(built_fmus):
    """Default inputs: 1 m below and 0.5 m/s behind the reference, alpha_c above alpha."""
    res = isolated(simulate_default, str(built_fmus["Controller"]))
    assert res["time"][-1] == pytest.approx(10.0)
    for name in OUT:
        assert np.all(np.isfinite(res[name])), name
    assert np.all(res["Vdot_des"] > 0)       # speed up towards 20 m/s
    assert np.all(res["gammadot_des"] > 0)   # climb towards the reference
    assert np.all(res["q_c"] > 0) and np.all(res["m_c"] > 0)   # pitch up towards alpha_c
    assert abs(res["p_c"]).max() < 1e-12 and abs(res["chidot_des"]).max() < 1e-12   # symmetric
