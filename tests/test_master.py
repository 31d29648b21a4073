"""Master algorithm on mock slaves: integer time, step multiples, Gauss-Seidel vs Jacobi, initialisation."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from orchestration.algorithm import FixedStepAlgorithm
from orchestration.errors import SimulationError, SspError
from orchestration.execution import Execution
from orchestration.model_description import VariableInfo
from orchestration.results import TimeSeriesObserver
from orchestration.slave import EarlyEnd, EndRequested

NS = 1_000_000_000


class Mock:
    """A slave with Real input ``u`` (vr 0), output ``y`` (vr 1) and Integer output ``n`` (steps taken).

    ``step_fn(u, y, t, h) -> y`` runs in ``do_step``; ``feedthrough`` makes
    ``y`` a direct function of ``u`` whenever it is read (``y = 2 u + 1``).
    """

    def __init__(self, name: str, step_fn: Any = None, feedthrough: bool = False) -> None:
        self.name = name
        self.variables = {
            "u": VariableInfo("u", 0, "Real", "input", "continuous", None, 0.0),
            "y": VariableInfo("y", 1, "Real", "output", "continuous", "calculated"),
            "n": VariableInfo("n", 0, "Integer", "output", "discrete", "calculated"),
            "k": VariableInfo("k", 2, "Real", "parameter", "fixed", "exact", 1.0),
        }
        self.vals = {("Real", 0): 0.0, ("Real", 1): 0.0, ("Integer", 0): 0, ("Real", 2): 1.0}
        self.step_fn = step_fn or (lambda u, y, t, h: u + 1.0)
        self.direct = feedthrough
        self.feedthrough = {"y": ("u",) if feedthrough else (), "n": ()}
        self.variable_steps = True
        self.steps: list[tuple[float, float]] = []
        self.calls: list[str] = []

    def instantiate(self) -> None: ...

    def setup(self, start_time: float, stop_time: float | None) -> None:
        self.calls.append("setup")

    def enter_initialization(self) -> None:
        self.calls.append("enter")

    def exit_initialization(self) -> None:
        self.calls.append("exit")

    def get(self, typ: str, vrs: tuple[int, ...]) -> list[Any]:
        if self.direct:
            self.vals[("Real", 1)] = 2.0 * self.vals[("Real", 0)] + 1.0
        return [self.vals[(typ, v)] for v in vrs]

    def set(self, typ: str, vrs: tuple[int, ...], values: Sequence[Any]) -> None:
        self.calls.append(f"set{typ}")
        for v, x in zip(vrs, values, strict=True):
            self.vals[(typ, v)] = x

    def do_step(self, t: float, h: float) -> None:
        self.steps.append((t, h))
        self.vals[("Real", 1)] = self.step_fn(self.vals[("Real", 0)], self.vals[("Real", 1)], t, h)
        self.vals[("Integer", 0)] += 1

    def terminate(self) -> None:
        self.calls.append("terminate")

    def free(self) -> None:
        self.calls.append("free")


class Trivial:
    """The cheapest slave: no variables, remembers only its last communication point."""

    name = "trivial"
    variables: dict[str, VariableInfo] = {}
    feedthrough: dict[str, tuple[str, ...] | None] = {}
    variable_steps = True

    def __init__(self) -> None:
        self.last = (None, None)
        self.count = 0

    def instantiate(self) -> None: ...
    def setup(self, t0: float, t1: float | None) -> None: ...
    def enter_initialization(self) -> None: ...
    def exit_initialization(self) -> None: ...
    def get(self, typ: str, vrs: tuple[int, ...]) -> list[Any]: return []
    def set(self, typ: str, vrs: tuple[int, ...], values: Sequence[Any]) -> None: ...
    def terminate(self) -> None: ...
    def free(self) -> None: ...

    def do_step(self, t: float, h: float) -> None:
        self.last = (t, h)
        self.count += 1


def chain(schedule: str, h_ns: int = NS // 100, order: Sequence[str] | None = None,
          feedthrough: bool = False) -> tuple[Execution, list[Mock], TimeSeriesObserver]:
    ex = Execution(FixedStepAlgorithm(h_ns, schedule, order))
    mocks = [Mock(n, feedthrough=feedthrough) for n in "ABC"]
    for m in mocks:
        ex.add_slave(m)
    ex.connect("A", "y", "B", "u")
    ex.connect("B", "y", "C", "u")
    rec = TimeSeriesObserver({"A": ["y"], "B": ["y"], "C": ["y"]})
    ex.observers.append(rec)
    return ex, mocks, rec


# ----------------------------------------------------------------------------- time
def test_exact_step_spacing_in_integer_time() -> None:
    h_ns = 3_000_000  # 0.003 s is not a binary fraction: float accumulation would drift
    ex = Execution(FixedStepAlgorithm(h_ns), start_ns=7 * NS)
    m = Mock("A")
    ex.add_slave(m)
    ex.initialize()
    ex.simulate_until(7 * NS + 1000 * h_ns)
    assert ex.time_ns == 7 * NS + 1000 * h_ns
    nominal_misses = 0
    for k, (t, h) in enumerate(m.steps):
        t_next = (7 * NS + (k + 1) * h_ns) / NS
        assert t == (7 * NS + k * h_ns) / NS
        assert t + h == t_next  # each step lands on the next grid point exactly
        assert abs(h - h_ns / NS) <= math.ulp(t_next)  # and is the nominal step to a rounding unit
        nominal_misses += t + h_ns / NS != t_next
    assert nominal_misses > 50  # the nominal step would have missed the grid at these points (87 of 1000)


def test_no_drift_after_a_million_steps() -> None:
    h_ns = 1_000_000  # 1 ms
    steps = 1_000_000
    ex = Execution(FixedStepAlgorithm(h_ns))
    s = Trivial()
    ex.add_slave(s)
    ex.initialize()
    ex.simulate_until(steps * h_ns)
    assert s.count == steps
    assert ex.time_ns == steps * h_ns
    assert ex.time == 1000.0
    t, h = s.last
    assert t == (steps - 1) * h_ns / NS and t + h == 1000.0  # the last step ends on the stop time
    drifting = 0.0
    for _ in range(steps):
        drifting += 0.001
    assert drifting != 1000.0  # what a float clock would have done


def test_stop_time_must_be_whole_steps() -> None:
    ex = Execution(FixedStepAlgorithm(NS // 100))
    ex.add_slave(Mock("A"))
    ex.initialize()
    with pytest.raises(SimulationError, match="whole number of base steps"):
        ex.simulate_until(NS // 100 * 3 + 1)


# ----------------------------------------------------------------------------- multi-rate
@pytest.mark.parametrize("schedule", ["gauss-seidel", "jacobi"])
def test_step_multiples_are_honoured(schedule: str) -> None:
    h_ns = NS // 100
    ex = Execution(FixedStepAlgorithm(h_ns, schedule))
    fast, slow, slower = Mock("fast"), Mock("slow"), Mock("slower")
    ex.add_slave(fast, 1)
    ex.add_slave(slow, 2)
    ex.add_slave(slower, 5)
    ex.initialize()
    ex.simulate_until(20 * h_ns)
    for m, d in ((fast, 1), (slow, 2), (slower, 5)):
        assert len(m.steps) == 20 // d
        assert [t for t, _ in m.steps] == [k * d * h_ns / NS for k in range(20 // d)]
        assert [t + h for t, h in m.steps] == [(k + 1) * d * h_ns / NS for k in range(20 // d)]


def test_jacobi_publishes_a_slow_output_when_its_step_ends() -> None:
    h_ns = NS // 10
    ex = Execution(FixedStepAlgorithm(h_ns, "jacobi"))
    slow = Mock("slow", step_fn=lambda u, y, t, h: y + 1.0)
    fast = Mock("fast", step_fn=lambda u, y, t, h: u)
    ex.add_slave(slow, 2)
    ex.add_slave(fast, 1)
    ex.connect("slow", "y", "fast", "u")
    rec = TimeSeriesObserver({"fast": ["y"], "slow": ["y"]})
    ex.observers.append(rec)
    ex.initialize()
    ex.simulate_until(6 * h_ns)
    r = rec.result()
    # slow steps over [0, 0.2], [0.2, 0.4], ...; its new value is visible from 0.2, 0.4, ...
    assert list(r["slow.y"]) == [0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 3.0]
    assert list(r["fast.y"]) == [0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 2.0]


# ----------------------------------------------------------------------------- schedules
def test_gauss_seidel_vs_jacobi_ordering_in_a_chain_of_three() -> None:
    results = {}
    for schedule in ("gauss-seidel", "jacobi"):
        ex, _, rec = chain(schedule)
        ex.initialize()
        ex.simulate_until(4 * ex.algorithm.base_step_ns)
        results[schedule] = rec.result()
    gs, jc = results["gauss-seidel"], results["jacobi"]
    # each slave: y <- u + 1 per step; A's input is 0
    assert list(gs["A.y"]) == [0, 1, 1, 1, 1]
    assert list(gs["B.y"]) == [0, 2, 2, 2, 2]  # sees A's new output in the same step
    assert list(gs["C.y"]) == [0, 3, 3, 3, 3]
    assert list(jc["A.y"]) == [0, 1, 1, 1, 1]
    assert list(jc["B.y"]) == [0, 1, 2, 2, 2]  # one step of delay per connection
    assert list(jc["C.y"]) == [0, 1, 2, 3, 3]


def test_gauss_seidel_follows_the_given_order() -> None:
    ex, _, rec = chain("gauss-seidel", order=("C", "B", "A"))
    ex.initialize()
    ex.simulate_until(3 * ex.algorithm.base_step_ns)
    r = rec.result()
    assert list(r["C.y"]) == [0, 1, 2, 3]  # reversed order: behaves like Jacobi along the chain


# ----------------------------------------------------------------------------- initialisation
@pytest.mark.parametrize("order", [("A", "B", "C"), ("C", "B", "A")])
def test_initial_outputs_are_propagated_before_the_first_step(order: tuple[str, ...]) -> None:
    ex, mocks, rec = chain("gauss-seidel", order=order, feedthrough=True)
    ex.set_start_value("A", "k", 2.0)
    ex.initialize()
    r = rec.result()
    # y = 2 u + 1 through the chain from A.u = 0: 1, 3, 7, whatever the order
    assert (r["A.y"][0], r["B.y"][0], r["C.y"][0]) == (1.0, 3.0, 7.0)
    assert all(not m.steps for m in mocks)
    a = mocks[0].calls
    assert a.index("setReal") < a.index("setup") < a.index("enter") < a.index("exit")  # start value first
    assert mocks[0].vals[("Real", 2)] == 2.0


def test_start_values_only_for_settable_variables() -> None:
    ex = Execution(FixedStepAlgorithm(NS // 100))
    ex.add_slave(Mock("A"))
    with pytest.raises(SspError, match=r"A\.y .*cannot be set"):
        ex.set_start_value("A", "y", 1.0)
    with pytest.raises(SspError, match=r"A\.k: value 'x' does not fit .* Real"):
        ex.set_start_value("A", "k", "x")


# ----------------------------------------------------------------------------- errors
def test_divergence_names_component_variable_and_time() -> None:
    ex = Execution(FixedStepAlgorithm(NS // 10))
    ex.add_slave(Mock("A", step_fn=lambda u, y, t, h: math.inf if t >= 0.25 else y + 1))
    rec = TimeSeriesObserver()
    ex.observers.append(rec)
    ex.initialize()
    with pytest.raises(SimulationError, match=r"Component 'A': variable 'y' is inf at t = 0\.4 s"):
        ex.simulate_until(NS)
    ex.terminate(None)
    assert list(rec.result()["time"]) == [0.0, 0.1, 0.2, 0.3]  # recorded up to the failure


def test_connection_checks() -> None:
    ex = Execution(FixedStepAlgorithm(NS // 100))
    ex.add_slave(Mock("A"))
    ex.add_slave(Mock("B"))
    with pytest.raises(SspError, match="type mismatch Integer -> Real"):
        ex.connect("A", "n", "B", "u")
    with pytest.raises(SspError, match="causality 'output', not input"):
        ex.connect("A", "y", "B", "y")
    ex.connect("A", "y", "B", "u")
    with pytest.raises(SspError, match="already has a source"):
        ex.connect("B", "y", "B", "u")
    with pytest.raises(SspError, match="unknown algorithm"):
        FixedStepAlgorithm(NS, "runge-kutta")


def test_terminate_and_free_every_slave() -> None:
    ex, mocks, _ = chain("jacobi")
    ex.initialize()
    ex.step()
    ex.terminate(None)
    assert all(m.calls[-2:] == ["terminate", "free"] for m in mocks)


def test_an_unchanged_input_batch_is_not_sent_again_while_stepping() -> None:
    # A holds y at 3 for five steps, then steps it up by 1: B's input is set when it changes only,
    # and B still sees every value (an FMU keeps an input until it is set again).
    ex = Execution(FixedStepAlgorithm(NS // 100))
    a = Mock("A", step_fn=lambda u, y, t, h: 3.0 if t < 0.045 else y + 1.0)
    b = Mock("B", step_fn=lambda u, y, t, h: u)
    for m in (a, b):
        ex.add_slave(m)
    ex.connect("A", "y", "B", "u")
    rec = TimeSeriesObserver({"B": ["y"]})
    ex.observers.append(rec)
    ex.initialize()
    n0 = b.calls.count("setReal")  # initialisation mode propagation
    ex.simulate_until(10 * NS // 100)
    ys = [row[0] for row in rec._rows]
    assert ys[1:] == [3.0] * 5 + [4.0, 5.0, 6.0, 7.0, 8.0]  # B's y is the u of its step
    assert b.calls.count("setReal") - n0 == 1 + 5  # 3.0 once, then each of the five changes


def test_an_unchanged_batch_of_one_type_does_not_hold_back_another_type() -> None:
    """B's Real input stays at 3 while its Integer input (A's step count) changes every step: the Integer
    batch is set each step although the Real one, set first, is skipped."""
    ex = Execution(FixedStepAlgorithm(NS // 100))
    a = Mock("A", step_fn=lambda u, y, t, h: 3.0)
    b = Mock("B", step_fn=lambda u, y, t, h: u)
    b.variables["m"] = VariableInfo("m", 1, "Integer", "input", "discrete", None, 0)
    b.vals[("Integer", 1)] = 0
    for m in (a, b):
        ex.add_slave(m)
    ex.connect("A", "y", "B", "u")
    ex.connect("A", "n", "B", "m")
    ex.initialize()
    seen = []
    for k in range(1, 6):
        ex.simulate_until(k * NS // 100)
        seen.append(b.vals[("Integer", 1)])
    assert seen == [1, 2, 3, 4, 5]  # the Integer input follows A's count, step by step


def test_outputs_are_read_again_after_initialization_mode() -> None:
    """An FMU may compute its outputs on leaving initialisation mode: the values
    recorded at the start time are those read after fmi2ExitInitializationMode (FMI 2.0 section 2.1.6)."""

    class ExitSets(Mock):
        def exit_initialization(self) -> None:
            super().exit_initialization()
            self.vals[("Real", 1)] = 7.0

    ex = Execution(FixedStepAlgorithm(NS // 100))
    ex.add_slave(ExitSets("A"))
    rec = TimeSeriesObserver({"A": ["y"]})
    ex.observers.append(rec)
    ex.initialize()
    ex.simulate_until(NS // 100)
    assert rec._rows[0][0] == 7.0


# ----------------------------------------------------------------------------- an FMU ends the run
class Ender(Mock):
    """A Mock that asks to end the simulation (raises EndRequested) in its step from ``t = at``."""

    def __init__(self, name: str, at: float) -> None:
        super().__init__(name)
        self.at = at

    def do_step(self, t: float, h: float) -> None:
        if t >= self.at - 1e-12:
            raise EndRequested(self.name, t, t + h / 2)
        super().do_step(t, h)


@pytest.mark.parametrize("schedule", ["gauss-seidel", "jacobi"])
def test_an_fmu_asking_to_end_stops_the_run_at_its_step_start(schedule: str) -> None:
    h_ns = NS // 10
    ex = Execution(FixedStepAlgorithm(h_ns, schedule, ("A", "E", "B")))
    a, e, b = Mock("A"), Ender("E", 0.3), Mock("B")
    for m in (a, e, b):
        ex.add_slave(m)
    rec = TimeSeriesObserver({"B": ["n"]})
    ex.observers.append(rec)
    ex.initialize(NS)
    ex.simulate_until(NS)
    assert ex.early_end == EarlyEnd(0.3, "E", 0.35) and ex.time_ns == 3 * h_ns and ex.step_count == 3
    assert list(rec.result()["time"]) == [0.0, 0.1, 0.2, 0.3]  # nothing recorded past 0.3 s
    assert [t for t, _ in e.steps] == [0.0, 0.1, 0.2]
    assert len(b.steps) == 3  # B, after E in the order, did not take its step from 0.3 s
    with pytest.raises(SimulationError, match=r"the run ended early at t = 0\.3 s: Component 'E' asked"):
        ex.step()
    ex.terminate(None)
    assert all(m.calls[-2:] == ["terminate", "free"] for m in (a, e, b))


@pytest.mark.parametrize("schedule", ["gauss-seidel", "jacobi"])
def test_a_slow_slaves_last_step_is_cut_at_the_stop_time(schedule: str) -> None:
    h_ns = NS // 10
    ex = Execution(FixedStepAlgorithm(h_ns, schedule))
    fast, slow = Mock("fast"), Mock("slow", step_fn=lambda u, y, t, h: t + h)
    ex.add_slave(fast, 1)
    ex.add_slave(slow, 4)
    rec = TimeSeriesObserver({"slow": ["y"]})
    ex.observers.append(rec)
    ex.initialize(10 * h_ns)
    ex.simulate_until(10 * h_ns)
    assert [t for t, _ in slow.steps] == [0.0, 0.4, 0.8]
    assert [t + h for t, h in slow.steps] == [0.4, 0.8, 1.0]  # the last one ends on the stop time
    assert rec.result()["slow.y"][-1] == 1.0  # and its outputs there are in the last row
    with pytest.raises(SimulationError, match=r"past the stop time 1 s given to fmi2SetupExperiment"):
        ex.simulate_until(11 * h_ns)


# ----------------------------------------------------------------------------- the Slave protocol
class Recording:
    """A slave seen through a proxy that records every attribute the master touches."""

    def __init__(self, inner: Mock) -> None:
        self._inner = inner
        self.used: set[str] = set()

    def __getattr__(self, name: str) -> Any:
        self.used.add(name)
        return getattr(self._inner, name)


@pytest.mark.parametrize("schedule", ["gauss-seidel", "jacobi"])
def test_the_master_calls_only_what_the_slave_protocol_declares(schedule: str) -> None:
    """What the execution and the algorithm use of a slave is the :class:`Slave` protocol, all of it
    declared: a slave from another tool needs nothing else (libcosim's ``slave`` interface)."""
    from orchestration.slave import Slave

    declared = {n for n in dir(Slave) if not n.startswith("_")} | set(Slave.__annotations__)
    ex = Execution(FixedStepAlgorithm(NS // 100, schedule))
    slaves = [Recording(Mock(n)) for n in "AB"]
    ex.add_slave(slaves[0])
    ex.add_slave(slaves[1], 3)  # B steps every 3 base steps: its last step is cut at the stop time
    ex.connect("A", "y", "B", "u")
    ex.set_start_value("A", "k", 2.0)
    ex.initialize(NS // 10)
    ex.simulate_until(NS // 10)
    ex.terminate()
    used = set().union(*(s.used for s in slaves))
    assert {"instantiate", "setup", "get", "set", "do_step", "terminate", "free", "variables",
            "variable_steps"} <= used
    assert used - declared == set()


class Switch(Mock):
    """A Mock with a Boolean output ``on`` (vr 0) that flips every step, an Integer output ``count`` (vr 1)
    and a Boolean input ``enable`` (vr 1) and Integer input ``level`` (vr 2)."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.variables = {
            **self.variables,
            "on": VariableInfo("on", 0, "Boolean", "output", "discrete", "calculated"),
            "enable": VariableInfo("enable", 1, "Boolean", "input", "discrete", None, False),
            "count": VariableInfo("count", 1, "Integer", "output", "discrete", "calculated"),
            "level": VariableInfo("level", 2, "Integer", "input", "discrete", None, 0),
        }
        self.vals.update({("Boolean", 0): False, ("Boolean", 1): False, ("Integer", 1): 0, ("Integer", 2): 0})
        self.seen: list[tuple[bool, int]] = []

    def do_step(self, t: float, h: float) -> None:
        self.seen.append((self.vals[("Boolean", 1)], self.vals[("Integer", 2)]))
        super().do_step(t, h)
        self.vals[("Boolean", 0)] = not self.vals[("Boolean", 0)]
        self.vals[("Integer", 1)] += 3


@pytest.mark.parametrize("schedule", ["gauss-seidel", "jacobi"])
def test_boolean_and_integer_connections_carry_their_values(schedule: str) -> None:
    """FMI 2.0 section 3.2.2: every base type is transferred (a master that dropped Booleans or Integers
    would leave B's inputs at their start values)."""
    ex = Execution(FixedStepAlgorithm(NS // 100, schedule, ("A", "B")))
    a, b = Switch("A"), Switch("B")
    ex.add_slave(a)
    ex.add_slave(b)
    ex.connect("A", "on", "B", "enable")
    ex.connect("A", "count", "B", "level")
    ex.initialize()
    ex.simulate_until(NS // 100 * 6)
    # Gauss-Seidel: B steps after A in the same step and sees its new outputs; Jacobi: the previous ones
    lag = 0 if schedule == "gauss-seidel" else 1
    expected = [((k + 1 - lag) % 2 == 1, 3 * (k + 1 - lag)) for k in range(6)]
    assert b.seen == expected


# ----------------------------------------------------------------------------- what the mutation run asked for
class Timed(Mock):
    """A Mock that records the times given to fmi2SetupExperiment."""

    def setup(self, start_time: float, stop_time: float | None) -> None:
        super().setup(start_time, stop_time)
        self.experiment = (start_time, stop_time)


def test_the_experiment_times_reach_the_slave_in_seconds() -> None:
    """fmi2SetupExperiment(startTime, stopTime) takes seconds (FMI 2.0 section 2.1.6)."""
    ex = Execution(FixedStepAlgorithm(NS // 10), start_ns=3 * NS)
    m = Timed("A")
    ex.add_slave(m)
    ex.initialize(5 * NS)
    assert m.experiment == (3.0, 5.0)


@pytest.mark.parametrize("schedule", ["gauss-seidel", "jacobi"])
def test_a_fixed_step_fmu_runs_whole_steps_from_a_late_start_and_is_refused_a_cut(schedule: str) -> None:
    """Without canHandleVariableCommunicationStepSize a slave's steps must divide the run from its start
    time: 0.1 s base, multiple 4, from 0.1 s to 0.9 s runs; to 0.7 s is refused, naming the component,
    the stop time, its step and the start time."""
    ex = Execution(FixedStepAlgorithm(NS // 10, schedule), start_ns=NS // 10)
    fixed = Mock("fixed")
    fixed.variable_steps = False
    ex.add_slave(fixed, 4)
    ex.initialize(9 * NS // 10)
    ex.simulate_until(9 * NS // 10)
    assert [round(t + h, 12) for t, h in fixed.steps] == [0.5, 0.9]

    ex = Execution(FixedStepAlgorithm(NS // 10, schedule), start_ns=NS // 10)
    fixed = Mock("fixed")
    fixed.variable_steps = False
    ex.add_slave(fixed, 4)
    with pytest.raises(SspError, match=r"Component 'fixed': stop time 0\.7 s is not a whole number of its "
                                       r"steps of 0\.4 s from t = 0\.1 s"):
        ex.initialize(7 * NS // 10)


@pytest.mark.parametrize("schedule", ["gauss-seidel", "jacobi"])
def test_every_slave_on_the_same_multiple_steps_at_that_multiple(schedule: str) -> None:
    ex = Execution(FixedStepAlgorithm(NS // 10, schedule))
    a, b = Mock("A"), Mock("B")
    ex.add_slave(a, 2)
    ex.add_slave(b, 2)
    ex.initialize()
    ex.simulate_until(NS)
    for m in (a, b):
        assert [round(t, 12) for t, _ in m.steps] == [0.0, 0.2, 0.4, 0.6, 0.8]
        assert all(h == pytest.approx(0.2, abs=1e-15) for _, h in m.steps)


@pytest.mark.parametrize("schedule", ["gauss-seidel", "jacobi"])
def test_the_cpu_time_of_each_slave_is_part_of_the_run(schedule: str) -> None:
    """The time charged to each slave is non-negative and, summed, within the run's own wall time."""
    import time

    ex, mocks, _ = chain(schedule)
    t0 = time.perf_counter()
    ex.initialize()
    ex.simulate_until(NS)
    elapsed = time.perf_counter() - t0
    assert all(c >= 0.0 for c in ex.cpu_time) and 0.0 < sum(ex.cpu_time) <= elapsed


@pytest.mark.parametrize("order", [["A", "A", "C"], ["B", "B", "C"], ["A", "B"], ["A", "B", "C", "A"]])
def test_an_order_must_name_each_component_once(order: list[str]) -> None:
    ex, _, _ = chain("gauss-seidel", order=order)
    with pytest.raises(SspError, match="must name every component exactly once"):
        ex.initialize()


@pytest.mark.parametrize("base", [10_000_000.0, np.int64(10_000_000), 10**12])
def test_a_base_step_of_whole_nanoseconds_in_any_numeric_type_is_taken(base: float) -> None:
    """A step computed in floats or numpy (10 ms as 1e7 ns) is a whole number of nanoseconds all the same."""
    ex = Execution(FixedStepAlgorithm(base))
    ex.add_slave(Trivial())
    ex.initialize()
    ex.simulate_until(3 * int(base))
    assert ex.slaves[0].count == 3


@pytest.mark.parametrize("base", [0, -5, 1.5, -2.5])
def test_a_base_step_must_be_a_positive_number_of_nanoseconds(base: float) -> None:
    with pytest.raises(SspError, match="must be a positive integer"):
        FixedStepAlgorithm(base)


def test_a_step_too_small_for_the_clock_names_its_time() -> None:
    """At t = 1e10 s one nanosecond is below a float's resolution: no h makes t + h the next point."""
    ex = Execution(FixedStepAlgorithm(1), start_ns=10**19)
    ex.add_slave(Mock("A"))
    ex.initialize()
    with pytest.raises(SimulationError, match=r"step of 1 base steps at t = 10000000000\.0 s"):
        ex.step()
