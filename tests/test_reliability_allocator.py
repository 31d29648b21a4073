"""Stage-2 allocator under stress: hostile demand sequences and a solver forced to fail.

Over sequences of control periods (each period's previous command is the one
before), every command must stay finite, inside its position limits and inside
its rate window from the previous command, with the lift fan at zero while it
is off, and every unmet demand must be flagged (saturation, a failed solve or a
fallback).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from microraptor.allocation import EffectorState, MomentDemand, Stage2Allocator
from microraptor.params import default_params

VP = default_params()
E, F, S = VP.engines, VP.fan, VP.surfaces
DT = 0.01
V = 15.0
STEPS = 60
BOUND_TOL = 1e-9
"""Relative slack on the limits (round-off of the clamps)."""
MET_TOL = 1e-5
"""N and N m: a demand counts as met when every achieved component is within this."""

POSITION = ((E.T_min, E.T_max), (E.T_min, E.T_max), (0.0, F.T_max), (E.delta_min, E.delta_max),
            (E.delta_min, E.delta_max), (-F.vane_max, F.vane_max), (-S.channel_max, S.channel_max),
            (-S.channel_max, S.channel_max))
RATE = (math.inf, math.inf, math.inf, E.delta_rate, E.delta_rate, F.vane_rate, 0.5 * S.rate, 0.5 * S.rate)
HOVER = ((0.0, 0.0, -VP.mass.m * VP.environment.g), (0.0, 0.0, 0.0))


def check(r, prev: EffectorState, fan: bool) -> None:  # noqa: ANN001 - core record
    c, p = r.commands.as_tuple(), prev.as_tuple()
    assert all(math.isfinite(v) for v in c) and all(math.isfinite(v) for v in r.achieved.as_tuple())
    for i, (lo, hi) in enumerate(POSITION):
        tol = BOUND_TOL * (1.0 + abs(hi))
        assert lo - tol <= c[i] <= hi + tol, f"command {i} = {c[i]} outside [{lo}, {hi}]"
        if math.isfinite(RATE[i]):
            assert abs(c[i] - p[i]) <= RATE[i] * DT * (1.0 + BOUND_TOL) + 1e-15, f"rate of command {i}"
    if not fan:
        assert c[2] == 0.0
    met = max(abs(a - b) for a, b in zip(r.achieved.as_tuple(), r.demand.as_tuple(), strict=True)) <= MET_TOL
    assert met or r.any_saturated or not r.info.success or r.info.fallback, "an unmet demand is not flagged"


def run(sequence, allocator: Stage2Allocator | None = None) -> list:  # noqa: ANN001
    s2 = allocator or Stage2Allocator()
    mid = EffectorState(*(0.5 * (lo + hi) for lo, hi in POSITION))
    prev = s2.previous if s2.previous is not None else mid
    s2.previous = prev
    out = []
    for forces, moments, fan in sequence:
        r = s2.solve(forces, MomentDemand(*moments), V, fan, None, DT)
        check(r, prev, fan)
        prev = r.commands
        out.append(r)
    return out


def test_unattainable_demands_saturate_and_are_flagged() -> None:
    huge = ((500.0, -300.0, -900.0), (80.0, -80.0, 60.0))
    results = run([(*huge, True)] * STEPS)
    assert all(r.any_saturated or not r.info.success for r in results)


def test_demands_flipping_sign_every_step() -> None:
    f, m = (20.0, 10.0, -60.0), (3.0, -2.0, 1.5)
    seq = [((s * f[0], s * f[1], f[2]), tuple(s * x for x in m), True)
           for s in (1.0 if k % 2 == 0 else -1.0 for k in range(STEPS))]
    results = run(seq)
    # the rate limits bind: the nozzles cannot follow a sign flip each 10 ms
    deltas = np.array([r.commands.as_tuple()[3] for r in results])
    assert np.max(np.abs(np.diff(deltas))) <= E.delta_rate * DT * (1 + BOUND_TOL)


def test_fan_toggled_every_step() -> None:
    seq = [(*HOVER, k % 2 == 0) for k in range(STEPS)]
    results = run(seq)
    off = [r for r, (_, _, fan) in zip(results, seq, strict=True) if not fan]
    assert len(off) == STEPS // 2 and all(r.commands.as_tuple()[2] == 0.0 for r in off)


class _Failing:
    """A solver back end that always fails and returns NaN, standing in for a broken solve."""

    name = "failing"

    def __init__(self, inner) -> None:  # noqa: ANN001
        self.definition = inner.definition
        self.calls = 0

    def solve(self, x0, p, lbx, ubx, lam_x0=None, lam_g0=None):  # noqa: ANN001, ANN201
        from microraptor.allocation.backends import NLPSolution

        self.calls += 1
        nan = np.full_like(np.asarray(x0, dtype=float), np.nan)
        return NLPSolution(nan, np.full(1, np.nan), nan, np.full(1, np.nan), math.nan, False,
                           "forced failure", 0, 0.0)


@pytest.mark.parametrize("fan", [True, False])
def test_solver_forced_to_fail_falls_back_to_feasible_flagged_commands(fan: bool) -> None:
    s2 = Stage2Allocator()
    for attr in ("_solver_on", "_solver_off", "_solver_on_rescue", "_solver_off_rescue"):
        if getattr(s2, attr, None) is not None:
            setattr(s2, attr, _Failing(getattr(s2, attr)))
    results = run([(*HOVER, fan)] * 10, s2)
    assert all(r.info.fallback and not r.info.success for r in results)
    assert any(getattr(s2, a).calls for a in ("_solver_on", "_solver_off"))
