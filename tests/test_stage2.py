"""Stage 2 (Eq. 18 s.t. Eq. 14/15 and Eq. 17) and the constraint strategy (Eq. 19-20)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from microraptor.allocation import EffectorState, MomentDemand, Stage2Allocator
from microraptor.allocation.limits import FanSwitch
from microraptor.params import default_params
from microraptor.propulsion import effector_wrench

VP = default_params()
D = math.radians
# Table 2 (strategy 1): T_L, T_R, T_F (N), delta_L, delta_R, delta_F (deg)
TABLE2 = {
    153.0: (8.117, 8.111, 11.13, -52.55, -53.6, 0.3158),
    193.3: (12.31, 12.22, 24.39, -81.75, -89.31, 0.2814),
    224.0: (8.285, 8.274, 10.06, -46.04, -47.73, -0.435),
}
HOVER_TOL = (0.5, 0.5)  # N, deg at 193.3 s (issue 4)
TRANSITION_TOL = (2.0, 4.0)  # N, deg at 153 s and 224 s
C11_TOL = (0.01, 0.01)  # N, deg
WRENCH_TOL = 1e-6  # N, N m


def _speed(t: float) -> float:
    return 15.0 * math.sin(t / 30.0 - 0.5 * math.pi) + 16.0


def _table_case(t: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    r = TABLE2[t]
    u = (r[0], r[1], r[2], D(r[3]), D(r[4]), D(r[5]))
    return u, effector_wrench(*u, VP.geometry)


@pytest.mark.parametrize(("t", "tol"), [(193.3, HOVER_TOL), (153.0, TRANSITION_TOL), (224.0, TRANSITION_TOL)])
def test_table2_effectors(t: float, tol: tuple[float, float]) -> None:
    u, (Tx, Ty, Tz, l, m, n) = _table_case(t)
    s2 = Stage2Allocator(strategy="strategy1")
    # a long period so the rate limits do not bind: the optimum itself is compared
    r = s2.solve((Tx, Ty, Tz), MomentDemand(l, m, n), _speed(t), True, EffectorState(*u, 0.0, 0.0), dt=1.0)
    c = r.commands.as_tuple()
    assert r.info.success and not r.info.fallback
    for k in range(3):
        assert c[k] == pytest.approx(u[k], abs=tol[0])
        assert math.degrees(c[3 + k]) == pytest.approx(math.degrees(u[3 + k]), abs=tol[1])
    assert r.achieved.as_tuple() == pytest.approx(r.demand.as_tuple(), abs=WRENCH_TOL)


C11_STARTS = [(6.0, 6.0, 0.0, 0.02, -0.02, 0.0, 0.0, 0.0), (3.0, 9.0, 0.0, -0.3, 0.1, 0.0, 0.0, 0.0)]


@pytest.mark.parametrize("start", C11_STARTS)
def test_c11_fan_off_optimum(start: tuple[float, ...]) -> None:
    T = 6.122
    s2 = Stage2Allocator(strategy="strategy2")
    r = s2.solve((2 * T, 0.0, 0.0), MomentDemand(0.0, 0.0, 0.0), _speed(260.2), False,
                 EffectorState(*start), dt=1.0)
    c = r.commands
    assert c.T_L == pytest.approx(T, abs=C11_TOL[0]) and c.T_R == pytest.approx(T, abs=C11_TOL[0])
    assert c.T_F == 0.0
    for d in (c.delta_L, c.delta_R, c.delta_F, c.delta_a, c.delta_e):
        assert math.degrees(d) == pytest.approx(0.0, abs=C11_TOL[1])


def test_fan_off_ignores_side_thrust_and_leaves_pitch_to_elevator() -> None:
    s2 = Stage2Allocator()
    r = s2.solve((10.0, 3.0, -5.0), MomentDemand(0.0, 0.0, 0.0), 20.0, False,
                 EffectorState(5.0, 5.0, 0.0, 0.0, 0.0, 0.0), dt=1.0)
    assert r.demand.Ty == 0.0 and r.commands.T_F == 0.0
    # Eq. 15: m_T = d_xt Tz is fixed; the elevator takes it back
    assert r.achieved.m == pytest.approx(0.0, abs=WRENCH_TOL)
    assert r.commands.delta_e != 0.0


def test_hover_no_surface_authority_is_finite() -> None:
    s2 = Stage2Allocator()
    # yaw needs T_L cos d_L != T_R cos d_R, so a little forward thrust (cos d >= 0 on [-90, 15] deg)
    r = s2.solve((1.0, 0.0, -49.0), MomentDemand(0.3, -0.2, 0.05), 0.0, True,
                 EffectorState(12.0, 12.0, 24.0, D(-85), D(-85), 0.0), dt=1.0)
    assert r.commands.delta_a == 0.0 and r.commands.delta_e == 0.0
    assert r.achieved.as_tuple() == pytest.approx(r.demand.as_tuple(), abs=WRENCH_TOL)


def test_rate_limit_and_saturation_reweighting() -> None:
    """A demand out of reach in one period: the commands stop at the Eq. 19 window and saturate."""
    s2 = Stage2Allocator()
    prev = EffectorState(10.0, 10.0, 0.5, 0.0, 0.0, 0.0)
    dt = 0.01
    r = s2.solve((15.0, 0.0, -45.0), MomentDemand(0.0, 0.0, 0.0), 5.0, True, prev, dt)
    step = VP.engines.delta_rate * dt
    assert r.commands.delta_L == pytest.approx(-step, rel=1e-9)
    assert r.commands.delta_R == pytest.approx(-step, rel=1e-9)
    assert r.saturated[3] and r.saturated[4]  # nozzles on the rate step
    assert r.achieved.Tz > r.demand.Tz + 1.0  # out of reach this period
    # ... and what cannot be had is force, not the pitch balance (moments are priced higher)
    assert abs(r.achieved.m - r.demand.m) < 0.1 * abs(r.achieved.Tz - r.demand.Tz)
    assert not r.info.fallback
    # T_F beyond its self-correction range raises its weight in the next cycle
    w0 = s2.weights((0.0, 0.0, 0.0, 1.0, 0.0))
    for _ in range(3):
        r = s2.solve((0.0, 0.0, -45.0), MomentDemand(0.0, 0.0, 0.0), 5.0, True, None, dt)
    s2.sc.update({"T_F": 40.0}, dt)
    w1 = s2.weights((0.0, 0.0, 0.0, 1.0, 0.0))
    assert w1[2] / w1[0] > w0[2] / w0[0]


def test_failed_solve_falls_back_and_is_flagged() -> None:
    s2 = Stage2Allocator()
    cfg = s2.config
    cfg = replace(cfg, casadi_options=dict(cfg.casadi_options, max_iter=1),
                  stage2=replace(cfg.stage2, rescue_backend=""))
    s2 = Stage2Allocator(config=cfg)
    prev = EffectorState(3.0, 20.0, 30.0, D(-80), D(10), D(10), 0.0, 0.0)
    r = s2.solve((20.0, -5.0, -30.0), MomentDemand(1.0, -1.0, 0.5), 12.0, True, prev, dt=0.01)
    assert r.info.fallback and not r.info.success
    assert r.commands.as_tuple()[:6] == pytest.approx(prev.as_tuple()[:6], abs=1e-12)
    assert all(math.isfinite(v) for v in r.commands.as_tuple() + r.achieved.as_tuple())


def test_non_finite_inputs_never_give_nan() -> None:
    s2 = Stage2Allocator()
    nan = float("nan")
    r = s2.solve((nan, 1.0, -20.0), MomentDemand(nan, 0.0, float("inf")), nan, True,
                 EffectorState(nan, 5.0, 5.0, 0.0, nan, 0.0, 0.0, 0.0), dt=0.01)
    assert all(math.isfinite(v) for v in r.commands.as_tuple() + r.achieved.as_tuple())


def test_fan_switch_hysteresis() -> None:
    fs = FanSwitch(on=0.4, off=0.2)
    seq = [(True, 0.0, False), (True, 0.3, False), (True, 0.45, True), (True, 0.3, True), (True, 0.1, False),
           (True, 0.3, False), (True, 0.5, True), (False, 0.5, False)]
    for enabled, T_F, want in seq:
        assert fs.update(enabled, T_F) is want


def test_nozzle_pairing_fades_with_thrust() -> None:
    """The pairing weight restores the curvature Eq. 18 lacks at low thrust (it falls as 1 / T^2)."""
    from microraptor.allocation.config import config_with_flat, default_config

    s2 = Stage2Allocator(strategy="strategy1")
    k0, T0 = s2.config.stage2.nozzle_pairing, s2.config.stage2.nozzle_pairing_thrust
    assert k0 > 0.0  # on in the data
    assert s2.pairing((0.0, 0.0)) == pytest.approx(k0)
    assert s2.pairing((T0, T0)) == pytest.approx(k0 / 2)
    assert s2.pairing((24.4, 24.4)) < 0.1 * k0  # strategy-2 hover: the moments set the split
    off = Stage2Allocator(config=config_with_flat(default_config(), {"stage2.nozzle_pairing": 0.0},
                                                  strategy="strategy1"), strategy="custom")
    assert off.pairing((0.0, 0.0)) == 0.0


@pytest.mark.parametrize("fan_active", [True, False])
def test_the_component_guess_solves_eq14_for_the_demand(fan_active: bool) -> None:
    """The solver's start point: Eq. 14 (fan on) or 15 (off) are linear in the thrust components,
    so the guess produces the demanded forces and the thrust-vector moments exactly: l_T the roll
    demand clipped into its Eq. 17 range, m_T the middle of its range, n_T the yaw demand less what the
    ailerons' yaw (Cn_da / Cl_da of their roll) makes."""
    import numpy as np

    from microraptor.params import default_params
    from microraptor.propulsion import effector_wrench

    vp = default_params()
    s2 = Stage2Allocator()
    Txd, Tyd, Tzd, l_c, n_c = 14.0, 0.8, -30.0, 0.9, -0.4
    l_lo, l_hi, m_lo, m_hi = -0.5, 0.6, -0.3, 0.7
    p = np.array([Txd, Tyd if fan_active else 0.0, Tzd, l_c, n_c, l_lo, l_hi, m_lo, m_hi] + [0.0] * 40)
    x = s2._component_guess(p, fan_active, 2)
    assert len(x) == (6 if fan_active else 4) + 2 and not np.any(x[-2:])
    T_L, T_R, T_F, d_L, d_R, d_F = (x[0], x[1], x[2], x[3], x[4], x[5]) if fan_active else (
        x[0], x[1], 0.0, x[2], x[3], 0.0)
    l_T = min(max(l_c, l_lo), l_hi)
    n_T = n_c - vp.aero.Cn_da / vp.aero.Cl_da * (l_c - l_T)
    got = effector_wrench(T_L, T_R, T_F, d_L, d_R, d_F, vp.geometry)
    if fan_active:
        want = (Txd, Tyd, Tzd, l_T, 0.5 * (m_lo + m_hi), n_T)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-12)
    else:  # four equations: m_T follows from Tz (Eq. 15), Ty is zero
        assert (got[0], got[1], got[2], got[3], got[5]) == pytest.approx((Txd, 0.0, Tzd, l_T, n_T), rel=1e-12,
                                                                         abs=1e-12)
