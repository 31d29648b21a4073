"""Eq. 17, 19 and 20 and the fan-model switch, each against values written out from the vehicle data."""

from __future__ import annotations

import math

import pytest

from microraptor.allocation.limits import FanSwitch, Window, effector_windows, moment_range, surface_handoff
from microraptor.params import default_params

VP = default_params()
E, F, S = VP.engines, VP.fan, VP.surfaces
DT = 0.02


def test_each_command_window_is_its_rate_times_the_period_about_the_previous_command() -> None:
    prev = (10.0, 12.0, 8.0, -0.5, -0.6, 0.05, 0.01, -0.02)
    w = effector_windows(VP, prev, DT, True)
    assert (w[0].lo, w[0].hi) == (E.T_min, E.T_max)  # thrusts: no rate limit, the position range
    assert (w[2].lo, w[2].hi) == (F.T_idle, F.T_max)
    for i, rate in ((3, E.delta_rate), (4, E.delta_rate), (5, F.vane_rate)):
        assert (w[i].lo, w[i].hi) == pytest.approx((prev[i] - rate * DT, prev[i] + rate * DT), rel=1e-15)
    # each channel half the surface rate, so a surface (aileron + elevator) stays within its own
    for i in (6, 7):
        assert (w[i].lo, w[i].hi) == pytest.approx((prev[i] - 0.5 * S.rate * DT, prev[i] + 0.5 * S.rate * DT))


def test_fan_off_pins_its_thrust_at_zero_and_drives_the_vane_home() -> None:
    w = effector_windows(VP, (5.0, 5.0, 9.0, 0.0, 0.0, 0.15, 0.0, 0.0), DT, False)
    assert (w[2].lo, w[2].hi) == (0.0, 0.0)
    assert w[5].lo == w[5].hi == pytest.approx(0.15 - F.vane_rate * DT)
    w = effector_windows(VP, (5.0, 5.0, 9.0, 0.0, 0.0, -0.15, 0.0, 0.0), DT, False)  # from the other side
    assert w[5].lo == w[5].hi == pytest.approx(-0.15 + F.vane_rate * DT)


def test_position_limits_win_over_the_rate_window() -> None:
    w = effector_windows(VP, (0.0, 0.0, 0.0, E.delta_max, E.delta_min, 0.0, S.channel_max, -S.channel_max), DT, True)
    assert w[3].hi == E.delta_max and w[4].lo == E.delta_min
    assert w[6].hi == S.channel_max and w[7].lo == -S.channel_max


def test_at_bound_includes_the_tolerance_band_and_nothing_inside_it() -> None:
    w = Window(-1.0, 2.0)
    assert w.at_bound(-1.0 + 0.25, 0.25) and w.at_bound(2.0 - 0.25, 0.25)
    assert not w.at_bound(-1.0 + 0.2501, 0.25) and not w.at_bound(2.0 - 0.2501, 0.25)
    assert w.at_bound(-1.0, 0.25) and w.at_bound(2.0, 0.25) and w.at_bound(3.0, 0.0)
    assert w.clamp(math.nan) == 0.0 and w.clamp(5.0) == 2.0 and w.clamp(-5.0) == -1.0


def test_eq17_ranges_are_the_demand_less_what_the_surfaces_can_make() -> None:
    k_l, k_m = 3.0, -2.0  # a negative gain: the range's ends swap
    r = moment_range(1.0, 0.5, k_l, k_m, Window(-0.1, 0.2), Window(-0.05, 0.1))
    assert r == pytest.approx((1.0 - 0.6, 1.0 + 0.3, 0.5 - 0.1, 0.5 + 0.2))


def test_eq20_hands_the_residual_to_the_surfaces_and_fades_without_airspeed() -> None:
    wide = Window(-1.0, 1.0)
    assert surface_handoff(0.3, -0.2, 3.0, 4.0, wide, wide, 0.0) == pytest.approx((0.1, -0.05))
    da, de = surface_handoff(0.3, -0.2, 3.0, 4.0, wide, wide, 1.0)
    assert (da, de) == pytest.approx((0.3 * 3.0 / 10.0, -0.2 * 4.0 / 17.0))
    assert surface_handoff(0.3, -0.2, 0.0, 0.0, wide, wide, 0.5) == (0.0, 0.0)
    assert surface_handoff(9.0, -9.0, 1.0, 1.0, Window(-0.1, 0.1), Window(-0.2, 0.2), 0.0) == (0.1, -0.2)


def test_fan_switch_turns_on_at_its_threshold_and_off_below_the_other() -> None:
    sw = FanSwitch(on=2.0, off=1.0)
    assert not sw.update(True, 1.99) and sw.update(True, 2.0)  # on at the threshold itself
    assert sw.update(True, 1.0) and not sw.update(True, 0.99)  # held down to off, off below it
    assert sw.update(True, 3.0) and not sw.update(False, 3.0)  # disabled: off whatever the thrust
    assert not sw.update(True, math.nan)
    sw = FanSwitch(on=0.5, off=0.2, active=True)
    assert not sw.update(True, math.nan)  # an unreadable thrust counts as none
    sw = FanSwitch(on=0.0, off=0.0, active=True)
    assert sw.update(True, math.nan)  # none, not less than none: a zero threshold keeps it on


def test_the_allocation_engages_a_fan_at_rest_and_holds_it_while_its_thrust_builds_up() -> None:
    sw = FanSwitch(on=0.4, off=0.2, hold=0.05)
    assert not sw.update(True, 0.0)  # at rest and not needed: the engines alone (Eq. 15)
    assert sw.update(True, 0.0, needed=True, dt=0.02)  # the engines missed: on from zero thrust
    assert sw.update(True, 0.0, dt=0.02) and sw.update(True, 0.1, dt=0.02)  # held 0.05 s, below off
    assert not sw.update(True, 0.1, dt=0.02)  # the hold over, still below off: the fan was not needed
    assert sw.update(True, 0.0, needed=True, dt=0.02)
    assert sw.update(True, 0.3, dt=0.02) and sw.update(True, 0.3, dt=0.02)  # thrust up: the hysteresis holds it
    assert sw.update(True, 0.3, needed=True, dt=0.02) and sw.held == 0.0  # a need while on starts no new hold
    assert not sw.update(False, 0.3, needed=True, dt=0.02) and sw.held == 0.0  # disabled: off, the hold dropped
    assert not FanSwitch(on=0.4, off=0.2).update(True, 0.0, needed=True, dt=0.02)  # no hold: thresholds only


def test_the_fan_model_starts_at_its_floor() -> None:
    floor = 0.1
    w = effector_windows(VP, (5.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), DT, True, floor)
    assert (w[2].lo, w[2].hi) == (max(F.T_idle, floor), F.T_max)
    assert effector_windows(VP, (5.0, 5.0, 9.0, 0.0, 0.0, 0.0, 0.0, 0.0), DT, False, floor)[2] == Window(0.0, 0.0)


def test_a_previous_command_that_is_not_a_number_gives_a_window_about_zero() -> None:
    w = effector_windows(VP, (math.nan,) * 8, DT, True)
    assert (w[3].lo, w[3].hi) == pytest.approx((-E.delta_rate * DT, E.delta_rate * DT))
    assert (w[6].lo, w[6].hi) == pytest.approx((-0.5 * S.rate * DT, 0.5 * S.rate * DT))
