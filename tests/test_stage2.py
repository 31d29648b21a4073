"""Stage 2 (Eq. 18 s.t. Eq. 14/15 and Eq. 17) and the constraint strategy (Eq. 19-20)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from microraptor.allocation import EffectorState, MomentDemand, Stage2Allocator
from microraptor.allocation._common import STALL_STATUSES
from microraptor.allocation.backends import NLPSolution
from microraptor.allocation.config import default_config
from microraptor.allocation.limits import FanSwitch
from microraptor.allocation.stage2 import SLACK_TOL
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
    # a fan held at {0} and its vane driven home are not saturations (no weight is raised for them)
    assert not r.saturated[2] and not r.saturated[5]
    assert s2.solver_off.definition.name == "stage2_fan_off" and s2.solver_on.definition.name == "stage2_fan_on"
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
    d = r.demand  # what is not a number is no demand
    assert (d.Tx, d.Ty, d.Tz, d.l, d.m, d.n) == (0.0, 1.0, -20.0, 0.0, 0.0, 0.0)


def test_the_moment_ranges_come_from_each_surface_channel_window() -> None:
    """Eq. 17: l_T's range from the aileron channel's window, m_T's from the elevator's, each about its
    own previous position."""
    from microraptor.allocation.limits import effector_windows, moment_range

    s2 = Stage2Allocator()
    prev = EffectorState(*_U, 0.1, -0.2)
    r = s2.solve(_W[:3], MomentDemand(*_W[3:]), 20.0, True, prev, 0.01)
    w = effector_windows(VP, prev.as_tuple(), 0.01, True)
    assert w[6].lo > w[7].hi  # two windows apart, so a mix-up shows
    k_l, k_m, _ = s2._aero.surface_gains(20.0)
    assert r.moment_range == pytest.approx(moment_range(_W[3], _W[4], k_l, k_m, w[6], w[7]), rel=1e-15)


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
    # the mean of the two engines' thrusts, of a whole previous command
    assert s2.pairing((2.0 * T0, 0.0, 5.0, 0.1, 0.2, 0.0, 0.0, 0.3)) == pytest.approx(k0 / 2)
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


class _Scripted:
    """A stage-2 back end that answers from a script and records every start it is given.

    Each script entry maps (x0, lam_x0) to an answer: ``"real"`` forwards to the real solver,
    ``"fail"`` gives a non-finite failure, a number gives a converged answer with that much
    elastic slack (an inexact answer) and cost, ``"stall_off_box"`` a stall a little past the
    upper bound of the first variable, ``"stall_in_box"`` the real answer reported as a stall,
    ``"uncounted"`` an exact answer without an iteration count.  Past the script's end every call
    forwards to the real solver.
    """

    def __init__(self, real, script):
        self.real, self.script, self.name, self.definition = real, list(script), "scripted", real.definition
        self.starts: list[tuple[np.ndarray, object]] = []
        self.boxes: list[tuple[np.ndarray, np.ndarray]] = []

    def solve(self, x0, p, lbx, ubx, lam_x0=None, lam_g0=None):
        self.starts.append((np.array(x0, dtype=float), lam_x0))
        self.boxes.append((np.array(lbx, dtype=float), np.array(ubx, dtype=float)))
        what = self.script.pop(0) if self.script else "real"
        if what == "real":
            return self.real.solve(x0, p, lbx, ubx, lam_x0, lam_g0)
        n = len(x0)
        if what == "fail":
            x, ok, status = np.full(n, np.nan), False, "Maximum_Iterations_Exceeded"
        elif what == "uncounted":  # an exact answer from a back end that does not count iterations
            x, ok, status = np.clip(np.array(x0, dtype=float), lbx, ubx), True, "Solve_Succeeded"
            x[len(x0) - 1] = 0.0
            return NLPSolution(x, np.zeros(len(self.definition.lbg)), np.zeros(n), np.zeros(len(self.definition.lbg)),
                               0.0, ok, status, -1, 0.25)
        elif what == "stall_in_box":
            x, ok, status = self.real.solve(x0, p, lbx, ubx).x, False, STALL_STATUSES[0]
        elif what == "stall_off_box":
            x, ok, status = np.clip(np.array(x0, dtype=float), lbx, ubx), False, STALL_STATUSES[0]
            x[0] = ubx[0] + 1e-3
        else:
            x, ok, status = np.clip(np.array(x0, dtype=float), lbx, ubx), True, "Solve_Succeeded"
            x[n - 1] = float(what)  # the last elastic slack
        m = len(self.definition.lbg)  # g = 0 meets every row of the elastic problem's bounds
        cost = 1e6 * float(what) if ok else math.inf  # slack priced far above any Eq. 18 cost
        return NLPSolution(x, np.zeros(m), np.zeros(n), np.zeros(m), cost, ok,
                           status, 7, 0.25)


def _scripted_stage2(script, rescue_script=None):
    cfg = default_config()
    s2 = Stage2Allocator(config=replace(cfg, stage2=replace(cfg.stage2, rescue_backend="slsqp")))
    s2._solver_on = _Scripted(s2._solver_on, script)
    s2._solver_on_rescue = _Scripted(s2._solver_on_rescue, rescue_script or [])
    return s2


_U, _W = _table_case(193.3)
# Table 2's hover row as the previous command, a demand a little off its wrench (so that the
# component guess and the previous command differ), met within one long period
HOVER_DEMAND = ((_W[0] + 0.5, _W[1], _W[2] - 0.5), MomentDemand(*_W[3:]), _speed(193.3))
HOVER_PREV = EffectorState(*_U, 0.0, 0.0)


def test_a_cold_exact_answer_takes_one_solve_from_the_component_guess() -> None:
    s2 = _scripted_stage2([])
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert r.info.success and len(s2._solver_on.starts) == 1 and not s2._solver_on_rescue.starts
    x0 = s2._solver_on.starts[0][0]
    forces, moments, V = HOVER_DEMAND
    wrench = effector_wrench(*x0[:6], VP.geometry)
    assert wrench[:3] == pytest.approx(forces, abs=1e-9)  # the start is Eq. 14 solved for the demand
    # the next cycle starts warm, with the multipliers of the last answer
    s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert len(s2._solver_on.starts) == 2 and s2._solver_on.starts[1][1] is not None


def test_restarts_go_guess_previous_middle_then_rescue_and_add_their_cost() -> None:
    prev = HOVER_PREV
    s2 = _scripted_stage2(["fail"] * 3, ["fail"])
    r = s2.solve(*HOVER_DEMAND, True, prev, 1.0)
    starts = [x for x, _ in s2._solver_on.starts]
    assert len(starts) == 3 and len(s2._solver_on_rescue.starts) == 1
    n = len(starts[0])
    wrench = effector_wrench(*starts[0][:6], VP.geometry)
    assert wrench[:3] == pytest.approx(HOVER_DEMAND[0], abs=1e-6)  # first: the component guess
    assert starts[1][:6] == pytest.approx(prev.as_tuple()[:6], abs=1e-12)  # then the previous command
    assert np.all(starts[1][6:] == 0.0) and len(starts[1]) == n
    lbx, ubx = s2._solver_on.boxes[2]
    assert starts[2] == pytest.approx(0.5 * (lbx + np.where(np.isfinite(ubx), ubx, lbx)))  # mid-window, no slack
    assert s2._solver_on_rescue.starts[0][0] == pytest.approx(starts[0])  # rescue from the guess
    assert r.info.fallback and not r.info.success
    assert r.info.iterations == 4 * 7 and r.info.solve_time == pytest.approx(4 * 0.25)


def test_an_inexact_answer_tries_the_other_starts_and_keeps_the_cheapest() -> None:
    # cold: every start is tried (guess, previous, middle), the cheapest inexact answer kept; the
    # rescue is tried too, and loses on cost
    s2 = _scripted_stage2([3.0, 1.0, 2.0], [5.0])
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert len(s2._solver_on.starts) == 3 and len(s2._solver_on_rescue.starts) == 1
    kept = s2._solver_on.starts[1][0]  # the answer of cost 1 sits where that start was
    assert r.commands.as_tuple()[:6] == pytest.approx(kept[:6], abs=1e-9)
    assert r.info.iterations == 4 * 7
    # warm: the warm start and the component guess only, no rescue
    s2._solver_on.script = [2.0, 1.5, 0.5]
    s2._solver_on.starts.clear()
    s2._solver_on_rescue.starts.clear()
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    (warm, lam), (guess, _) = s2._solver_on.starts
    assert lam is not None and not s2._solver_on_rescue.starts
    assert r.commands.as_tuple()[:6] == pytest.approx(guess[:6], abs=1e-9) and r.info.iterations == 2 * 7
    # a tie keeps the earlier start
    s2 = _scripted_stage2([1.0, 1.0, 2.0], [5.0])
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert r.commands.as_tuple()[:6] == pytest.approx(s2._solver_on.starts[0][0][:6], abs=1e-9)


def test_an_exact_answer_ends_the_search_and_beats_an_inexact_one() -> None:
    s2 = _scripted_stage2([2.0, "real"])
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert len(s2._solver_on.starts) == 2 and not s2._solver_on_rescue.starts
    assert r.info.success
    # slack up to SLACK_TOL counts as none
    s2 = _scripted_stage2([SLACK_TOL])
    s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert len(s2._solver_on.starts) == 1 and not s2._solver_on_rescue.starts


def test_a_stall_just_off_the_box_is_solved_again_from_inside_it() -> None:
    s2 = _scripted_stage2(["stall_off_box"])
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    (first, _), (second, lam) = s2._solver_on.starts
    lbx, ubx = s2._solver_on.boxes[0]
    assert second[0] == ubx[0] and second[1:] == pytest.approx(first[1:], abs=0.0)  # put back in the box
    # the real solve's iterations and time are added to the stall's
    assert lam is None and r.info.success and r.info.iterations > 7 and r.info.solve_time > 0.25
    assert np.all(second >= lbx)


def test_a_command_within_a_relative_tolerance_of_its_bound_is_saturated() -> None:
    """A solver's answer on a bound lies within about 1e-9 of it, relative to the command's size."""
    from microraptor.allocation.limits import Window
    from microraptor.allocation.stage2 import SAT_TOL, _saturated

    w = Window(0.0, 20.0)
    assert _saturated(20.0 - 10.0 * SAT_TOL, w) and not _saturated(20.0 - 30.0 * SAT_TOL, w)
    assert _saturated(0.0, w) and not _saturated(0.0, Window(0.0, 0.0))  # a point window: held, not saturated


def test_a_back_end_that_does_not_count_iterations_adds_none() -> None:
    s2 = _scripted_stage2(["uncounted"])
    assert s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0).info.iterations == 0
    s2 = _scripted_stage2(["stall_off_box", "uncounted"])
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert len(s2._solver_on.starts) == 2 and r.info.iterations == 7  # the stall's 7, the re-solve's none
    s2 = _scripted_stage2(["fail"] * 3, ["uncounted"])
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert r.info.success and r.info.iterations == 3 * 7  # the rescue's none


def test_a_stall_inside_the_box_is_used_as_it_is() -> None:
    s2 = _scripted_stage2(["stall_in_box"])
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert len(s2._solver_on.starts) == 1 and not r.info.fallback and r.info.status == STALL_STATUSES[0]
    assert not r.info.success  # a usable command, not a converged answer


def test_the_rescue_answers_when_every_start_fails_or_beats_their_cost() -> None:
    s2 = _scripted_stage2(["fail"] * 3, ["real"])
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert r.info.success and not r.info.fallback
    assert r.achieved.as_tuple() == pytest.approx(r.demand.as_tuple(), abs=WRENCH_TOL)
    s2 = _scripted_stage2([3.0, 1.0, 2.0], ["real"])
    r = s2.solve(*HOVER_DEMAND, True, HOVER_PREV, 1.0)
    assert r.info.success and r.achieved.as_tuple() == pytest.approx(r.demand.as_tuple(), abs=WRENCH_TOL)


def test_a_fallback_is_never_a_success_even_where_the_previous_command_meets_the_demand() -> None:
    s2 = _scripted_stage2(["fail"] * 3, ["fail"])
    r = s2.solve(_W[:3], MomentDemand(*_W[3:]), _speed(193.3), True, HOVER_PREV, 1.0)
    assert r.info.fallback and not r.info.success
    assert r.commands.as_tuple()[:6] == pytest.approx(_U, abs=1e-12)
    assert r.achieved.as_tuple()[:3] == pytest.approx(_W[:3], abs=1e-9)


def test_defaults_are_a_10_ms_period_and_cruise_memberships() -> None:
    """Without memberships the weights are the cruise task's; shown with a strategy whose stage-2
    judgements differ by task (the shipped ones price the effectors alike in every task)."""
    from microraptor.allocation.config import config_with_flat

    cfg = config_with_flat(default_config(), {"strategy.hover.stage2_group.a12": 4.0}, strategy="strategy1")
    a, b, c = (Stage2Allocator(config=cfg) for _ in range(3))
    ra = a.solve(*HOVER_DEMAND, True, HOVER_PREV)
    rb = b.solve(*HOVER_DEMAND, True, HOVER_PREV, 0.01, (0.0, 0.0, 0.0, 1.0, 0.0))
    rc = c.solve(*HOVER_DEMAND, True, HOVER_PREV, 0.01, (0.0, 1.0, 0.0, 0.0, 0.0))
    assert ra.commands == rb.commands and ra.weights == rb.weights and rc.weights != rb.weights


@pytest.mark.parametrize("fan_active", [True, False])
def test_moment_channels_flag_what_the_surfaces_cannot_give(fan_active: bool) -> None:
    """``saturated[6:8]``: a rolling or pitching moment left over after the thrust vector and the surfaces."""
    s2 = Stage2Allocator()
    prev = EffectorState(8.0, 8.0, 5.0 if fan_active else 0.0, D(-10), D(-10), 0.0, 0.0, 0.0)
    forces = (12.0, 0.0, -10.0 if fan_active else -2.0)  # fan off: m_T = d_xt Tz, for the elevator
    r = s2.solve(forces, MomentDemand(0.0, 0.0, 0.0), 20.0, fan_active, prev, dt=1.0)
    assert r.saturated[6:] == (False, False)
    assert r.achieved.as_tuple() == pytest.approx(r.demand.as_tuple(), abs=WRENCH_TOL)
    r = s2.solve(forces, MomentDemand(50.0, -50.0, 0.0), 20.0, fan_active, prev, dt=1.0)
    assert r.saturated[6:] == (True, True)
    assert r.achieved.l < 50.0 and r.achieved.m > -50.0


def test_a_fan_at_rest_restarts_when_the_engines_alone_miss_the_demand() -> None:
    """The fan idles at zero thrust (fan.T_idle = 0), so its thrust never reaches the switch's
    threshold by itself: the allocation engages Eq. 14 when Eq. 15 missed the last demand."""
    from microraptor.allocation import FlightState, TranslationalDemand, TwoStageAllocator

    alloc = TwoStageAllocator(strategy="strategy1")
    cfg = alloc.config.stage2
    assert VP.fan.T_idle == 0.0 and cfg.fan_engage_hold > 0.0
    state = FlightState(V=2.0, gamma=0.0, chi=0.0, alpha=0.0, beta=0.0, mu=0.0)
    at_rest = EffectorState(6.0, 6.0, 0.0, -1.2, -1.2, 0.0, 0.0, 0.0)
    demand = TranslationalDemand(0.0, 0.0, 0.0)
    # a nose-up moment at 2 m/s: the elevator has no authority and Eq. 15 fixes m_T = d_xt Tz
    nose_up = MomentDemand(0.0, 3.0, 0.0)
    r1 = alloc.stage1(demand, state, True, at_rest, 0.01)
    assert not r1.fan_active
    r2 = alloc.stage2(nose_up)
    assert r2.commands.T_F == 0.0 and r2.miss() > 0.5  # the engines alone cannot
    r1 = alloc.stage1(demand, state, True, at_rest, 0.01)  # the fan still at rest
    assert r1.fan_active
    r2 = alloc.stage2(nose_up)
    assert r2.commands.T_F > cfg.fan_floor and r2.achieved.m == pytest.approx(3.0, abs=1e-6)
    # in cruise, where the wing and the elevator carry it, a fan left at rest goes back to Eq. 15 once
    # the hold is over (its measured thrust below the off threshold)
    cruise, quiet = replace(state, V=25.0), MomentDemand(0.0, 0.0, 0.0)
    held = 2  # cycles of the hold so far (the engagement and the one above)
    while alloc.stage1(demand, cruise, True, at_rest, 0.01).fan_active:
        held += 1
        alloc.stage2(quiet)
    assert held == pytest.approx(cfg.fan_engage_hold / 0.01, abs=1)
    r2 = alloc.stage2(quiet)
    assert not r2.fan_active and r2.miss() <= 1e-7
