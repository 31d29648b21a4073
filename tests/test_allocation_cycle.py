"""The allocation cycle as compiled graphs against the float allocator: the same laws, the same answers.

The compiled cycle (:mod:`microraptor.allocation.cycle`) is built from the law functions the
float allocator evaluates, with the solves' exits read from the compiled solver's own report,
so the two must agree cycle by cycle: bit for bit as long as every operation rounds alike.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from microraptor.allocation import EffectorState, FlightState, MomentDemand, TranslationalDemand, TwoStageAllocator
from microraptor.allocation.compiled import CompiledAllocator
from microraptor.allocation.config import default_config
from microraptor.closed_loop import ReferenceLoop
from microraptor.errors import InputError
from microraptor.ports.allocator import make_allocator
from orchestration.ssp import load_ssv
from orchestration.variants import variant

ROOT = Path(__file__).resolve().parent.parent


def _loop(name: str, kind: str) -> ReferenceLoop:
    v = variant(name)
    pars = {c: {p.name: p.value for p in load_ssv(ROOT / "ssp" / f)} for c, f in v.parameter_sets.items()}
    loop = ReferenceLoop(pars)
    a = loop.allocator
    assert isinstance(a, CompiledAllocator), "the paper's runs take the compiled cycle"
    if kind == "float":
        loop.allocator = TwoStageAllocator(params=a.params, config=a.config, alpha_balance=a.alpha_balance)
    return loop


@pytest.mark.parametrize("name, stop", [("example1_strategy1", 10.0), ("example1_strategy2_disturbed", 60.0),
                                        ("example2", 40.0)])
def test_the_compiled_cycle_flies_as_the_float_allocator(name: str, stop: float) -> None:
    """Bit for bit, through the disturbed hover's rescues and the whole of Example 2: the laws round
    alike on floats and in the graphs (squares as products, ``hypot`` as one formula)."""
    tol = 0.0
    graph, floats = _loop(name, "graph").run(stop), _loop(name, "float").run(stop)
    diff = {k: float(np.max(np.abs(graph.columns[k] - floats.columns[k]))) for k in graph.columns}
    assert max(diff.values()) <= tol, {k: d for k, d in diff.items() if d > tol}


def test_make_allocator_takes_the_compiled_cycle_where_the_graphs_hold_the_choice() -> None:
    assert isinstance(make_allocator({}), CompiledAllocator)
    # SLSQP and the interpreted solvers are the float allocator's (the graph is meaningful compiled only)
    assert isinstance(make_allocator({"solver_backend": 1}), TwoStageAllocator)
    assert isinstance(make_allocator({"solver_backend": 2}), TwoStageAllocator)


def _cycle_inputs(k: int) -> tuple[TranslationalDemand, MomentDemand, FlightState, EffectorState]:
    s = math.sin(0.3 * k)
    demand = TranslationalDemand(0.3 * s, 0.02 * s, 0.01, (0.3 * s, 0.1 * s, -0.2), 0.0, 0.0)
    return (demand, MomentDemand(0.1 * s, 0.2, -0.05 * s), FlightState(12.0 + s, 0.0, 0.0, 0.05, 0.0, 0.0),
            EffectorState(8.0, 8.0, 6.0, -0.4, -0.4, 0.0, 0.0, 0.0))


def test_reset_gives_a_fresh_allocator_and_the_halves_keep_their_order() -> None:
    alloc = CompiledAllocator(config=default_config(), strategy="strategy1")

    def run() -> list[tuple[object, ...]]:
        out = []
        for k in range(20):
            d, m, st, eff = _cycle_inputs(k)
            r = alloc.step(d, m, st, True, eff, 0.01)
            out.append((r.stage1.alpha_c, r.stage1.Tz_c, r.stage2.commands, r.stage2.achieved,
                        r.stage1.info.iterations))
        return out

    first = run()
    alloc.reset()
    assert run() == first
    with pytest.raises(InputError, match="before stage1"):
        alloc.stage2(MomentDemand(0.0, 0.0, 0.0))
    d, _, st, eff = _cycle_inputs(0)
    with pytest.raises(InputError, match="dt"):
        alloc.stage1(d, st, True, eff, 0.0)


def test_warm_starts_moved_on_by_their_last_change_converge_in_one_iteration() -> None:
    """The predicted warm start (``predicted_start``): along a flight most stage-1 and stage-2 solves
    converge in one SQP iteration (from the last solution alone they take two)."""
    loop = _loop("example1_strategy1", "graph")
    step, iters = loop.allocator.step, []

    def counted(*args: object, **kwargs: object) -> object:
        r = step(*args, **kwargs)
        iters.append((r.stage1.info.iterations, r.stage2.info.iterations))
        return r

    loop.allocator.step = counted  # type: ignore[method-assign]
    loop.run(10.0)
    it = np.array(iters[5:], float)  # past the take-off's first cycles
    assert len(it) > 900
    assert np.all(np.mean(it == 1, axis=0) > 0.8), np.mean(it == 1, axis=0)  # 0.96, 0.89 (without: 0, 0)
