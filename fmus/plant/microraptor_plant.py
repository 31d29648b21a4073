"""Plant FMU: the Microraptor 6-DOF nonlinear plant (pure core ``microraptor.plant``).

Inputs are the eight effector commands, the lift-fan enable and the body-axis
disturbance forces; outputs are the NED position and velocity, the flight-path
and wind angles, the Euler angles, the body rates and the actual effector
positions.  Integration: fixed-step RK4 with ``ceil(h / h_max)`` equal substeps
inside each communication step of length h; actuators with first-order lags,
exact rate and position limits.  Every vehicle value of ``vehicle.toml`` is a
parameter (flat name, SI unit), so an SSV file can override it.

With ``trim_initial`` (the default) the FMU starts trimmed in straight flight at
``(vx0, vy0, vz0)`` for its vehicle parameters, and every command input (and
``fan_on``) that the host never sets holds that trim's value: ``fmpy simulate
Plant.fmu --start-values vx0 25`` flies a trimmed 25 m/s cruise open loop, and
``--start-values mass.m 6`` trims for the heavier vehicle.  The inputs' declared
start values are the trim at the default parameters (level flight at 20 m/s,
lift fan off), which FMI fixes in the model description; an input the host sets,
as every closed loop does, is used as set.
"""

from __future__ import annotations

import dataclasses

# isort: off
# The FMI glue first: it checks the host's packages before the core imports any of them.
from .microraptor_fmi.base import MicroraptorSlave as Fmi2Slave
from .microraptor_fmi.base import ParamSpec
# isort: on
from .microraptor import signals
from .microraptor.params import VehicleParams, default_params, param_table
from .microraptor.plant import CMD_NAMES, DIST_NAMES, OUTPUT_NAMES, PlantState
from .microraptor.plant import Plant as PlantModel
from .microraptor.ports.plant import PLANT_DEFAULT_V0, PLANT_H_MAX_RANGE, PLANT_INITIAL, plant_initial_state
from .microraptor.signals import Signal
from .microraptor.trim import trim
from .pythonfmu.default_experiment import DefaultExperiment

_CMD = CMD_NAMES[:8]


def _parameter(s: Signal) -> ParamSpec:
    start = bool(s.start) if s.type == "Boolean" else s.start
    lo, hi = PLANT_H_MAX_RANGE if s.name == "h_max" else (None, None)
    return ParamSpec(s.name, start, s.unit, s.description, type=s.type, min=lo, max=hi)


class Plant(Fmi2Slave):
    """Microraptor 6-DOF plant: thrust-vectoring engines, lift fan with vane, four surfaces."""

    fmu_name = "Plant"
    publish_on_enter = True  # its outputs at t0 depend on its parameters alone

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = __doc__.split("\n\n")[0]
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)
        t0 = trim(PLANT_DEFAULT_V0, fan_on=False)
        starts = dict(zip(CMD_NAMES, t0.commands, strict=False))
        inputs = tuple(dataclasses.replace(s, start=starts.get(s.name, s.start)) for s in signals.PLANT_INPUTS)
        self.register_signals(inputs, "input")
        self.register_signals(signals.PLANT_OUTPUTS, "output")
        self.register_parameters(
            ParamSpec(p.name, p.value, p.unit, f"vehicle data ({p.source})") for p in param_table()
        )
        self.register_parameters(_parameter(s) for s in PLANT_INITIAL)
        self.model: PlantModel | None = None
        self.set_outputs(OUTPUT_NAMES, self._initial_outputs(t0.state))

    @staticmethod
    def _initial_outputs(state: PlantState) -> list[float]:
        from .microraptor.plant import outputs

        return [float(v) for v in outputs(state.x, state.a)]

    def vehicle_params(self) -> VehicleParams:
        flat = {p.name: self.value(p.name) for p in param_table()}
        return default_params().replace(flat)

    def initialize(self) -> None:
        vp = self.vehicle_params()
        state, held = plant_initial_state({s.name: self.value(s.name) for s in PLANT_INITIAL}, vp, self.values(_CMD))
        for name, value in (held or {}).items():  # inputs the host never set hold the trim
            if name in self._inputs and not self.set_by_host(name):
                self._values[name] = type(self._values[name])(value)
        self.model = PlantModel(params=vp, h_max=self.value("h_max"), state=state)
        self.set_outputs(OUTPUT_NAMES, self.model.outputs())

    def step(self, t: float, h: float) -> None:
        assert self.model is not None, "do_step before initialisation"
        u = self.values(_CMD) + [1.0 if self.value("fan_on") else 0.0]
        self.model.step(u, self.values(DIST_NAMES), h)
        self.set_outputs(OUTPUT_NAMES, self.model.outputs())
