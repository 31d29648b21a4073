"""Stage 1 (Eq. 7 s.t. Eq. 2): the paper's steady optima (SCENARIOS.md C7) and the force balance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from microraptor import frames
from microraptor.allocation import FlightState, Stage1Allocator, TranslationalDemand
from microraptor.params import default_params
from microraptor.plant import body_wrench, default_aero, rigid_body_derivative

TABLE_TIMES = (117.0, 153.0, 193.3, 224.0, 260.2)
C7_STRATEGY1_DEG = (0.16, 15.2, 0.46, 14.8, 0.13)
C7_STRATEGY2_DEG = (0.16, 37.9, 84.6)
C7_TOL_DEG = 1.0
BALANCE_TOL = 1e-6  # m/s^2: Eq. 2 against the plant's own rigid-body equations
VP = default_params()


def example1_reference(t: float) -> tuple[float, float]:
    """Reference speed (m/s) and its rate (m/s^2) of Eq. 21 in level flight."""
    return 15.0 * math.sin(t / 30.0 - 0.5 * math.pi) + 16.0, 0.5 * math.cos(t / 30.0 - 0.5 * math.pi)


def _steady_alpha_deg(strategy: str, t: float) -> float:
    s1 = Stage1Allocator(strategy=strategy, alpha_balance="zero")
    V, Vd = example1_reference(t)
    sol = s1.steady_optimum(TranslationalDemand(Vd, 0.0, 0.0), FlightState(V, 0.0, 0.0, 0.0, 0.0, 0.0))
    return math.degrees(sol.x[0])


@pytest.mark.parametrize(("t", "alpha_deg"), list(zip(TABLE_TIMES, C7_STRATEGY1_DEG, strict=True)))
def test_c7_strategy1(t: float, alpha_deg: float) -> None:
    assert _steady_alpha_deg("strategy1", t) == pytest.approx(alpha_deg, abs=C7_TOL_DEG)


@pytest.mark.parametrize(("t", "alpha_deg"), list(zip(TABLE_TIMES[:3], C7_STRATEGY2_DEG, strict=True)))
def test_c7_strategy2(t: float, alpha_deg: float) -> None:
    assert _steady_alpha_deg("strategy2", t) == pytest.approx(alpha_deg, abs=C7_TOL_DEG)


def _plant_acceleration(state: FlightState, alpha: float, beta: float, mu: float,
                        T: tuple[float, float, float]) -> np.ndarray:
    """NED acceleration from the plant's own equations with the vehicle flown at these angles."""
    L_bg = frames.matmul(frames.L_ba(alpha, beta), frames.matmul(frames.L_ak(mu),
                                                                 frames.L_kg(state.gamma, state.chi)))
    L_gb = frames.transpose(L_bg)
    q = frames.euler_to_quat(*frames.dcm_to_euler(L_gb))
    v_ned = frames.matvec(frames.transpose(frames.L_kg(state.gamma, state.chi)), (state.V, 0.0, 0.0))
    x = [0.0, 0.0, 0.0, *v_ned, *q, 0.0, 0.0, 0.0]
    F, M = body_wrench(x, [0.0] * 10, (0.0, 0.0, 0.0), VP, default_aero(VP))
    F = (F[0] + T[0], F[1] + T[1], F[2] + T[2])
    return np.array(rigid_body_derivative(x, F, M, VP)[3:6])


@pytest.mark.parametrize("fan_active", [True, False])
@pytest.mark.parametrize(
    ("V", "gamma", "chi", "Vd", "chid", "gd"),
    [(10.0, 0.0, 0.0, 0.3, 0.0, 0.0), (2.5, 1.1, 0.4, 0.1, 0.0, 0.0), (15.0, 0.1, -1.0, -0.2, 0.15, 0.02),
     (26.0, -0.05, 2.0, 0.0, -0.08, -0.01)],
)
def test_eq2_against_plant(V: float, gamma: float, chi: float, Vd: float, chid: float, gd: float,
                           fan_active: bool) -> None:
    s1 = Stage1Allocator(strategy="strategy1")
    state = FlightState(V, gamma, chi, 0.0, 0.0, 0.0)
    demand = TranslationalDemand(Vd, chid, gd)
    r = s1.solve(demand, state, fan_active=fan_active)
    assert r.info.success and not r.info.fallback
    if not fan_active:
        assert r.Ty_c == 0.0
    acc = _plant_acceleration(state, r.alpha_c, r.beta_c, r.mu_c, (r.Tx_c, r.Ty_c, r.Tz_c))
    want = frames.matvec(frames.transpose(frames.L_kg(gamma, chi)), (Vd, V * chid * math.cos(gamma), -V * gd))
    assert acc == pytest.approx(np.array(want), abs=BALANCE_TOL)


def test_alpha_balance_minus_gamma_pitches_down_in_climb() -> None:
    state = FlightState(8.0, math.radians(15.0), 0.0, 0.0, 0.0, 0.0)
    demand = TranslationalDemand(0.0, 0.0, 0.0)
    a_mg = Stage1Allocator(strategy="strategy1").steady_optimum(demand, state).x[0]
    a_0 = Stage1Allocator(strategy="strategy1", alpha_balance="zero").steady_optimum(demand, state).x[0]
    assert a_mg < a_0


def test_cycle_iteration_moves_toward_steady_optimum() -> None:
    V, Vd = example1_reference(153.0)
    state, demand = FlightState(V, 0.0, 0.0, 0.0, 0.0, 0.0), TranslationalDemand(Vd, 0.0, 0.0)
    s1 = Stage1Allocator(strategy="strategy1", alpha_balance="zero")
    target = s1.steady_optimum(demand, state).x[0]
    first = s1.solve(demand, state).alpha_c
    for _ in range(200):
        last = s1.solve(demand, state)
    assert 0.0 < first < last.alpha_c < target  # no jump (S1 term), monotone approach
    assert last.info.iterations <= 3  # warm-started


def test_self_correction_from_out_of_range_side_thrust() -> None:
    # strong lateral demand at low speed: the cheap vane side force leaves its 7.8 N range
    s1 = Stage1Allocator(strategy="strategy1")
    state, demand = FlightState(6.0, 0.0, 0.0, 0.0, 0.0, 0.0), TranslationalDemand(0.0, 1.5, 0.0)
    w0 = None
    for _ in range(1000):
        r = s1.solve(demand, state, fan_active=True)
        w0 = w0 or r.weights
        if r.out_of_range:
            break
    assert r.out_of_range
    assert r.out_of_range == ("Ty",)
    r2 = s1.solve(demand, state, fan_active=True)
    assert r2.weights[7] / r2.weights[6] > w0[7] / w0[6]  # w_Ty against w_Tx
    assert r2.weights[7] / r2.weights[3] > w0[7] / w0[3]  # the thrust group against S2
    assert abs(r2.Ty_c) < abs(r.Ty_c)
