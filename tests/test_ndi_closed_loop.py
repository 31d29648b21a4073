"""NDI controller with the ideal allocator on the rigid body: Examples 1 and 2, hover, alpha ~ 90 deg."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from microraptor.ideal_allocation import (
    ClosedLoopResult,
    IdealAllocator,
    default_ideal_config,
    ideal_config_replace,
    simulate_ideal,
)
from microraptor.ndi import NDIController
from microraptor.ndi_config import default_config
from microraptor.scenario import EXAMPLE_1, EXAMPLE_2, HOVER_HOLD, Scenario

RMS_LIMIT = 1.0        # m, issue 3
MAX_LIMIT = 3.0        # m, issue 3
DIST_RATIO = 3.0       # disturbed error within 3x the undisturbed one, issue 3
# The acceleration observer's time constant is matched to the actuation it sits on: it must stay
# slower than the achieved acceleration's response to the demand, or it reads the actuation lag as
# a disturbance and fights it.  The ideal allocator achieves the demand at once, so with it the
# observer can run at 0.03 s (Example 2: 1.1 cm RMS undisturbed, 2.2 cm disturbed); the data's
# default, 0.5 s, is matched to the allocator, attitude loops and actuators of the FMU chain (the
# slowest of them: sideslip in fan-off cruise), where 0.03 s makes the disturbed Example 1 worse.
# With the default here, Example 2 under disturbance stays within the limits but at several times
# its 1 cm undisturbed error (test_product_observer_with_ideal_allocator).
IDEAL_DOB_TAU = 0.03   # s
HOVER_SPEED_TOL = 0.1  # m/s around the 1 m/s of the reference at 188.5 s
SEED = 2024


@cache
def run(scenario: int, disturbance: bool, theta_low_deg: float = 0.0, dob: bool = True,
        dob_tau: float = IDEAL_DOB_TAU) -> ClosedLoopResult:
    cfg = ideal_config_replace(default_ideal_config(),
                               {"ideal_allocator.theta_low": math.radians(theta_low_deg)})
    ctrl = NDIController(default_config().replace({"dob.enabled": 1.0 if dob else 0.0, "dob.tau": dob_tau}))
    return simulate_ideal(Scenario(scenario, disturbance_on=disturbance, seed=SEED), controller=ctrl,
                          allocator=IdealAllocator(cfg))


@pytest.mark.parametrize("scenario", [EXAMPLE_1, EXAMPLE_2])
def test_tracks_without_disturbance(scenario):
    r = run(scenario, False)
    assert r.all_finite
    assert r.t[-1] == pytest.approx(Scenario(scenario).duration)
    assert r.rms_error < RMS_LIMIT
    assert r.max_error < MAX_LIMIT


@pytest.mark.parametrize("scenario", [EXAMPLE_1, EXAMPLE_2])
def test_disturbance_bounded_and_within_ratio(scenario):
    clean, dist = run(scenario, False), run(scenario, True)
    assert dist.all_finite
    assert np.any(dist["F_xd"] != 0.0)
    assert dist.rms_error < RMS_LIMIT and dist.max_error < MAX_LIMIT
    assert dist.rms_error <= DIST_RATIO * clean.rms_error
    assert dist.max_error <= DIST_RATIO * clean.max_error
    # bounded: no growth, the last third is no worse than the whole run
    third = len(dist.t) // 3
    assert np.max(dist.position_error[-third:]) <= dist.max_error
    assert np.sqrt(np.mean(dist.position_error[-third:] ** 2)) <= 1.5 * dist.rms_error


@pytest.mark.parametrize("scenario", [EXAMPLE_1, EXAMPLE_2])
def test_product_observer_with_ideal_allocator(scenario):
    """The data's observer (matched to the FMU chain) on the ideal allocator: within the limits, bounded."""
    tau = default_config().dob.tau
    assert tau > IDEAL_DOB_TAU
    clean, dist = run(scenario, False, dob_tau=tau), run(scenario, True, dob_tau=tau)
    for r in (clean, dist):
        assert r.all_finite
        assert r.rms_error < RMS_LIMIT and r.max_error < MAX_LIMIT
    # a slower observer leaves more of the disturbance: the matched one rejects it better
    assert dist.rms_error > run(scenario, True).rms_error


@pytest.mark.parametrize("disturbance", [False, True])
def test_example1_hover_segment_is_finite(disturbance):
    """V about 1 m/s at t = 188.5 s, where the path angles and the 1/V terms are at their worst."""
    r = run(EXAMPLE_1, disturbance)
    k = int(round(188.5 / (r.t[1] - r.t[0])))
    assert r["V"][k] == pytest.approx(1.0, abs=HOVER_SPEED_TOL)
    assert r.all_finite
    assert np.all(np.abs(r["chidot_des"]) < 1e3) and np.all(np.abs(r["gammadot_des"]) < 1e3)


def test_alpha_near_90_deg():
    """Strategy-2-like low-speed attitude (pitch 85 deg): alpha reaches about 90 deg, finite, tracking."""
    r = run(EXAMPLE_1, True, theta_low_deg=85.0)
    assert r.all_finite
    assert np.max(np.abs(r["alpha"])) > math.radians(85.0)
    assert r.rms_error < RMS_LIMIT and r.max_error < MAX_LIMIT


def test_hover_hold_with_disturbance():
    """At V = 0 the path frame falls back to the heading; the hold stays within the tracking limits."""
    r = run(HOVER_HOLD, True)
    assert r.all_finite
    assert r.rms_error < RMS_LIMIT and r.max_error < MAX_LIMIT
    assert np.max(r["V"]) < 1.0


def test_paper_eq1_without_observer_tracks_example2():
    """The observer is an addition: the plain Eq. 1 loop alone meets the limits without disturbance."""
    r = run(EXAMPLE_2, False, dob=False)
    assert r.all_finite
    assert r.rms_error < RMS_LIMIT and r.max_error < MAX_LIMIT


def test_thrust_satisfies_eq2_at_the_start():
    """Trimmed start: the first sample's attitude equals the ideal allocator's command (no transient)."""
    for scenario in (EXAMPLE_1, EXAMPLE_2):
        r = run(scenario, False)
        assert r["alpha"][0] == pytest.approx(r["alpha_c"][0], abs=1e-9)
        assert r["mu"][0] == pytest.approx(r["mu_c"][0], abs=1e-9)
        assert r.position_error[0] == pytest.approx(0.0, abs=1e-12)
