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
from .microraptor import frames, signals
from .microraptor.params import VehicleParams, default_params, param_table
from .microraptor.plant import CMD_NAMES, DIST_NAMES, OUTPUT_NAMES, PlantState
from .microraptor.plant import Plant as PlantModel
from .microraptor.trim import trim
from .pythonfmu.default_experiment import DefaultExperiment

DEFAULT_V0 = (20.0, 0.0, 0.0)
_CMD = CMD_NAMES[:8]
_IC_REAL = (
    ParamSpec("x0", 0.0, "m", "initial position north, NED"),
    ParamSpec("y0", 0.0, "m", "initial position east, NED"),
    ParamSpec("z0", 0.0, "m", "initial position down, NED"),
    ParamSpec("vx0", DEFAULT_V0[0], "m/s", "initial velocity north, NED"),
    ParamSpec("vy0", DEFAULT_V0[1], "m/s", "initial velocity east, NED"),
    ParamSpec("vz0", DEFAULT_V0[2], "m/s", "initial velocity down, NED"),
    ParamSpec("phi0", 0.0, "rad", "initial roll angle (used when trim_initial is false)"),
    ParamSpec("theta0", 0.0, "rad", "initial pitch angle (used when trim_initial is false)"),
    ParamSpec("psi0", 0.0, "rad", "initial yaw angle (used when trim_initial is false)"),
    ParamSpec("p0", 0.0, "rad/s", "initial roll rate, body"),
    ParamSpec("q0", 0.0, "rad/s", "initial pitch rate, body"),
    ParamSpec("r0", 0.0, "rad/s", "initial yaw rate, body"),
)


class Plant(Fmi2Slave):
    """Microraptor 6-DOF plant: thrust-vectoring engines, lift fan with vane, four surfaces."""

    fmu_name = "Plant"
    publish_on_enter = True  # its outputs at t0 depend on its parameters alone

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = __doc__.split("\n\n")[0]
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)
        t0 = trim(DEFAULT_V0, fan_on=False)
        starts = dict(zip(CMD_NAMES, t0.commands, strict=False))
        inputs = tuple(dataclasses.replace(s, start=starts.get(s.name, s.start)) for s in signals.PLANT_INPUTS)
        self.register_signals(inputs, "input")
        self.register_signals(signals.PLANT_OUTPUTS, "output")
        self.register_parameters(
            ParamSpec(p.name, p.value, p.unit, f"vehicle data ({p.source})") for p in param_table()
        )
        self.register_parameters(_IC_REAL)
        self.register_parameters([
            ParamSpec("trim_initial", True, "1",
                      "start trimmed in straight flight at (vx0, vy0, vz0)", type="Boolean"),
            ParamSpec("trim_fan_on", False, "1",
                      "the initial trim may use the lift fan (set it as the scenario's fan is at t0)",
                      type="Boolean"),
            ParamSpec("h_max", 0.002, "s", "largest integration substep (RK4)", min=1e-5, max=0.1),
        ])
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
        pos = tuple(self.values(("x0", "y0", "z0")))
        vel = tuple(self.values(("vx0", "vy0", "vz0")))
        if self.value("trim_initial"):
            fan_on = bool(self.value("trim_fan_on"))
            trimmed = trim(vel, pos, vp, fan_on=fan_on)
            state = trimmed.state
            held = dict(zip(CMD_NAMES, trimmed.commands, strict=False)) | {"fan_on": fan_on}
            for name, value in held.items():  # inputs the host never set hold the trim
                if name in self._inputs and not self.set_by_host(name):
                    self._values[name] = type(self._values[name])(value)
        else:
            q = frames.euler_to_quat(*self.values(("phi0", "theta0", "psi0")))
            x = [*pos, *vel, *q, *self.values(("p0", "q0", "r0"))]
            u = self.values(_CMD)
            a = [u[0], u[1], u[2], u[3], u[4], u[5], 0.0, 0.0, 0.0, 0.0]
            state = PlantState(x, a)
        state.x[10:13] = self.values(("p0", "q0", "r0"))
        self.model = PlantModel(params=vp, h_max=self.value("h_max"), state=state)
        self.set_outputs(OUTPUT_NAMES, self.model.outputs())

    def step(self, t: float, h: float) -> None:
        assert self.model is not None, "do_step before initialisation"
        u = self.values(_CMD) + [1.0 if self.value("fan_on") else 0.0]
        self.model.step(u, self.values(DIST_NAMES), h)
        self.set_outputs(OUTPUT_NAMES, self.model.outputs())
