"""The fixed-step algorithm (Gauss-Seidel and Jacobi), and the master semantics it carries out.

Failures (see also :meth:`Execution.terminate`): an FMI status above Warning,
a non-finite Real output or an output outside its ``mr:Bound`` ends the run
with a :class:`~orchestration.errors.SimulationError` naming the component, the
function or variable and the time; the observers are told first, so the
rows recorded so far are kept.

FMI 2.0 statuses of ``fmi2DoStep`` (sections 2.1.3 and 4.2.3):

- ``fmi2Warning``: logged (component, function, time); the run goes on.
- ``fmi2Discard`` with ``fmi2GetBooleanStatus(fmi2Terminated)`` true: the FMU asks
  to end the simulation.  The run ends normally at the grid point the step
  started from, the last communication point every FMU completed (nothing
  later is recorded); :attr:`Execution.early_end` says when and at whose request,
  with the FMU's ``fmi2LastSuccessfulTime``.
- ``fmi2Discard`` otherwise: an error (this master does not retry a step).
- ``fmi2Pending`` (an asynchronous step): refused; the step is cancelled
  (``fmi2CancelStep``) and the instance freed.

Steps land on the grid exactly: the step ``h`` handed to an FMU at ``t`` is the
one for which ``fl(t + h)`` is the master's next grid time for that FMU (its
step multiple's next point, the last one the stop time given to
``fmi2SetupExperiment``); see :mod:`microraptor.timegrid`, shared with
:class:`microraptor.closed_loop.ReferenceLoop`.  ``fmi2SetupExperiment`` gets the
tolerance of the FMU's own ``DefaultExperiment`` when it declares one.

- **Slave adapter** (:class:`FmuSlave`): one FMI 2.0 Co-Simulation instance
  through ``fmpy.fmi2.FMU2Slave``, with batched get/set on preallocated ctypes
  buffers and every FMI status checked (errors name component, function,
  variable where it can be found, and time).  Anything with the same methods
  (see :class:`Slave`) can stand in for it, e.g. a mock slave in the tests.
- **Execution** (:class:`Execution`): owns the slaves, their connections, the
  observers and the time, kept as integer nanoseconds (``t = t0 + n * h``,
  never accumulated as floats).
- **Algorithm** (:class:`FixedStepAlgorithm`): fixed base step ``h`` and a
  step multiple (decimation) ``d_i`` per slave; slave ``i`` steps at base steps
  ``n`` with ``n % d_i == 0`` over ``d_i * h`` (a last step that would pass the
  stop time is cut at it).

Call order of :class:`FixedStepAlgorithm`
------------------------------------------
``initialize``
    1. each slave, in execution order: start values (parameter bindings and
       start values; only variables with initial exact/approx or causality
       input), ``fmi2SetupExperiment``, ``fmi2EnterInitializationMode``;
    2. initial outputs propagated: all outputs are read once, then, in as
       many passes as there are slaves, each pass, in order, sets a slave's
       connected inputs from its sources' current outputs and reads its outputs back (this reaches the fixed
       point of any acyclic chain of direct feed-through);
    3. ``fmi2ExitInitializationMode`` on each slave, then all outputs read: these
       are the outputs at ``t0`` that the first step uses; observers record ``t0``.
``do_step`` (base step ``n``, ``t = t0 + n h``)
    - ``gauss-seidel``: for each slave in order with ``n % d_i == 0``: set its
      inputs from the latest outputs, ``fmi2DoStep(t, h_i)`` with ``fl(t + h_i)``
      the grid time ``t0 + (n + d_i) h``, read its outputs, so later slaves in the
      order see them in the same step;
    - ``jacobi``: the inputs of every due slave are set from the outputs
      published at ``t``, then every due slave steps; outputs are published
      when a slave's step ends (at ``n + 1`` with ``(n + 1) % d_i == 0``, or at
      the stop time).
    Observers record after each base step.

The controller/allocator double meeting (docs/readings.md)
---------------------------------------------------
The controller and the allocator exchange signals both ways in one step (stage
1 feeds the inner loops, which feed stage 2).  This master does not iterate:
it runs the fixed Gauss-Seidel order scenario, controller, allocator, plant
(the ``mr:ExecutionOrder`` annotation of the SSD, or the order of its
elements), so the controller reads ``alpha_c, beta_c, mu_c`` from the
allocator's previous step (a one-step delay on these three signals) while the
allocator reads the controller's ``Vdot_des, ..., l_c, m_c, n_c`` of the same
step.  Under Jacobi every connection has that one-step delay.
"""

from __future__ import annotations

import logging
import time as _time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from microraptor.timegrid import communication_step
from orchestration.errors import SimulationError, SspError

from .execution import Execution, _Link
from .slave import SCHEDULES
from .ssp import (
    NS_PER_S,
)

log = logging.getLogger(__name__)

@dataclass
class FixedStepAlgorithm:
    """Fixed base step (integer ns), Gauss-Seidel or Jacobi; see the module docstring for the call order.

    Parameters
    ----------
    base_step_ns
        Base communication step (ns).
    schedule
        ``"gauss-seidel"`` or ``"jacobi"``.
    order
        Gauss-Seidel order by slave name (default: the order slaves were added).
    """

    base_step_ns: int
    schedule: str = "gauss-seidel"
    order: Sequence[str] | None = None

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise SspError(f"unknown algorithm {self.schedule!r} (use {' or '.join(SCHEDULES)})")
        if int(self.base_step_ns) != self.base_step_ns or self.base_step_ns <= 0:
            raise SspError(f"base step {self.base_step_ns} ns must be a positive integer")
        self.base_step_ns = int(self.base_step_ns)  # time is integer arithmetic from here on

    def setup(self, ex: Execution) -> None:
        n = len(ex.slaves)
        self._order = [ex.index(s) for s in self.order] if self.order else list(range(n))
        if sorted(self._order) != list(range(n)):
            raise SspError("the execution order must name every component exactly once")
        # per destination slave and type: vrs tuple and (src slave, type, position, transform)
        self._plans = self._bound_plans(ex, self._make_plans(ex, ex.links))
        self._init_plans = self._bound_plans(ex, self._make_plans(ex, [lk for lk in ex.links if not lk.delayed]))
        # per slave and type: the input values last set while stepping (an FMU keeps the value of
        # an input until it is set again, so an unchanged batch is not sent again)
        self._sent: list[dict[str, list[Any]]] = [{} for _ in range(n)]
        self._stop_ns: int | None = None
        self._uniform = all(d == 1 for d in ex.decimation)
        self._ends = [ex.start_ns] * n  # Jacobi: where each slave's step in progress ends (ns)

    @staticmethod
    def _make_plans(ex: Execution, links: Sequence[_Link]) -> list[Any]:
        """Per destination slave and type: input vrs and their sources (slave, type, position, transform)."""
        plans: list[dict[str, tuple[list[int], list[tuple[int, str, int, Any]]]]] = [{} for _ in ex.slaves]
        for lk in links:
            pos = ex.output_position(lk.src, lk.src_var)
            vrs, srcs = plans[lk.dst].setdefault(lk.dst_var.type, ([], []))
            vrs.append(lk.dst_var.vr)
            srcs.append((lk.src, lk.src_var.type, pos, lk.transform))
        return [{t: (tuple(v), s) for t, (v, s) in p.items()} for p in plans]

    @staticmethod
    def _bound_plans(ex: Execution, plans: list[Any]) -> list[Any]:
        """The plans with each source as (its value list, position, transform): the lists of
        :attr:`Execution.values` are updated in place, so a batch is gathered without looking them up."""
        values = ex.values
        return [{t: (vrs, [(values[s][st], p, tf) for s, st, p, tf in srcs],
                     all(tf is None for *_, tf in srcs)) for t, (vrs, srcs) in plan.items()} for plan in plans]

    def _check_last_steps(self, ex: Execution, stop_ns: int) -> None:
        """Refuse a stop time inside the step of an FMU that cannot shorten its last step.

        A slave whose step multiple does not divide the run ends with a step cut at the stop
        time (FMI 2.0 section 2.1.6: no FMU computes past it), which needs
        ``canHandleVariableCommunicationStepSize``.
        """
        for i in self._order:
            span = ex.decimation[i] * self.base_step_ns
            if (stop_ns - ex.start_ns) % span == 0:
                continue
            if not ex.slaves[i].variable_steps:
                raise SspError(
                    f"Component {ex.slaves[i].name!r}: stop time {stop_ns / NS_PER_S:.9g} s is not a whole number "
                    f"of its steps of {span / NS_PER_S:.9g} s from t = {ex.start_ns / NS_PER_S:.9g} s, and its FMU "
                    "cannot shorten the last one (canHandleVariableCommunicationStepSize is false)")

    def _set_inputs(self, ex: Execution, i: int, plans: Any = None) -> None:
        """Set slave ``i``'s connected inputs from the current outputs.

        While stepping (no ``plans``), a batch equal to the one last set is skipped: the FMU
        still holds it.
        """
        slave = ex.slaves[i]
        sent = self._sent[i] if plans is None else None
        for typ, (vrs, srcs, plain) in (plans or self._plans)[i].items():
            if plain:
                vals = [src[p] for src, p, _ in srcs]
            else:
                vals = [src[p] if tf is None else tf(src[p]) for src, p, tf in srcs]
            if sent is not None:
                if sent.get(typ) == vals:
                    continue
                sent.pop(typ, None)  # a refused set leaves nothing to compare with
            slave.set(typ, vrs, vals)
            if sent is not None:
                sent[typ] = vals

    def initialize(self, ex: Execution, stop_ns: int | None) -> None:
        t0 = ex.start_ns / NS_PER_S
        stop = None if stop_ns is None else stop_ns / NS_PER_S
        self._stop_ns = stop_ns
        if stop_ns is not None:
            self._check_last_steps(ex, stop_ns)
        for i in self._order:
            slave = ex.slaves[i]
            slave.instantiate()  # start values go between fmi2Instantiate and fmi2SetupExperiment
            by_type: dict[str, tuple[list[int], list[Any]]] = {}
            for name, value in ex.start_values[i].items():
                v = slave.variables[name]
                vrs, vals = by_type.setdefault(v.type, ([], []))
                vrs.append(v.vr)
                vals.append(value)
            for typ, (vrs, vals) in by_type.items():
                slave.set(typ, tuple(vrs), vals)
            slave.setup(t0, stop)
            slave.enter_initialization()
        for i in self._order:
            ex.read_outputs(i)
        for _ in range(len(self._order)):
            for i in self._order:
                self._set_inputs(ex, i, self._init_plans)
                ex.read_outputs(i)
        for i in self._order:
            ex.slaves[i].exit_initialization()
        for i in self._order:
            ex.read_outputs(i)

    def _steps(self, t_ns: int, due_multiples: Iterable[int]) -> dict[int, tuple[int, float]]:
        """Step multiple ``d`` -> (end of the step (ns), step h (s)) from ``t_ns``.

        The step ends at the next grid point of multiple ``d``, or at the stop time if that comes
        first; ``h`` is the step for which ``fl(t + h)`` is that end time exactly
        (:func:`microraptor.timegrid.communication_step`).
        """
        stop = self._stop_ns
        out: dict[int, tuple[int, float]] = {}
        for d in due_multiples:
            if d not in out:
                end = t_ns + d * self.base_step_ns
                if stop is not None and end > stop:
                    end = stop
                try:
                    out[d] = (end, communication_step(t_ns, end)[1])
                except ValueError as exc:
                    raise SimulationError(f"step of {d} base steps at t = {t_ns / NS_PER_S!r} s: {exc}") from None
        return out

    def do_step(self, ex: Execution) -> None:
        n = ex.step_count
        t_ns = ex.start_ns + n * self.base_step_ns
        t = t_ns / NS_PER_S
        dec = ex.decimation
        cpu = ex.cpu_time
        clock = _time.perf_counter
        slaves = ex.slaves
        due = self._order if self._uniform else [i for i in self._order if n % dec[i] == 0]
        steps = self._steps(t_ns, (1,) if self._uniform else [dec[i] for i in due])
        if self.schedule == "gauss-seidel":
            for i in due:
                end, h = steps[dec[i]]
                t_a = clock()
                self._set_inputs(ex, i)
                slaves[i].do_step(t, h)
                ex.read_outputs(i, end)
                cpu[i] += clock() - t_a
        else:
            ends = self._ends
            for i in due:
                t_a = clock()
                self._set_inputs(ex, i)
                cpu[i] += clock() - t_a
            for i in due:
                end, h = steps[dec[i]]
                t_a = clock()
                slaves[i].do_step(t, h)
                ends[i] = end
                cpu[i] += clock() - t_a
            now = t_ns + self.base_step_ns
            for i in self._order:
                if ends[i] == now:  # the slave's step ends here: publish its outputs
                    t_a = clock()
                    ex.read_outputs(i, now)
                    cpu[i] += clock() - t_a
