"""Controller FMU: the NDI flight controller, four cascaded loops (pure core ``microraptor.ndi``).

Loop 1 (translational kinematics) turns the reference position error into a
velocity command; loop 2 (translational dynamics, Eq. 1 and the left-hand side
of Eq. 2) gives ``Vdot_des, chidot_des, gammadot_des`` for stage 1 of the
allocator; loop 3 (rotational kinematics) closes an attitude-error loop on the
attitude built from stage 1's ``alpha_c, beta_c, mu_c`` and the flight path
(heading below 1 m/s), giving ``p_c, q_c, r_c``; loop 4 (rotational dynamics,
Eq. 3 and Eq. 4 with the gyroscopic term and the airframe moments of the shared
aerodynamic model) gives ``l_c, m_c, n_c`` for stage 2.

Default gains (1/s) and closed-loop time constants: position 0.2 (5 s),
velocity 0.8 (1.25 s), attitude 3 (0.33 s), body rates 10 (0.1 s): a factor
3.3-4 between successive loops (time-scale separation).  Every gain and every
vehicle value is a parameter (flat name, SI unit).

Timing: each ``fmi2DoStep(t, h)`` evaluates both halves on the inputs at t, with
the communication step h as the control period, and publishes the outputs at
t + h (no direct feedthrough).  The ``alpha_c, beta_c, mu_c`` it uses are
therefore the allocator's of the previous step under a Gauss-Seidel or Jacobi
schedule.  With its default inputs (cruise at 20 m/s, 1 m below and 0.5 m/s
behind the reference, alpha_c above alpha) the FMU answers with a climb and
speed-up demand and a nose-up rate and moment command.  Held constant, those
inputs never respond, so the acceleration observer (``dob.*``) ramps its
estimate to ``dob.a_max`` within about a second; ``dob.enabled = 0`` shows the
plain Eq. 1 demand.
"""

from __future__ import annotations

import dataclasses

# isort: off
# The FMI glue first: it checks the host's packages before the core imports any of them.
from .microraptor_fmi.base import MicroraptorSlave as Fmi2Slave
from .microraptor_fmi.base import ParamSpec
# isort: on
from .microraptor import signals
from .microraptor.ndi import NDIController
from .microraptor.ndi_config import controller_param_table
from .microraptor.params import param_table
from .microraptor.ports.controller import (
    CONTROLLER_OUTPUTS,
    CONTROLLER_TUNING_EXCLUDED,
    controller_step,
    make_controller,
)
from .pythonfmu.default_experiment import DefaultExperiment

DEFAULT_INPUTS = {
    "x_c": 0.0, "y_c": 0.0, "z_c": -51.0, "vx_c": 20.0, "vy_c": 0.0, "vz_c": 0.0,
    "x": 0.0, "y": 0.0, "z": -50.0, "vx": 19.5, "vy": 0.0, "vz": 0.0, "V": 19.5,
    "alpha_c": 0.05,
}
_OUT_NAMES = [s.name for s in CONTROLLER_OUTPUTS]
_TUNING = tuple(p for p in controller_param_table() if p.name not in CONTROLLER_TUNING_EXCLUDED)


class Controller(Fmi2Slave):
    """NDI controller of the Microraptor: four cascaded loops (Eq. 1-4)."""

    fmu_name = "Controller"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = __doc__.split("\n\n")[0]
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)
        inputs = tuple(dataclasses.replace(s, start=DEFAULT_INPUTS.get(s.name, s.start))
                       for s in signals.CONTROLLER_INPUTS)
        self.register_signals(inputs, "input")
        self.register_signals(CONTROLLER_OUTPUTS, "output")
        self.register_parameters(
            ParamSpec(p.name, p.value, p.unit, f"controller tuning ({p.source})")
            for p in _TUNING
        )
        self.register_parameters(
            ParamSpec(p.name, p.value, p.unit, f"vehicle data for Eq. 4 ({p.source})") for p in param_table()
        )
        self.ctrl: NDIController | None = None

    def _evaluate(self, h: float) -> None:
        assert self.ctrl is not None, "do_step before initialisation"
        out = controller_step(self.ctrl, self._values, h)
        self.set_outputs(_OUT_NAMES, [out[n] for n in _OUT_NAMES])

    def initialize(self) -> None:
        self.ctrl = make_controller({p.name: self.value(p.name) for p in (*_TUNING, *param_table())})
        self._evaluate(self.ctrl.dt)  # outputs at t0 answer the initial inputs
        self.ctrl.reset()

    def step(self, t: float, h: float) -> None:
        self._evaluate(h)

    def release(self) -> None:
        self.ctrl = None
