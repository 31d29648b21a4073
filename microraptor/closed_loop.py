"""The in-process reference loop: the four-FMU closed loop run by calling the core directly.

It is the oracle of the FMU co-simulation (which must reproduce it to
round-off) and the baseline that says what the FMU boundary costs.  It follows
the master's fixed-step Gauss-Seidel schedule in the order scenario,
controller, allocator, plant, with the FMUs' timing conventions:

* every unit evaluates on its inputs at t and publishes its outputs at t + h
  (no direct feedthrough), so the controller's inner loops use the allocator's
  ``alpha_c, beta_c, mu_c`` of the previous step (the one-step delay that breaks
  the controller/allocator double meeting of docs/readings.md);
* initialisation as the master does it: scenario and plant publish their t0
  outputs from parameters; the controller and the allocator each evaluate once
  on the inputs propagated in initialisation mode (the allocator sees the
  controller's not-yet-evaluated zero outputs), publish that as their t0
  outputs, and reset their internal state;
* the master's steps (:func:`microraptor.timegrid.communication_step`): at ``t_k`` each unit
  gets the ``h`` for which ``t_k + h`` is ``t_{k+1}`` exactly (it differs from the nominal
  step by a rounding unit at some steps); the controller, like its FMU, keeps its period
  for an ``h`` within :data:`~.CONTROLLER_DT_REL` of it.

Each unit is made, fed and read through :mod:`.ports`, as its FMU is.

Parameters come as ``{component: {parameter: value}}`` with the FMUs' own
parameter names (for example read from the SSV files of ``ssp/``).
Results are columns named ``Component.variable`` like the master's.
"""

from __future__ import annotations

import time as _time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import signals
from .plant import OUTPUT_NAMES, Plant
from .ports.allocator import ALLOCATOR_INIT_STEP, allocator_outputs, allocator_step, make_allocator
from .ports.controller import CONTROLLER_OUTPUTS, controller_step, make_controller
from .ports.plant import PLANT_INITIAL_DEFAULTS, plant_initial_state
from .ports.vehicle import vehicle
from .scenario import Scenario, ScenarioData, scenario_param_table
from .timegrid import NS_PER_S, communication_step

_RECORDED_ALLOCATOR = tuple(s.name for s in signals.STAGE1_OUTPUTS + signals.ALLOCATOR_COMMANDS)
_COMMANDS = tuple(s.name for s in signals.ALLOCATOR_COMMANDS)


@dataclass(frozen=True)
class LoopResult:
    """Recorded series: ``time`` (s) and ``columns`` {``Component.variable``: array}; wall time (s)."""

    time: np.ndarray
    columns: dict[str, np.ndarray]
    wall_time: float

    def __getitem__(self, name: str) -> np.ndarray:
        return self.time if name == "time" else self.columns[name]


class ReferenceLoop:
    """Scenario, NDI controller, two-stage allocator and plant, stepped as the master steps the FMUs."""

    def __init__(self, parameters: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        pars = {k: dict(v) for k, v in (parameters or {}).items()}
        sp, cp, ap, pp = (pars.get(n, {}) for n in ("Scenario", "Controller", "Allocator", "Plant"))
        data = ScenarioData.from_flat({p.name: sp.get(p.name, p.value) for p in scenario_param_table()})
        self.scenario = Scenario(int(sp.get("scenario", 1)), bool(sp.get("disturbance_on", False)),
                                 int(sp.get("seed", 1)), bool(sp.get("fan_schedule", False)), data)
        if not pp.get("trim_initial", True):
            raise NotImplementedError("the reference loop starts trimmed (Plant.trim_initial = true)")
        vp = vehicle(pp)
        state, _ = plant_initial_state(pp, vp)
        self.plant = Plant(params=vp, h_max=float(pp.get("h_max", PLANT_INITIAL_DEFAULTS["h_max"])), state=state)
        self.controller = make_controller(cp)
        self.allocator = make_allocator(ap)

    # -------------------------------------------------------------- the run
    def run(self, stop_time: float, step_size: float = 0.01, record_every: int = 1) -> LoopResult:
        """Simulate from 0 to ``stop_time`` (s) at the fixed communication step ``step_size`` (s)."""
        t_wall = _time.perf_counter()
        h_ns = int(round(step_size * NS_PER_S))
        n_steps = int(round(stop_time * NS_PER_S)) // h_ns
        rows: list[list[float]] = []
        times: list[float] = []
        names: list[str] = []

        # initialisation
        sc = self.scenario.outputs(0.0)
        y = dict(zip(OUTPUT_NAMES, self.plant.outputs(), strict=False))
        c = controller_step(self.controller, {**sc, **y, "alpha_c": 0.0, "beta_c": 0.0, "mu_c": 0.0},
                                  self.controller.dt)
        self.controller.reset()
        zero = dict.fromkeys((s.name for s in CONTROLLER_OUTPUTS), 0.0)
        a = allocator_outputs(allocator_step(self.allocator, {**y, **zero, "fan_on": sc["fan_on"]},
                                                         ALLOCATOR_INIT_STEP))
        self.allocator.reset()

        def record(t: float) -> None:
            row = [*(sc[s.name] for s in signals.SCENARIO_OUTPUTS),
                   *(c[s.name] for s in CONTROLLER_OUTPUTS),
                   *(a[n] for n in _RECORDED_ALLOCATOR),
                   *(y[n] for n in OUTPUT_NAMES)]
            rows.append([float(v) for v in row])
            times.append(t)

        names = ([f"Scenario.{s.name}" for s in signals.SCENARIO_OUTPUTS]
                 + [f"Controller.{s.name}" for s in CONTROLLER_OUTPUTS]
                 + [f"Allocator.{n}" for n in _RECORDED_ALLOCATOR]
                 + [f"Plant.{n}" for n in OUTPUT_NAMES])
        record(0.0)
        for k in range(n_steps):
            t, h = communication_step(k * h_ns, (k + 1) * h_ns)
            stage1 = {"alpha_c": a["alpha_c"], "beta_c": a["beta_c"], "mu_c": a["mu_c"]}
            sc = self.scenario.outputs(t + h)
            c = controller_step(self.controller, {**sc, **y, **stage1}, h)
            a = allocator_outputs(allocator_step(self.allocator, {**y, **c, "fan_on": sc["fan_on"]}, h))
            u = [*(a[n] for n in _COMMANDS), 1.0 if sc["fan_on"] else 0.0]
            self.plant.step(u, (sc["F_xd"], sc["F_yd"], sc["F_zd"]), h)
            y = dict(zip(OUTPUT_NAMES, self.plant.outputs(), strict=False))
            if (k + 1) % record_every == 0:
                record(((k + 1) * h_ns) / NS_PER_S)
        arr = np.array(rows)
        cols = {n: arr[:, i] for i, n in enumerate(names)}
        return LoopResult(np.array(times), cols, _time.perf_counter() - t_wall)


__all__ = ["ReferenceLoop", "LoopResult"]
