"""Scenarios: Eq. 21 and its integral, Example 2, hover hold, Eq. 22 disturbance, fan schedule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from microraptor.errors import ParameterError
from microraptor.scenario import (
    EXAMPLE_1,
    EXAMPLE_2,
    HOVER_HOLD,
    Eq22Disturbance,
    Scenario,
    default_scenario_data,
)
from microraptor.signals import SCENARIO_OUTPUTS

TABLE_TIMES = (117.0, 153.0, 193.3, 224.0, 260.2)   # docs/readings.md, Tables 2-3
DERIV_TOL = 1e-6        # issue 3: velocity is the derivative of position to 1e-6
FD_STEP = 1e-4          # s, central differences (truncation ~1e-9 here)
EXACT = 1e-9            # closed forms against the paper's equations
SPEC_FACT_TOL = 5e-3    # m/s: docs/readings.md quotes 1 and 31 m/s at rounded times

DATA = default_scenario_data()


def eq21_velocity(t: float) -> tuple[float, float, float]:
    """Eq. 21 written out as in the paper."""
    return (15 * math.sin(t / 30 - 0.5 * math.pi) + 16, 0.0, -2.0 if t <= 40 else 0.0)


@pytest.mark.parametrize("t", TABLE_TIMES + (0.0, 20.0, 40.0, 280.0))
def test_example1_matches_eq21(t):
    out = Scenario(EXAMPLE_1).outputs(t)
    np.testing.assert_allclose([out["vx_c"], out["vy_c"], out["vz_c"]], eq21_velocity(t), atol=EXACT)
    x_int = quad(lambda s: eq21_velocity(s)[0], 0.0, t, epsabs=1e-12, epsrel=1e-12)[0]
    z_int = quad(lambda s: eq21_velocity(s)[2], 0.0, t, points=[40.0], epsabs=1e-12)[0] if t > 0 else 0.0
    assert out["x_c"] == pytest.approx(x_int, abs=1e-6)
    assert out["y_c"] == 0.0
    assert out["z_c"] == pytest.approx(z_int, abs=1e-6)
    if t in TABLE_TIMES:  # altitude hold at 80 m above the start
        assert out["z_c"] == pytest.approx(-80.0, abs=EXACT) and out["vz_c"] == 0.0


def test_example1_facts_of_scenarios_md():
    sc = Scenario(EXAMPLE_1)
    assert sc.duration == 280.0
    for t, v in ((0.0, 1.0), (60 * math.pi, 1.0), (30 * math.pi, 31.0), (90 * math.pi, 31.0)):
        assert sc.outputs(t)["vx_c"] == pytest.approx(v, abs=EXACT)
    for t, v in ((188.5, 1.0), (94.25, 31.0), (282.7, 31.0)):
        assert sc.outputs(t)["vx_c"] == pytest.approx(v, abs=SPEC_FACT_TOL)
    speeds = [math.hypot(sc.outputs(t)["vx_c"], sc.outputs(t)["vz_c"]) for t in np.linspace(0, 40, 401)]
    assert min(speeds) == pytest.approx(math.sqrt(5.0), abs=1e-9)   # at least 2.24 m/s climbing
    r0 = sc.reference(0.0)
    assert r0.pos == (0.0, 0.0, 0.0) and r0.vel == pytest.approx((1.0, 0.0, -2.0))


def _check_derivatives(sc: Scenario, times) -> None:
    for t in times:
        a, b = sc.reference(t - FD_STEP), sc.reference(t + FD_STEP)
        r = sc.reference(t)
        for i in range(3):
            assert (b.pos[i] - a.pos[i]) / (2 * FD_STEP) == pytest.approx(r.vel[i], abs=DERIV_TOL), (t, i)
            assert (b.vel[i] - a.vel[i]) / (2 * FD_STEP) == pytest.approx(r.acc[i], abs=DERIV_TOL), (t, i)


@pytest.mark.parametrize("scenario", [EXAMPLE_1, EXAMPLE_2, HOVER_HOLD])
def test_velocity_and_acceleration_are_derivatives(scenario):
    sc = Scenario(scenario)
    times = np.random.default_rng(scenario).uniform(FD_STEP, sc.duration - FD_STEP, 200)
    kinks = (DATA.example1.t_climb,) if scenario == EXAMPLE_1 else ()
    _check_derivatives(sc, [t for t in times if all(abs(t - k) > 2 * FD_STEP for k in kinks)])


def test_example1_position_is_continuous_at_end_of_climb():
    sc = Scenario(EXAMPLE_1)
    t = DATA.example1.t_climb
    assert sc.reference(t - 1e-9).pos[2] == pytest.approx(sc.reference(t + 1e-9).pos[2], abs=1e-8)


def test_example2_reading():
    sc = Scenario(EXAMPLE_2)
    d = DATA.example2
    w = math.pi / (d.t_2 - d.t_1)
    r0 = sc.reference(0.0)
    assert r0.vel == pytest.approx((5.0, 0.0, 0.0)) and r0.pos == pytest.approx((0.0, 0.0, -40.0))
    assert r0.acc[1] == pytest.approx(0.0, abs=1e-12)  # starts from rest sideways
    # the lateral-acceleration extremes fall at the Table 4 times (+A_1 w, then -A_2 w), where
    # the lateral velocity crosses zero
    for t, ay_peak in ((d.t_1, d.A_1 * w), (d.t_2, -d.A_2 * w)):
        r = sc.reference(t)
        assert r.acc[1] == pytest.approx(ay_peak, rel=1e-9) and r.vel[1] == pytest.approx(0.0, abs=1e-9)
        jerk = (sc.reference(t + FD_STEP).acc[1] - sc.reference(t - FD_STEP).acc[1]) / (2 * FD_STEP)
        assert abs(jerk) < 1e-3 * abs(ay_peak) * w
    # about zero: no drift sideways over the manoeuvre
    vy = [sc.reference(t).vel[1] for t in np.linspace(0.0, d.duration, 4001)]
    assert abs(np.mean(vy)) < 0.05 * max(np.abs(vy))
    _check_derivatives(sc, [1.0, 8.0, d.t_1, 20.0, d.t_2, 33.0])
    for t in np.linspace(0, d.duration, 41):
        r = sc.reference(t)
        assert r.pos[2] == -d.altitude and r.vel[2] == 0.0
        assert r.vel[0] == pytest.approx(min(d.V_x0 + d.a_x * t, d.V_x_max))
    cap = Scenario(EXAMPLE_2, data=DATA.replace({"example2.V_x_max": 8.0}))
    _check_derivatives(cap, [5.0, 20.0, 30.0])
    assert cap.reference(30.0).vel[0] == 8.0


def test_hover_hold_is_at_rest():
    sc = Scenario(HOVER_HOLD)
    for t in (0.0, 10.0, sc.duration):
        r = sc.reference(t)
        assert r.vel == (0.0, 0.0, 0.0) and r.acc == (0.0, 0.0, 0.0)
        assert r.pos == (0.0, 0.0, -DATA.hover.altitude)


# ----------------------------------------------------------------------------- disturbance
def _forces(seed: int, times) -> np.ndarray:
    sc = Scenario(EXAMPLE_1, disturbance_on=True, seed=seed)
    return np.array([sc.outputs(t)[k] for t in times for k in ("F_xd", "F_yd", "F_zd")]).reshape(-1, 3)


def test_disturbance_reproducible_by_seed():
    times = np.linspace(0, 280, 2801)
    a = _forces(42, times)
    b = _forces(42, times)
    np.testing.assert_array_equal(a, b)
    # query order does not matter
    d = Eq22Disturbance(DATA.disturbance, 42)
    back = np.array([d.force(t) for t in times[::-1]])[::-1]
    np.testing.assert_array_equal(a, back)
    assert not np.allclose(a, _forces(43, times))


def test_disturbance_within_eq22_envelope_and_held():
    d = DATA.disturbance
    amp = np.array([d.amp_x, d.amp_y, d.amp_z])
    times = np.linspace(0, 280, 28001)
    F = _forces(7, times)
    s = np.sin(d.omega * times)
    assert np.all(np.abs(F) <= amp * np.abs(s)[:, None] + 1e-12)      # |F_i| <= amp_i |sin|, U in [0, 1]
    assert np.all(np.sign(F) * np.sign(s)[:, None] >= 0)               # U >= 0: same sign as sin
    dist = Eq22Disturbance(d, 7)
    U = np.array([dist.factors(t) for t in times])
    assert np.all((U >= 0) & (U < 1))
    k = np.floor(times / d.hold + 1e-9).astype(int)
    for kk in np.unique(k):
        block = U[k == kk]
        assert np.all(block == block[0])                                # constant over each 3 s hold
        mask = (k == kk) & (np.abs(s) > 0.05)
        np.testing.assert_allclose(F[mask] / (amp * s[mask, None]), np.broadcast_to(block[0], F[mask].shape),
                                   rtol=1e-12)
    assert len({tuple(u) for u in U[:: int(d.hold / 0.01)]}) > 80      # new draw every hold
    # the held factors fill [0, 1]: a mean near 1/2 over 94 holds and 3 axes (4 sigma)
    draws = np.array([dist.factors(3.0 * j) for j in range(94)])
    assert abs(draws.mean() - 0.5) < 4 * math.sqrt(1 / 12 / draws.size)


def test_disturbance_off_is_zero():
    out = Scenario(EXAMPLE_1, disturbance_on=False, seed=3).outputs(12.3)
    assert (out["F_xd"], out["F_yd"], out["F_zd"]) == (0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------- events, interface
def test_fan_schedule_event():
    on = Scenario(EXAMPLE_1, fan_schedule=False)
    sched = Scenario(EXAMPLE_1, fan_schedule=True)
    for t in np.linspace(0, 280, 561):
        assert on.outputs(t)["fan_on"] == 1.0
        expect = 0.0 if 60.0 <= t < 130.0 else 1.0
        assert sched.outputs(t)["fan_on"] == expect
    assert sched.outputs(60.0)["fan_on"] == 0.0 and sched.outputs(130.0)["fan_on"] == 1.0
    assert sched.fan.event_times() == (60.0, 130.0)
    moved = Scenario(EXAMPLE_1, fan_schedule=True, data=DATA.replace({"fan.t_off": 10.0, "fan.t_on": 20.0}))
    assert moved.outputs(15.0)["fan_on"] == 0.0 and moved.outputs(60.0)["fan_on"] == 1.0


def test_outputs_cover_the_signal_table():
    names = [s.name for s in SCENARIO_OUTPUTS]
    for scenario in (EXAMPLE_1, EXAMPLE_2, HOVER_HOLD):
        out = Scenario(scenario, disturbance_on=True).outputs(5.0)
        assert sorted(out) == sorted(names)
        assert all(math.isfinite(v) for v in out.values())


def test_bad_parameters_raise():
    with pytest.raises(ParameterError):
        Scenario(4)
    with pytest.raises(ParameterError):
        DATA.replace({"disturbance.hold": 0.0})
    with pytest.raises(ParameterError):
        DATA.replace({"fan.t_on": 10.0})
    with pytest.raises(ParameterError):
        DATA.replace({"example1.nope": 1.0})
    with pytest.raises(ParameterError):
        Scenario(EXAMPLE_1).reference(float("nan"))
