"""Allocator FMU: the two-stage progressive optimal control allocation (pure core ``microraptor.allocation``).

Stage 1 (Eq. 7 subject to Eq. 2, SQP) turns ``Vdot_des, chidot_des, gammadot_des``
into ``alpha_c, beta_c, mu_c`` and the body thrust ``Tx_c, Ty_c, Tz_c``; stage 2
(Eq. 18 subject to Eq. 14/15 and the Eq. 17 moment range) turns that thrust and
``l_c, m_c, n_c`` into the eight effector commands, with the Eq. 19 position and
rate clamp against the previous command and the Eq. 20 hand-off of the residual
moments to the aileron and elevator channels.  The weights come from the SC-AHP
(Eq. 8-13) with the expert-system task schedule and the self-correction.

Parameters: the vehicle data, every judgement matrix (upper triangle,
``strategy.<task>.<matrix>.aij``), correction factor, self-correction range and
rule, expert-system threshold and stage-2 option of the allocation data, the
choice of ``alpha_balance`` and of the solver back end.  The two weight strategies
of the paper are the SSV files ``ssp/allocator_strategy1.ssv`` and
``ssp/allocator_strategy2.ssv``; the defaults are strategy 1.

Timing: each ``fmi2DoStep(t, h)`` runs both stages on the inputs at t, with the
communication step h as the control period, and publishes the outputs at t + h
(no direct feedthrough): the controller's inner loops see ``alpha_c, beta_c,
mu_c`` one step late.  A failed solve never stops the FMU: the last feasible
command is emitted and ``stage1_fallback`` / ``stage2_fallback`` are set.
With its default inputs (level flight at 20 m/s and alpha = 1.7 deg, a small
speed-up demand, a nose-up moment) stage 1 keeps alpha_c near alpha (its
wind-angle change term) and asks for about 14 N of upward thrust; stage 2 runs
the lift fan up, swings the nozzles down at their rate limit and puts the
elevator against the fan's pitching moment.  Over the 2 s of the default
experiment alpha_c rises and lift takes over part of the thrust.
"""

from __future__ import annotations

import dataclasses
import math

# isort: off
# The FMI glue first: it checks the host's packages before the core imports any of them.
from .microraptor_fmi.base import MicroraptorSlave as Fmi2Slave
from .microraptor_fmi.base import ParamSpec
# isort: on
from .microraptor import signals
from .microraptor.allocation import AllocationResult, TwoStageAllocator
from .microraptor.allocation.config import default_config, flat_table
from .microraptor.params import param_table
from .microraptor.ports.allocator import (
    ALLOCATOR_CONTROL,
    ALLOCATOR_INIT_STEP,
    ALLOCATOR_OUTPUTS,
    allocator_outputs,
    allocator_step,
    make_allocator,
)
from .pythonfmu.default_experiment import DefaultExperiment

DEFAULT_INPUTS = {
    "Vdot_des": 0.2, "m_c": 0.3, "V": 20.0, "alpha": 0.03,
    "T_L": 5.0, "T_R": 5.0, "T_F": 0.5,
}
_OUT_NAMES = [s.name for s in ALLOCATOR_OUTPUTS]
_CONTROL = tuple(ParamSpec(s.name, int(s.start), s.unit, s.description, type="Integer", min=0, max=max)
                 for s, max in zip(ALLOCATOR_CONTROL, (1, 2), strict=True))


class Allocator(Fmi2Slave):
    """Two-stage progressive optimal control allocation of the Microraptor (Eq. 5-20)."""

    fmu_name = "Allocator"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = __doc__.split("\n\n")[0]
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=ALLOCATOR_INIT_STEP)
        inputs = tuple(dataclasses.replace(s, start=DEFAULT_INPUTS.get(s.name, s.start))
                       for s in signals.ALLOCATOR_INPUTS)
        self.register_signals(inputs, "input")
        self.register_signals(ALLOCATOR_OUTPUTS, "output")
        self.register_parameters(_CONTROL)
        self.register_parameters(ParamSpec(p.name, p.value, p.unit, f"allocation: {p.description}")
                                 for p in flat_table(default_config()))
        self.register_parameters(ParamSpec(p.name, p.value, p.unit, f"vehicle data ({p.source})")
                                 for p in param_table())
        self.alloc: TwoStageAllocator | None = None

    def _publish(self, result: AllocationResult) -> None:
        out = allocator_outputs(result)
        self.set_outputs(_OUT_NAMES, [out[n] for n in _OUT_NAMES])

    # initialize and step call the port themselves, one frame less: CPython 3.11 holds frames in
    # 16 KiB chunks and frees a chunk when its first frame returns, so code that calls right at a
    # chunk's edge maps and unmaps it on every call; one more frame put the SciPy import of the
    # first rescue solve there under our master (10,000 times, 0.15 s of each run's start)
    def initialize(self) -> None:
        names = [*(s.name for s in ALLOCATOR_CONTROL), *(p.name for p in flat_table(default_config())),
                 *(p.name for p in param_table())]
        self.alloc = make_allocator({n: self.value(n) for n in names})
        self.log(f"{self.fmu_name}: allocation solvers: {self.alloc.solver_summary()}")
        self._publish(allocator_step(self.alloc, self._values, ALLOCATOR_INIT_STEP))  # t0 answers the inputs
        self.alloc.reset()

    def step(self, t: float, h: float) -> None:
        assert self.alloc is not None, "do_step before initialisation"
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"communication step h = {h} must be positive")
        self._publish(allocator_step(self.alloc, self._values, h))

    def release(self) -> None:
        self.alloc = None
