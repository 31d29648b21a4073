"""The CasADi SQP and scipy SLSQP back ends agree on the optimum of feasible problems."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from microraptor.allocation import (
    EffectorState,
    FlightState,
    MomentDemand,
    Stage1Allocator,
    Stage2Allocator,
    TranslationalDemand,
)
from microraptor.allocation._problems import stage2_nlp_fan_on
from microraptor.allocation.backends import BACKENDS, make_backend
from microraptor.allocation.config import default_config
from microraptor.errors import ParameterError
from microraptor.params import default_params
from microraptor.propulsion import effector_wrench

VP = default_params()
ANGLE_TOL = math.radians(0.01)  # rad
LATERAL_FLAT_TOL = math.radians(0.1)  # rad: beta and mu where Eq. 7 is flat in them (see the test)
FORCE_TOL = 1e-3  # N
STAGE2_TOL = (1e-3, math.radians(0.01))  # N, rad


@pytest.mark.parametrize("strategy", ["strategy1", "strategy2"])
@pytest.mark.parametrize("t", [117.0, 153.0, 193.3])
def test_stage1_backends_agree(strategy: str, t: float) -> None:
    V = 15.0 * math.sin(t / 30.0 - 0.5 * math.pi) + 16.0
    demand = TranslationalDemand(0.5 * math.cos(t / 30.0 - 0.5 * math.pi), 0.0, 0.0)
    state = FlightState(V, 0.0, 0.0, 0.0, 0.0, 0.0)
    a = Stage1Allocator(strategy=strategy, backend="casadi").steady_optimum(demand, state)
    b = Stage1Allocator(strategy=strategy, backend="slsqp").steady_optimum(demand, state)
    assert a.f == pytest.approx(b.f, rel=1e-6)
    assert (a.x[0], a.x[3], a.x[5]) == pytest.approx((b.x[0], b.x[3], b.x[5]), abs=FORCE_TOL)
    # the lateral variables: in the strategy-2 hover (1 m/s) a vane force and a sideslip that cancel
    # cost next to nothing (0.05 deg with 0.02 N of Ty changes Eq. 7 by 1e-9), so the two solvers may
    # stop at different points of that flat valley, both symmetric to a tenth of a degree
    lateral = LATERAL_FLAT_TOL if (strategy, t) == ("strategy2", 193.3) else ANGLE_TOL
    assert (a.x[1], a.x[2]) == pytest.approx((b.x[1], b.x[2]), abs=lateral)
    assert a.x[4] == pytest.approx(b.x[4], abs=FORCE_TOL if lateral == ANGLE_TOL else 0.05)


def test_stage1_cycle_backends_agree() -> None:
    state = FlightState(12.0, 0.05, 0.3, 0.1, 0.0, 0.0)
    demand = TranslationalDemand(0.2, 0.05, 0.01)
    a, b = Stage1Allocator(backend="casadi"), Stage1Allocator(backend="slsqp")
    for _ in range(30):  # the bank the turn needs ramps in at its rate window (elastic Eq. 2 meanwhile)
        ra, rb = a.solve(demand, state), b.solve(demand, state)
    assert ra.info.success and rb.info.success
    assert (ra.alpha_c, ra.beta_c, ra.mu_c) == pytest.approx((rb.alpha_c, rb.beta_c, rb.mu_c), abs=ANGLE_TOL)
    assert (ra.Tx_c, ra.Ty_c, ra.Tz_c) == pytest.approx((rb.Tx_c, rb.Ty_c, rb.Tz_c), abs=FORCE_TOL)


def _cases() -> list[tuple[tuple[float, ...], float, bool]]:
    """Feasible stage-2 problems: Table 2 hover/transition rows, cruise, fan off, random."""
    D = math.radians
    out = [((12.31, 12.22, 24.39, D(-81.75), D(-89.31), D(0.2814)), 1.19, True),
           ((8.117, 8.111, 11.13, D(-52.55), D(-53.6), D(0.3158)), 10.33, True),
           ((6.0, 6.2, 0.0, D(-1.0), D(-0.5), 0.0), 27.0, False)]
    rng = random.Random(7)
    for _ in range(6):
        fan = rng.random() < 0.5
        u = (rng.uniform(3, 20), rng.uniform(3, 20), rng.uniform(2, 30) if fan else 0.0,
             rng.uniform(D(-85), D(10)), rng.uniform(D(-85), D(10)),
             rng.uniform(D(-10), D(10)) if fan else 0.0)
        out.append((u, rng.uniform(0.0, 30.0), fan))
    return out


@pytest.mark.parametrize(("u", "V", "fan"), _cases())
def test_stage2_backends_agree(u: tuple[float, ...], V: float, fan: bool) -> None:
    Tx, Ty, Tz, l, m, n = effector_wrench(*u, VP.geometry)
    res = []
    for backend in BACKENDS:
        s2 = Stage2Allocator(backend=backend)
        r = s2.solve((Tx, Ty, Tz), MomentDemand(l, m, n), V, fan, EffectorState(*u, 0.0, 0.0), dt=1.0)
        assert r.info.success, (backend, r.info)
        res.append(r.commands.as_tuple())
    a, b = np.array(res[0]), np.array(res[1])
    assert a[:3] == pytest.approx(b[:3], abs=STAGE2_TOL[0])
    assert a[3:] == pytest.approx(b[3:], abs=STAGE2_TOL[1])


def test_unknown_backend_is_rejected() -> None:
    with pytest.raises(ParameterError):
        make_backend("ipopt-please", stage2_nlp_fan_on(), default_config().casadi_options)
