"""Property-based checks of the allocator (hypothesis; 10,500 cases in total, a few seconds each test).

For every demand (attainable or not), fan on and off, and random previous
commands: every output is finite, inside its position limits and inside its
rate limit from the previous command; when the demand is attainable in this
control period and the solve converges, the achieved forces and moments equal
it, and the solve converges on at least MIN_CONVERGED of the attainable
demands even from these cold, adversarial starts (targets and previous
commands often on their limits, thrusts at zero).
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_allocation_optimality import Stage1Problem

from microraptor.aero import FullEnvelopeAero
from microraptor.allocation import (
    EffectorState,
    FlightState,
    MomentDemand,
    Stage1Allocator,
    Stage2Allocator,
    TranslationalDemand,
)
from microraptor.allocation.config import default_config
from microraptor.allocation.limits import effector_windows, rate_window
from microraptor.params import default_params
from microraptor.propulsion import effector_wrench

VP = default_params()
AERO = FullEnvelopeAero(VP.aero, VP.geometry, VP.environment)
E, F, S = VP.engines, VP.fan, VP.surfaces
FAN_FLOOR = default_config().stage2.fan_floor  # N: least fan thrust of the Eq. 14 model
ATTAIN_TOL = 1e-5  # N and N m: achieved against an attainable demand
MIN_CONVERGED = 0.99  # share of attainable cold-start demands met exactly
BOUND_TOL = 1e-9  # relative slack on the limits (round-off of the clamps)
RESID_TOL = 1e-6  # N: Eq. 2 residual of a converged stage-1 solve
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])  # derandomised by the ci profile

unit = st.floats(0.0, 1.0)
POSITION = ((E.T_min, E.T_max), (E.T_min, E.T_max), (0.0, F.T_max), (E.delta_min, E.delta_max),
            (E.delta_min, E.delta_max), (-F.vane_max, F.vane_max), (-S.channel_max, S.channel_max),
            (-S.channel_max, S.channel_max))
RATE = (math.inf, math.inf, math.inf, E.delta_rate, E.delta_rate, F.vane_rate, 0.5 * S.rate, 0.5 * S.rate)


@st.composite
def previous_commands(draw: st.DrawFn) -> EffectorState:
    return EffectorState(*(lo + draw(unit) * (hi - lo) for lo, hi in POSITION))


def _attainable_case(prev: EffectorState, target: list[float], fan_active: bool, V: float, dt: float
                     ) -> tuple[tuple[float, float, float], MomentDemand]:
    """The wrench of effector commands drawn inside this period's Eq. 19 windows (attainable)."""
    wins = effector_windows(VP, prev.as_tuple(), dt, fan_active, FAN_FLOOR)
    u = [w.lo + f * (w.hi - w.lo) for w, f in zip(wins, target, strict=True)]
    Tx, Ty, Tz, l_T, m_T, n_T = effector_wrench(*u[:6], VP.geometry)
    k_l, k_m, k_n = AERO.surface_gains(V)
    return (Tx, Ty, Tz), MomentDemand(l_T + k_l * u[6], m_T + k_m * u[7], n_T + k_n * u[6])


def _check_limits(cmd: EffectorState, prev: EffectorState, dt: float, fan_active: bool) -> None:
    c, p = cmd.as_tuple(), prev.as_tuple()
    assert all(math.isfinite(v) for v in c)
    for i, (lo, hi) in enumerate(POSITION):
        tol = BOUND_TOL * (1.0 + abs(hi))
        assert lo - tol <= c[i] <= hi + tol, f"command {i} = {c[i]} outside [{lo}, {hi}]"
        if math.isfinite(RATE[i]):
            assert abs(c[i] - p[i]) <= RATE[i] * dt * (1.0 + BOUND_TOL) + 1e-15, f"rate of command {i}"
    if fan_active:
        assert c[2] >= max(F.T_idle, FAN_FLOOR) - BOUND_TOL
    else:
        assert c[2] == 0.0


@settings(max_examples=2500, **SETTINGS)
@given(prev=previous_commands(), target=st.lists(unit, min_size=8, max_size=8),
       fan_active=st.booleans(), V=st.floats(0.0, 35.0), dt=st.floats(0.005, 0.05))
def test_attainable_demand_is_met(prev: EffectorState, target: list[float], fan_active: bool, V: float,
                                  dt: float) -> None:
    forces, moments = _attainable_case(prev, target, fan_active, V, dt)
    s2 = Stage2Allocator()
    s2.previous = prev
    r = s2.solve(forces, moments, V, fan_active, None, dt)
    _check_limits(r.commands, prev, dt, fan_active)
    # attainable by construction (the wrench of commands inside this period's windows): met, whatever
    # the solver says of itself
    assert r.achieved.as_tuple() == pytest.approx(r.demand.as_tuple(), abs=ATTAIN_TOL)


def test_attainable_demands_mostly_converge() -> None:
    rng = random.Random(20260101)

    def frac() -> float:  # a third of the draws on a limit
        x = rng.random()
        return 0.0 if x < 1 / 6 else 1.0 if x < 1 / 3 else rng.random()

    n, met = 600, 0
    for _ in range(n):
        prev = EffectorState(*(lo + frac() * (hi - lo) for lo, hi in POSITION))
        fan_active, V, dt = rng.random() < 0.5, 35.0 * rng.random(), rng.choice([0.01, 0.02, 0.05])
        forces, moments = _attainable_case(prev, [frac() for _ in range(8)], fan_active, V, dt)
        s2 = Stage2Allocator()
        s2.previous = prev
        r = s2.solve(forces, moments, V, fan_active, None, dt)
        met += max(abs(a - b) for a, b in zip(r.achieved.as_tuple(), r.demand.as_tuple(), strict=True)) \
            <= ATTAIN_TOL
    assert met >= MIN_CONVERGED * n


force = st.floats(-80.0, 80.0)
moment = st.floats(-10.0, 10.0)


@settings(max_examples=2500, **SETTINGS)
@given(prev=previous_commands(), forces=st.tuples(force, force, force),
       moments=st.tuples(moment, moment, moment), fan_active=st.booleans(), V=st.floats(0.0, 35.0),
       dt=st.floats(0.005, 0.05), cycles=st.integers(1, 2))
def test_any_demand_stays_in_limits(prev: EffectorState, forces: tuple[float, float, float],
                                    moments: tuple[float, float, float], fan_active: bool, V: float,
                                    dt: float, cycles: int) -> None:
    s2 = Stage2Allocator()
    s2.previous = prev
    for _ in range(cycles):
        r = s2.solve(forces, MomentDemand(*moments), V, fan_active, None, dt)
        _check_limits(r.commands, prev, dt, fan_active)
        assert all(math.isfinite(v) for v in r.achieved.as_tuple())
        prev = r.commands


angle = st.floats(-1.5, 1.5)


@settings(max_examples=2500, **SETTINGS)
@given(V=st.floats(0.0, 35.0), gamma=st.floats(-0.5, 1.4), chi=st.floats(-3.1, 3.1),
       demand=st.tuples(st.floats(-5.0, 5.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
       angles=st.tuples(angle, angle, angle), fan_active=st.booleans(),
       strategy=st.sampled_from(["strategy1", "strategy2"]))
def test_stage1_outputs(V: float, gamma: float, chi: float, demand: tuple[float, float, float],
                        angles: tuple[float, float, float], fan_active: bool, strategy: str) -> None:
    s1 = Stage1Allocator(strategy=strategy)
    r = s1.solve(TranslationalDemand(*demand), FlightState(V, gamma, chi, *angles), fan_active)
    out = (r.alpha_c, r.beta_c, r.mu_c, r.Tx_c, r.Ty_c, r.Tz_c)
    assert all(math.isfinite(v) for v in out)
    if not fan_active:
        assert r.Ty_c == 0.0
    # the miss it reports is Eq. 2's as test_allocation_optimality writes it, and an exact answer has none
    miss = float(np.abs(Stage1Problem(s1, TranslationalDemand(*demand), FlightState(V, gamma, chi, *angles),
                                      angles).eq2(np.array(out))).max())
    assert r.residual == pytest.approx(miss, rel=1e-6, abs=1e-9)
    if r.info.success:
        assert miss <= RESID_TOL


@settings(max_examples=3000, **SETTINGS)
@given(prev=st.floats(-10.0, 10.0), lo=st.floats(-5.0, 0.0), width=st.floats(0.0, 5.0),
       rate=st.floats(0.0, 100.0), dt=st.floats(1e-4, 0.1), x=st.floats(-1e6, 1e6) | st.just(math.nan))
def test_eq19_window(prev: float, lo: float, width: float, rate: float, dt: float, x: float) -> None:
    hi = lo + width
    w = rate_window(prev, lo, hi, rate, dt)
    c = w.clamp(x)
    assert lo <= c <= hi
    if lo <= prev <= hi:
        assert abs(c - prev) <= rate * dt * (1.0 + 1e-12) + 1e-12
