"""Stage 1 (Eq. 7 s.t. Eq. 2): the force balance, rate windows, the graceful miss (C7: test_allocation_optimality)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from microraptor import frames
from microraptor.aero import default_aero
from microraptor.allocation import FlightState, Stage1Allocator, TranslationalDemand
from microraptor.allocation.config import AllocationConfig, default_config
from microraptor.allocation.records import Stage1Result
from microraptor.allocation.stage1 import thrust_for_angles
from microraptor.params import default_params
from microraptor.plant import body_wrench, rigid_body_derivative

BALANCE_TOL = 1e-6  # m/s^2: Eq. 2 against the plant's own rigid-body equations
WIDE_VANE = (math.radians(12.0), math.radians(20.0))  # rad: a vane reach beyond Ty's 7.8 N range in hover
RESIDUAL_TOL = 1e-7  # N: Eq. 2 miss of an exact (zero-slack) answer
SETTLE_CYCLES = 300  # stage-1 cycles for the wind angles to ramp to a new demand
VP = default_params()


def example1_reference(t: float) -> tuple[float, float]:
    """Reference speed (m/s) and its rate (m/s^2) of Eq. 21 in level flight."""
    return 15.0 * math.sin(t / 30.0 - 0.5 * math.pi) + 16.0, 0.5 * math.cos(t / 30.0 - 0.5 * math.pi)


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
    # the engines may be planned to their full thrust: the fan-off climb at 2.5 m/s needs 50 of their 51 N
    s1 = Stage1Allocator(strategy="strategy1", config=_with_stage1(engine_reserve=0.0))
    state = FlightState(V, gamma, chi, 0.0, 0.0, 0.0)
    demand = TranslationalDemand(Vd, chid, gd)
    # the wind angles ramp from the measured ones within their rate window (a bank for a
    # lateral demand without the vane's side force takes a few cycles, elastic Eq. 2 meanwhile)
    for _ in range(SETTLE_CYCLES):
        r = s1.solve(demand, state, fan_active=fan_active)
        assert not r.info.fallback
        if r.info.success:
            break
    assert r.residual <= RESIDUAL_TOL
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


def _with_stage1(**changes: object) -> AllocationConfig:
    """The default allocation data with some stage-1 fields replaced."""
    cfg = default_config()
    return replace(cfg, stage1=replace(cfg.stage1, **changes))


def test_self_correction_from_out_of_range_side_thrust() -> None:
    # strong lateral demand at low speed: the cheap vane side force leaves its 7.8 N range; while
    # the bank ramps in the demand is missed (elastic Eq. 2, Ty on its cone), then met exactly.
    # The yaw balance (|Ty| <= d_yt Tx / d_xf) would keep Ty far inside the range: off here.
    s1 = Stage1Allocator(strategy="strategy1", config=_with_stage1(coupling_angles=WIDE_VANE, yaw_balance=0.0))
    state, demand = FlightState(6.0, 0.0, 0.0, 0.0, 0.0, 0.0), TranslationalDemand(0.0, 1.5, 0.0)
    w0 = None
    for _ in range(1000):
        r = s1.solve(demand, state, fan_active=True)
        w0 = w0 or r.weights
        if r.out_of_range and r.residual <= RESIDUAL_TOL:
            break
    assert r.out_of_range
    assert r.out_of_range == ("Ty",)
    r2 = s1.solve(demand, state, fan_active=True)
    assert r2.weights[7] / r2.weights[6] > w0[7] / w0[6]  # w_Ty against w_Tx
    assert r2.weights[7] / r2.weights[3] > w0[7] / w0[3]  # the thrust group against S2
    assert abs(r2.Ty_c) < abs(r.Ty_c)


YAW_TOL = 1e-7  # N: the yaw-balance rows of a converged solve


@pytest.mark.parametrize("V", [2.0, 6.0, 12.0])
def test_vane_side_force_within_the_engines_yaw_balance(V: float) -> None:
    # a lateral demand at low forward thrust: the vane would give the side force cheaply, but its
    # yawing moment (d_xf ahead) can only be held by the engines' forward thrust (d_yt out)
    # 1.5 m/s^2 of lateral acceleration (chidot = a / V)
    state, demand = FlightState(V, 0.0, 0.0, 0.0, 0.0, 0.0), TranslationalDemand(0.0, 1.5 / V, 0.0)
    g = VP.geometry
    on, off = Stage1Allocator(strategy="strategy1"), Stage1Allocator(strategy="strategy1",
                                                                     config=_with_stage1(yaw_balance=0.0))
    k = on.config.stage1.yaw_balance
    assert k == 2.0  # the data's default: the vane takes at most half the engines' differential
    T2 = 2.0 * (VP.engines.T_max - on.config.stage1.engine_reserve)
    for _ in range(300):  # 3 s: the bank ramps in at its rate window
        r_on, r_off = on.solve(demand, state), off.solve(demand, state)
        assert k * g.d_xf * abs(r_on.Ty_c) <= g.d_yt * min(r_on.Tx_c, T2 - r_on.Tx_c) + YAW_TOL
    assert r_on.info.success and r_on.residual <= RESIDUAL_TOL  # still met (bank and sideslip)
    # without the bound: a side force beyond that share of the engines' differential
    assert k * g.d_xf * abs(r_off.Ty_c) > 1.05 * g.d_yt * r_off.Tx_c


def test_yaw_reserve_keeps_forward_thrust_in_a_drag_deceleration() -> None:
    # 20 m/s, a deceleration beyond what drag gives: with the reserve off both engines go to rest
    # (no yawing moment left); with it (the data's 4 deg), Tx stays at q S b |Cn_beta| sin(4 deg) / d_yt
    state, demand = FlightState(20.0, 0.0, 0.0, math.radians(5.0), 0.0, 0.0), TranslationalDemand(-2.0, 0.0, 0.0)
    on = Stage1Allocator(strategy="strategy1")
    off = Stage1Allocator(strategy="strategy1", config=_with_stage1(yaw_reserve_beta=0.0))
    assert on.config.stage1.yaw_reserve_beta == pytest.approx(math.radians(4.0))  # the data's default
    assert off.yaw_reserve(20.0) == 0.0
    g, a = VP.geometry, VP.aero
    want = 0.5 * VP.environment.rho * 20.0**2 * g.S * g.b * abs(a.Cn_beta) * math.sin(math.radians(4.0)) / g.d_yt
    assert on.yaw_reserve(20.0) == pytest.approx(want, rel=1e-12)
    assert on.yaw_reserve(0.0) == 0.0  # nothing in hover
    for _ in range(100):
        r_on, r_off = on.solve(demand, state), off.solve(demand, state)
    assert r_off.Tx_c < 1e-6
    assert r_on.Tx_c == pytest.approx(want, abs=1e-6)
    assert not r_on.info.fallback and r_on.residual > r_off.residual  # the deceleration missed by more


RATE_TOL = 1e-9  # rad: round-off on the rate window
STEADY_TOL_DEG = 0.05


def test_rate_window_turns_a_jump_into_a_ramp() -> None:
    # strategy 2 from a strategy-1 attitude at low speed: the optimum is a tail-sitter pitch
    # ~70 deg away; the command ramps at stage1.angle_rate, then settles on the optimum
    state = FlightState(2.24, math.radians(63.4), 0.0, math.radians(-48.6), 0.0, 0.0)
    demand = TranslationalDemand(0.0, 0.0, 0.0)
    s1 = Stage1Allocator(strategy="strategy2")
    rate = s1.config.stage1.angle_rate[0]
    dt = 0.01
    target = s1.steady_optimum(demand, state).x[0]
    prev, steps = state.alpha, 0
    while steps < 2000:
        r = s1.solve(demand, state, dt=dt)
        assert abs(r.alpha_c - prev) <= rate * dt + RATE_TOL
        prev, steps = r.alpha_c, steps + 1
        if abs(r.alpha_c - target) < math.radians(STEADY_TOL_DEG):
            break
    assert steps >= (target - state.alpha) / (rate * dt) - 1  # it took the ramp's time
    assert math.degrees(prev) == pytest.approx(math.degrees(target), abs=STEADY_TOL_DEG)


def test_window_follows_the_pitch_attitude_not_alpha() -> None:
    # the frame's gamma_k jumps by 10 deg between two cycles: with the pitch-referenced change
    # term the commanded pitch gamma_k + alpha_c moves by less than the window
    s1 = Stage1Allocator(strategy="strategy2")
    assert s1.config.stage1.pitch_referenced > 0.5
    dt = 0.01
    demand = TranslationalDemand(0.0, 0.0, 0.0)
    g0, g1 = math.radians(50.0), math.radians(60.0)
    s0 = FlightState(2.5, g0, 0.0, math.radians(30.0), 0.0, 0.0)
    for _ in range(500):
        r0 = s1.solve(demand, s0, dt=dt)
    r1 = s1.solve(demand, FlightState(2.5, g1, 0.0, s0.alpha, 0.0, 0.0), dt=dt)
    assert abs((g1 + r1.alpha_c) - (g0 + r0.alpha_c)) <= s1.config.stage1.angle_rate[0] * dt + RATE_TOL


CONE_TOL = 1e-6  # N: the thrust-coupling rows at a converged answer


def _cone_excess(s1: Stage1Allocator, r, Tz_prev: float) -> float:  # noqa: ANN001
    """Largest excess (N) of the thrust coupling (positive: outside), written from Eq. 14.

    The nozzles: Tz <= Tx tan(nozzle) less the running fan's least lift.  The vane: |Ty| <= tan(vane)
    times the fan's lift beyond the vane's floor, the fan's lift being d_xt / (d_xt + d_xf) of -Tz
    (the pitch row of Eq. 14 with no pitching moment of the thrust), of the previous cycle's Tz.
    The yaw balance: k d_xf |Ty| <= d_yt min(Tx, 2 (T_max - reserve) - Tx).
    """
    c1, g = s1.config.stage1, s1.params.geometry
    nozzle, vane = c1.coupling_angles
    lift = max(-g.d_xt * Tz_prev / (g.d_xt + g.d_xf) - c1.vane_lift_floor, 0.0)
    T2 = 2.0 * (s1.params.engines.T_max - c1.engine_reserve)
    return max(r.Tz_c - r.Tx_c * math.tan(nozzle) + s1.config.stage2.fan_floor,
               abs(r.Ty_c) - lift * math.tan(vane),
               c1.yaw_balance * g.d_xf * abs(r.Ty_c) - g.d_yt * min(r.Tx_c, T2 - r.Tx_c))


@pytest.mark.parametrize(("V", "chid"), [(28.0, 0.0), (20.0, 0.12)])
def test_thrust_coupling_cone(V: float, chid: float) -> None:
    """Cruise (fast, and turning): stage 1 asks only for thrust that tilted engines and fan can make.

    Without the coupling rows the nearly free thrust goes where Eq. 14 cannot reach (a downward
    or sideways push with little forward thrust); with them every cycle stays inside the cone.
    """
    state = FlightState(V, 0.0, 0.0, 0.0, 0.0, 0.0)
    demand = TranslationalDemand(0.0, chid, 0.0)
    coupled = Stage1Allocator(strategy="strategy1")
    cfg = coupled.config
    uncoupled = replace(cfg.stage1, coupling_angles=(math.pi / 2,) * 2, yaw_balance=0.0)
    free = Stage1Allocator(strategy="strategy1", config=replace(cfg, stage1=uncoupled))
    worst_free = -math.inf
    Tz_prev = Tz_free = thrust_for_angles(demand, state, 0.0, 0.0, 0.0, coupled.params)[2]
    for _ in range(SETTLE_CYCLES // 3):
        r = coupled.solve(demand, state)
        excess = _cone_excess(coupled, r, Tz_prev)
        # the first cycles may ramp towards a bank the window cannot reach yet (fallback)
        assert r.info.fallback or excess <= CONE_TOL
        Tz_prev = r.Tz_c
        rf = free.solve(demand, state)
        worst_free = max(worst_free, _cone_excess(coupled, rf, Tz_free))
        Tz_free = rf.Tz_c
    assert not r.info.fallback and excess <= CONE_TOL
    assert worst_free > CONE_TOL


DECEL_V = 19.0  # m/s: Example 2's deceleration at speed (Tx at its floor 0)
DECEL_VD = -4.0  # m/s^2: more than drag, a flare inside the rate window and pitch limit can give
DECEL_CYCLES = 300
SMALL_ANGLE_DEG = 5.0  # largest |beta_c|, |mu_c| of the graceful answer
LARGE_ANGLE_DEG = 30.0  # sideslip or bank an over-priced miss buys


def _decelerate(w_slack: float | None, **more: float) -> list[Stage1Result]:
    extra = ({} if w_slack is None else {"w_slack": w_slack}) | more
    s1 = Stage1Allocator(strategy="strategy1", config=_with_stage1(**({"coupling_angles": WIDE_VANE} | extra)))
    state = FlightState(DECEL_V, 0.0, 0.0, math.radians(5.0), math.radians(2.0), 0.0)
    demand = TranslationalDemand(DECEL_VD, 0.0, 0.0)
    return [s1.solve(demand, state) for _ in range(DECEL_CYCLES)]


def test_unattainable_deceleration_degrades_gracefully() -> None:
    """Elastic Eq. 2: a deceleration the engines cannot push is missed, not bought with sideslip.

    Every cycle is an optimiser answer inside the thrust box (no fallback), reported inexact;
    the wind angles stay small; the force is missed by less than doing nothing (m |Vdot|) and
    is really missed (the demand is not attainable at small angles).  The same demand with the
    miss priced at 1 per N, the yaw balance and the vane's reach off, buys it back with a large
    sideslip and bank held by the vane's side force: the price decides.  With the yaw balance on,
    that side force (with no forward thrust to hold its yawing moment, the yaw reserve off) is not
    on offer at any price.
    """
    rs = _decelerate(None)
    assert all(not r.info.fallback and not r.info.success for r in rs)  # usable, and inexact
    assert all(r.Tx_c >= -1e-12 for r in rs)  # N: never backwards (round-off of the yaw-balance rows)
    worst = max(max(abs(r.beta_c), abs(r.mu_c)) for r in rs)
    assert math.degrees(worst) < SMALL_ANGLE_DEG
    miss = rs[-1].residual
    assert RESIDUAL_TOL < miss < VP.mass.m * abs(DECEL_VD)
    assert miss <= rs[0].residual + RESIDUAL_TOL  # the flare only reduces the miss
    dear = _decelerate(1.0, yaw_balance=0.0, coupling_angles=(WIDE_VANE[0], math.pi / 2))[-1]
    assert math.degrees(max(abs(dear.beta_c), abs(dear.mu_c))) > LARGE_ANGLE_DEG
    held = _decelerate(1.0, yaw_reserve_beta=0.0)[-1]  # no forward thrust kept: no side force at all
    assert math.degrees(max(abs(held.beta_c), abs(held.mu_c))) < SMALL_ANGLE_DEG


# ----------------------------------------------------------------------------- what the mutation run asked for
def test_the_thrust_box_is_what_the_nozzle_range_allows() -> None:
    """Tz (body, down positive) from -2 T_max sin(-delta_min) less the fan's T_max (fan on) to
    2 T_max sin(delta_max); a range whose nozzles cannot point a side gives nothing on that side."""
    from microraptor.allocation.stage1 import thrust_box
    from microraptor.params import default_params

    vp = default_params()
    e, f = vp.engines, vp.fan
    lo, hi = thrust_box(vp, True)
    assert lo[2] == pytest.approx(-2 * e.T_max * math.sin(-e.delta_min) - f.T_max, rel=1e-15)
    assert hi[2] == pytest.approx(2 * e.T_max * math.sin(e.delta_max), rel=1e-15)
    assert thrust_box(vp, False)[0][2] == pytest.approx(-2 * e.T_max * math.sin(-e.delta_min), rel=1e-15)
    down_only = replace(vp, engines=replace(e, delta_min=math.radians(-90.0), delta_max=math.radians(-10.0)))
    assert thrust_box(down_only, False)[1][2] == 0.0
    short = replace(vp, engines=replace(e, delta_min=math.radians(-60.0)))  # nozzles short of straight down
    assert thrust_box(short, False)[0][2] == pytest.approx(-2 * e.T_max * math.sin(math.radians(60.0)), rel=1e-15)


def test_the_box_bounds_hold_the_pitch_limit_the_rate_window_and_the_yaw_reserve() -> None:
    s1 = Stage1Allocator()
    c = s1.config.stage1
    gamma_k, dt = 0.3, 0.02
    lbx, ubx = s1._bounds(True, gamma_k, None, 0.0)
    assert lbx[0] == pytest.approx(max(c.alpha_bounds[0], -c.pitch_limit - gamma_k), rel=1e-15)
    assert ubx[0] == pytest.approx(min(c.alpha_bounds[1], c.pitch_limit - gamma_k), rel=1e-15)
    angles0 = (0.1, -0.05, 0.2)  # inside the static bounds: the window is the rate times dt
    lbx, ubx = s1._bounds(True, 0.0, (angles0, dt), 0.0)
    for i in range(3):
        assert (lbx[i], ubx[i]) == pytest.approx((angles0[i] - c.angle_rate[i] * dt, angles0[i] + c.angle_rate[i] * dt))
    s_lo, s_hi = s1._bounds(True, 0.0, None, 0.0)
    far_below = (s_lo[0] - 1.0, s_lo[1] - 1.0, 0.0)  # no overlap: the nearest static bound
    lbx, ubx = s1._bounds(True, 0.0, (far_below, dt), 0.0)
    assert lbx[0] == ubx[0] == s_lo[0] and lbx[1] == ubx[1] == s_lo[1]
    touching = (s_lo[0] - c.angle_rate[0] * dt, 0.0, 0.0)  # the window ends on the lower bound: that point
    assert touching[0] + c.angle_rate[0] * dt == s_lo[0]
    lbx, ubx = s1._bounds(True, 0.0, (touching, dt), 0.0)
    assert lbx[0] == ubx[0] == s_lo[0]
    far_above = (s_hi[0] + 1.0, s_hi[1] + 1.0, 0.0)
    lbx, ubx = s1._bounds(True, 0.0, (far_above, dt), 0.0)
    assert lbx[0] == ubx[0] == s_hi[0] and lbx[1] == ubx[1] == s_hi[1]
    V = 15.0  # Tx starts at the yaw reserve, inside the thrust box
    lbx, ubx = s1._bounds(True, 0.0, None, V)
    assert s1.yaw_reserve(V) > 0.0 and lbx[3] == pytest.approx(min(s1.yaw_reserve(V), ubx[3]), rel=1e-15)


def test_a_start_point_is_moved_into_the_thrust_cone() -> None:
    """A start outside the coupling rows is moved onto them: Tz above Tx tan(nozzle) less the running
    fan's floor drops to it; with the yaw balance, |Ty| at most d_yt Tx / (k d_xf), and at most
    d_yt (T2 - Tx) / (k d_xf) near the engines' plan T2, with its sign; Tx within T2.  (The vane's reach is
    Ty's box bound, which the start is clipped into before.)"""
    s1 = Stage1Allocator()
    tan_n = s1._coupling()[0]
    g, floor, k = s1.params.geometry, s1.config.stage2.fan_floor, s1.config.stage1.yaw_balance
    T2 = s1.engines_thrust()
    assert T2 == 2.0 * (s1.params.engines.T_max - s1.config.stage1.engine_reserve)

    def moved(Tx: float, Ty: float, Tz: float, fan: bool = True) -> tuple[float, float, float]:
        return tuple(float(v) for v in s1._into_cone(np.array([0.1, 0.2, 0.3, Tx, Ty, Tz]), fan)[3:6])

    assert moved(10.0, 0.0, 10.0 * tan_n + 1.0) == pytest.approx((10.0, 0.0, 10.0 * tan_n - floor), rel=1e-15)
    assert moved(10.0, 0.0, 10.0 * tan_n + 1.0, fan=False) == pytest.approx((10.0, 0.0, 10.0 * tan_n), rel=1e-15)
    Tx, Tz = 0.5, -20.0  # the yaw balance limits |Ty| to d_yt Tx / (k d_xf)
    assert moved(Tx, 4.0, Tz) == pytest.approx((Tx, g.d_yt * Tx / (k * g.d_xf), Tz), rel=1e-12)
    inside = 0.5 * g.d_yt * Tx / (k * g.d_xf)
    assert moved(Tx, inside, Tz)[1] == pytest.approx(inside, rel=1e-15)
    Tx = T2 - 0.5  # near the engines' plan: the differential left is T2 - Tx
    assert moved(Tx, -4.0, Tz) == pytest.approx((Tx, -g.d_yt * 0.5 / (k * g.d_xf), Tz), rel=1e-9)
    assert moved(T2 + 5.0, 0.0, Tz)[0] == T2


def test_a_right_angle_in_the_thrust_cone_leaves_that_bound_out() -> None:
    from microraptor.allocation.config import config_with_flat

    cfg = config_with_flat(default_config(), {"stage1.coupling.nozzle": math.pi / 2,
                                                   "stage1.coupling.vane": math.pi / 2},
                           strategy="strategy1")
    assert Stage1Allocator(config=cfg)._coupling() == [1.0e6, 0.0]  # no nozzle-up limit, no vane limit
    tan_n, cot_v = Stage1Allocator()._coupling()
    assert tan_n == pytest.approx(math.tan(math.radians(12.0)), rel=1e-15)
    assert cot_v == pytest.approx(1.0 / math.tan(math.radians(9.0)), rel=1e-15)


def test_the_lateral_manoeuvre_membership_follows_the_lateral_acceleration() -> None:
    """Eq. 8's expert rules take the lateral acceleration a_k,y; a vertical one leaves that task out."""
    s1 = Stage1Allocator()
    state = FlightState(15.0, 0.0, 0.0, 0.05, 0.0, 0.0)
    level = s1.memberships(TranslationalDemand(0.0, 0.0, 0.0), state)
    turning = s1.memberships(TranslationalDemand(0.0, 0.3, 0.0), state)  # a_k,y = V chi_dot = 4.5 m/s^2
    climbing = s1.memberships(TranslationalDemand(0.0, 0.0, 0.3), state)  # a_k,z only
    assert turning[4] > level[4] and climbing[4] == level[4]


def test_the_yaw_reserve_is_capped_by_the_forward_thrust_box_and_off_at_zero() -> None:
    from microraptor.allocation.config import config_with_flat

    s1 = Stage1Allocator()
    V = 70.0  # a reserve above the box's Tz bound, inside its Tx bound: only Tx's bound caps it
    lbx, ubx = s1._bounds(True, 0.0, None, V)
    assert ubx[5] < s1.yaw_reserve(V) < ubx[3] and lbx[3] == s1.yaw_reserve(V)
    assert s1._bounds(True, 0.0, None, 200.0)[0][3] == ubx[3]  # beyond the box: the box's end
    off = Stage1Allocator(config=config_with_flat(default_config(), {"stage1.yaw_reserve_beta": 0.0},
                                                  strategy="strategy1"))
    assert off.yaw_reserve(20.0) == 0.0 and off._bounds(True, 0.0, None, 20.0)[0][3] == 0.0
    assert s1.yaw_reserve(float("nan")) == 0.0 and s1.yaw_reserve(float("inf")) == 0.0  # no airspeed known


class _Wrapped:
    """A stage-1 back end around the real one: ``answer(real, n_call, x0, p, lbx, ubx, lam_x0, lam_g0)``
    gives each answer (``n_call`` counts from 0); every start and box handed to it is recorded."""

    def __init__(self, real, answer):  # noqa: ANN001
        self.real, self.answer, self.name, self.definition = real, answer, "wrapped", real.definition
        self.starts: list[np.ndarray] = []
        self.boxes: list[tuple[np.ndarray, np.ndarray]] = []

    def solve(self, x0, p, lbx, ubx, lam_x0=None, lam_g0=None):  # noqa: ANN001, ANN201
        self.starts.append(np.array(x0, dtype=float))
        self.boxes.append((np.array(lbx), np.array(ubx)))
        return self.answer(self.real, len(self.starts) - 1, x0, p, lbx, ubx, lam_x0, lam_g0)


def _wrapped_stage1(answer) -> Stage1Allocator:  # noqa: ANN001
    s1 = Stage1Allocator()
    s1._solver = _Wrapped(s1._solver, answer)
    return s1


def _fail(real, k, x0, p, lbx, ubx, lam_x0, lam_g0):  # noqa: ANN001, ANN202
    from microraptor.allocation.backends import NLPSolution

    n, m = len(x0), len(real.definition.lbg)
    return NLPSolution(np.full(n, np.nan), np.zeros(m), np.zeros(n), np.zeros(m), math.inf, False,
                       "Maximum_Iterations_Exceeded", 3, 0.0)


def _failing_stage1() -> Stage1Allocator:
    """Every solve fails (a non-finite answer)."""
    return _wrapped_stage1(_fail)


def test_a_failed_cycle_holds_the_angles_with_the_thrust_that_meets_eq2_there() -> None:
    from microraptor.allocation.stage1 import thrust_for_angles

    s1 = _failing_stage1()
    state, demand = FlightState(15.0, 0.0, 0.0, 0.08, 0.01, 0.02), TranslationalDemand(0.1, 0.0, 0.0)
    r = s1.solve(demand, state)
    assert r.info.fallback and not r.info.success and len(s1._solver.starts) == 2  # warm, then cold
    assert (r.alpha_c, r.beta_c, r.mu_c) == (state.alpha, state.beta, state.mu)
    T = thrust_for_angles(demand, state, state.alpha, state.beta, state.mu, s1.params, s1.aero_factory)
    assert (r.Tx_c, r.Ty_c, r.Tz_c) == pytest.approx(T, rel=1e-12) and r.residual < RESIDUAL_TOL


def test_a_failed_cycle_from_unknown_angles_restarts_and_holds_level_angles() -> None:
    """Measured angles that are not numbers: the cold retry starts from level angles (alpha = beta = mu
    = 0, within the rate window about them) and the fallback holds them."""
    s1 = _failing_stage1()
    nan = float("nan")
    r = s1.solve(TranslationalDemand(0.1, 0.0, 0.0), FlightState(15.0, 0.0, 0.0, nan, nan, nan))
    assert r.info.fallback and (r.alpha_c, r.beta_c, r.mu_c) == (0.0, 0.0, 0.0)
    assert np.all(s1._solver.starts[1][:3] == 0.0)
    lbx, ubx = s1._solver.boxes[1]  # the rate window about the level angles
    step = np.array(s1.config.stage1.angle_rate) * 0.01
    assert lbx[:3] == pytest.approx(-step, rel=1e-12) and ubx[:3] == pytest.approx(step, rel=1e-12)


def test_a_failed_cycle_with_a_demand_that_is_not_a_number_keeps_a_finite_command() -> None:
    """No thrust meets a NaN demand: with no previous command, the thrust starts from zero, put in the box
    (Tx at the yaw reserve) and the cone (no side force, no vertical thrust)."""
    s1 = _failing_stage1()
    V = 15.0
    r = s1.solve(TranslationalDemand(float("nan"), 0.0, 0.0), FlightState(V, 0.0, 0.0, 0.05, 0.0, 0.0))
    assert r.info.fallback and (r.Tx_c, r.Ty_c, r.Tz_c) == (s1.yaw_reserve(V), 0.0, 0.0)
    assert r.residual == math.inf


def test_the_steady_optimum_is_of_the_fan_on_problem_by_default() -> None:
    s1 = Stage1Allocator()
    # a turn at low speed: with the fan the vane's side force shares it, without it the bank alone
    state, demand = FlightState(5.0, 0.0, 0.0, 0.6, 0.0, 0.0), TranslationalDemand(0.0, 0.3, 0.0)
    on, off = s1.steady_optimum(demand, state, fan_active=True), s1.steady_optimum(demand, state, fan_active=False)
    assert np.array_equal(s1.steady_optimum(demand, state).x, on.x) and not np.allclose(on.x[:6], off.x[:6])


def test_the_steady_optimum_is_a_fixed_point_of_the_cycle_in_a_turn() -> None:
    """Started from the steady optimum's own angles, a cycle with the full Eq. 7 weights (the change
    term S1 included) stays there: the bank it needs for the turn as well as alpha and beta."""
    s1 = Stage1Allocator()
    state, demand = FlightState(15.0, 0.0, 0.0, 0.05, 0.0, 0.0), TranslationalDemand(0.0, 0.3, 0.0)
    star = s1.steady_optimum(demand, state)
    assert abs(star.x[2]) > 0.2  # a real bank
    w = s1.weights(s1.memberships(demand, state))
    again = s1.solve_raw(demand, state, w, tuple(star.x[:3]), True, star.x[:6])
    assert again.success and again.x[:6] == pytest.approx(star.x[:6], abs=1e-6)


def test_a_solve_starts_with_the_slacks_at_the_eq2_residual() -> None:
    """The start handed to the solver is feasible: the six allocation variables in the box and the
    cone, and each Eq. 2 row's slack pair (positive part, negative part) equal to its residual there."""
    s1 = _wrapped_stage1(lambda real, k, *args: real.solve(*args))
    state, demand = FlightState(12.0, 0.0, 0.0, 0.3, 0.0, 0.0), TranslationalDemand(0.6, 0.1, -0.05)
    s1.solve(demand, state)
    x0 = s1._solver.starts[0]
    r = np.array(s1.eq2_miss(demand, state, x0[:6]))
    assert np.all(x0[6:] >= 0.0) and np.any(r != 0.0)
    assert x0[6:9] - x0[9:12] == pytest.approx(r, abs=1e-12) and np.all(np.minimum(x0[6:9], x0[9:12]) == 0.0)


def test_without_the_pitch_reference_the_window_follows_alpha() -> None:
    """``stage1.pitch_referenced`` off: when the frame's gamma_k jumps, alpha_c stays within its rate window
    of the last alpha_c (the pitch attitude jumps with the frame)."""
    from microraptor.allocation.config import config_with_flat

    cfg = config_with_flat(default_config(), {"stage1.pitch_referenced": 0.0}, strategy="strategy2")
    s1 = Stage1Allocator(config=cfg)
    dt, demand = 0.01, TranslationalDemand(0.0, 0.0, 0.0)
    g0, g1 = 0.0, math.radians(5.0)  # cruise, far from the pitch limit
    s0 = FlightState(15.0, g0, 0.0, 0.1, 0.0, 0.0)
    for _ in range(500):
        r0 = s1.solve(demand, s0, dt=dt)
    r1 = s1.solve(demand, FlightState(15.0, g1, 0.0, s0.alpha, 0.0, 0.0), dt=dt)
    assert abs(r1.alpha_c - r0.alpha_c) <= s1.config.stage1.angle_rate[0] * dt + RATE_TOL
    assert abs((g1 + r1.alpha_c) - (g0 + r0.alpha_c)) > s1.config.stage1.angle_rate[0] * dt


def test_the_self_correction_checks_each_wind_angle_against_its_own_range() -> None:
    """A converged answer beyond the ranges (alpha 100 deg, mu 70 deg; beta inside) raises the weights of
    alpha and mu, each by its own range (Eq. 10-11)."""
    def steep(real, k, *args):  # noqa: ANN001, ANN202
        sol = real.solve(*args)
        x = np.array(sol.x)
        x[:3] = (math.radians(100.0), math.radians(5.0), math.radians(70.0))
        return replace(sol, x=x)

    s1 = _wrapped_stage1(steep)
    r = s1.solve(TranslationalDemand(0.0, 0.0, 0.0), FlightState(15.0, 0.0, 0.0, 0.05, 0.0, 0.0))
    assert sorted(r.out_of_range) == ["alpha", "mu"]


def test_the_cold_retry_may_end_in_a_stall() -> None:
    """A warm-started solve must converge; the cold retry from the previous angles may stall at a
    feasible point, which is used (no fallback), though not reported a success."""
    from microraptor.allocation._common import STALL_STATUSES

    def warm_fails_cold_stalls(real, k, *args):  # noqa: ANN001, ANN202
        status = "Maximum_Iterations_Exceeded" if k == 0 else STALL_STATUSES[0]
        return replace(real.solve(*args), success=False, status=status)

    s1 = _wrapped_stage1(warm_fails_cold_stalls)
    r = s1.solve(TranslationalDemand(0.1, 0.0, 0.0), FlightState(15.0, 0.0, 0.0, 0.08, 0.0, 0.0))
    assert len(s1._solver.starts) == 2 and not r.info.fallback and not r.info.success  # warm, then cold


def test_self_correction_sees_the_forward_and_vertical_thrust_when_they_have_ranges() -> None:
    """The self-correction checks every variable given a range in the data (none for Tx and Tz in the
    shipped data): with Tx and Tz limited to -1..1 N, cruise at 15 m/s (some 5 N forward, 27 N up in the
    first cycle) puts both out of range."""
    import tomllib
    from importlib import resources

    from microraptor.allocation.config import config_from_dict

    doc = tomllib.loads(resources.files("microraptor").joinpath("data/allocation.toml").read_text("utf-8"))
    doc["stage1"]["ranges"]["Tx"] = {"lo": -1.0, "hi": 1.0, "unit": "N", "group": 2, "index": 0}
    doc["stage1"]["ranges"]["Tz"] = {"lo": -1.0, "hi": 1.0, "unit": "N", "group": 2, "index": 2}
    s1 = Stage1Allocator(config=config_from_dict(doc))
    r = s1.solve(TranslationalDemand(0.0, 0.0, 0.0), FlightState(15.0, 0.0, 0.0, 0.05, 0.0, 0.0))
    assert r.Tx_c > 1.0 and r.Tz_c < -1.0 and abs(r.Ty_c) < 1.0 and sorted(r.out_of_range) == ["Tx", "Tz"]


def test_the_nozzle_coupling_follows_the_nozzles_reach_this_cycle() -> None:
    """A dive at 25 m/s asks for a downward thrust (Tz > 0) the nozzles make by swinging up: with them
    able to reach 2 deg this cycle (their rate window), stage 1 asks at most Tx tan(2 deg) less the running
    fan's floor and meets the rest of Eq. 2 otherwise; the allocator takes the reach from stage 2's window."""
    from microraptor.allocation import EffectorState, MomentDemand, TwoStageAllocator

    state, demand = FlightState(25.0, 0.0, 0.0, 0.05, 0.0, 0.0), TranslationalDemand(0.5, 0.0, -0.3)
    free, held = Stage1Allocator(strategy="strategy1"), Stage1Allocator(strategy="strategy1")
    reach, floor = math.radians(2.0), held.config.stage2.fan_floor
    assert held._coupling(reach)[0] == pytest.approx(math.tan(reach), rel=1e-15)
    assert held._coupling(math.radians(40.0))[0] == pytest.approx(math.tan(held.config.stage1.coupling_angles[0]))
    for _ in range(SETTLE_CYCLES):
        r_free, r_held = free.solve(demand, state), held.solve(demand, state, nozzle_reach=reach)
    assert r_free.Tz_c > r_free.Tx_c * math.tan(reach)  # the dive wants more than the nozzles reach
    assert r_held.Tz_c <= r_held.Tx_c * math.tan(reach) - floor + CONE_TOL
    assert r_held.info.success  # the wing and the attitude make the rest of the dive
    alloc = TwoStageAllocator(strategy="strategy1")
    level = EffectorState(6.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # nozzles at 0 deg
    seen = []
    real = alloc.s1.solve
    alloc.s1.solve = lambda *a, **k: (seen.append(k["nozzle_reach"]), real(*a, **k))[1]
    alloc.stage1(demand, state, False, level, 0.01)
    alloc.stage2(MomentDemand(0.0, 0.0, 0.0))
    alloc.stage1(demand, state, False, level, 0.01)
    e, last = alloc.params.engines, alloc.s2.previous
    assert seen[0] == pytest.approx(e.delta_rate * 0.01, rel=1e-12)  # from the measured nozzles
    assert seen[1] == pytest.approx(min(max(last.delta_L, last.delta_R) + e.delta_rate * 0.01, e.delta_max))
