"""Scenario FMU: reference paths, the Eq. 22 disturbance and the lift-fan schedule (``microraptor.scenario``).

``scenario`` chooses the path: 1 = Example 1 (Eq. 21: sinusoidal V_cx between 1
and 31 m/s, climb at 2 m/s for 40 s then altitude hold, 280 s), 2 = Example 2
(lateral manoeuvre in transition flight at 40 m, the reading of docs/readings.md),
3 = hover hold.  Outputs: reference position, velocity and acceleration (NED,
the acceleration is the feed-forward), ``fan_on`` and the disturbance forces
(body axes).  ``disturbance_on`` adds Eq. 22, ``F_id = amp_i U_i sin(0.2 pi t)``
with ``U_i ~ Uniform[0, 1]`` per axis from the generator seeded by ``seed``,
held for 3 s; ``fan_schedule`` switches the lift fan off from ``fan.t_off``
(60 s) to ``fan.t_on`` (130 s), as in strategy 2.  Every number of
``scenario.toml`` is a parameter (flat name, SI unit).

Timing: the outputs are exact functions of time, published for t + h at the end
of each ``fmi2DoStep(t, h)`` and for the start time at initialisation.  The
DefaultExperiment plays Example 1 (280 s).
"""

from __future__ import annotations

# isort: off
# The FMI glue first: it checks the host's packages before the core imports any of them.
from .microraptor_fmi.base import MicroraptorSlave as Fmi2Slave
from .microraptor_fmi.base import ParamSpec
# isort: on
from .microraptor import signals
from .microraptor.scenario import Scenario as ScenarioModel
from .microraptor.scenario import ScenarioData, scenario_param_table
from .pythonfmu.default_experiment import DefaultExperiment

_OUT_NAMES = [s.name for s in signals.SCENARIO_OUTPUTS]


class Scenario(Fmi2Slave):
    """Reference path, Eq. 22 disturbance and lift-fan schedule of the paper's flight examples."""

    fmu_name = "Scenario"
    publish_on_enter = True  # its outputs at t0 depend on its parameters alone

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = __doc__.split("\n\n")[0]
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=280.0, step_size=0.01)
        self.register_signals(signals.SCENARIO_OUTPUTS, "output")
        self.register_parameters([
            ParamSpec("scenario", 1, "1",
                      "reference path: 1 = Example 1 (Eq. 21), 2 = Example 2, 3 = hover hold",
                      type="Integer", min=1, max=3),
            ParamSpec("disturbance_on", False, "1", "add the Eq. 22 disturbance forces", type="Boolean"),
            ParamSpec("seed", 1, "1", "seed of the Eq. 22 random factors", type="Integer", min=0),
            ParamSpec("fan_schedule", False, "1", "lift fan off from fan.t_off to fan.t_on (strategy 2)",
                      type="Boolean"),
        ])
        self.register_parameters(
            ParamSpec(p.name, p.value, p.unit, f"scenario data ({p.source})") for p in scenario_param_table()
        )
        self.model: ScenarioModel | None = None
        self._publish(ScenarioModel(), 0.0)

    def _publish(self, model: ScenarioModel, t: float) -> None:
        out = model.outputs(t)
        out["fan_on"] = bool(out["fan_on"])
        self.set_outputs(_OUT_NAMES, [out[n] for n in _OUT_NAMES])

    def initialize(self) -> None:
        data = ScenarioData.from_flat({p.name: self.value(p.name) for p in scenario_param_table()})
        self.model = ScenarioModel(int(self.value("scenario")), bool(self.value("disturbance_on")),
                                   int(self.value("seed")), bool(self.value("fan_schedule")), data)
        self._publish(self.model, self.time)

    def step(self, t: float, h: float) -> None:
        assert self.model is not None, "do_step before initialisation"
        self._publish(self.model, t + h)
