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
  for an ``h`` within :data:`CONTROLLER_DT_REL` of it.

Parameters come as ``{component: {parameter: value}}`` with the FMUs' own
parameter names (for example read from the SSV files of ``ssp/``).
Results are columns named ``Component.variable`` like the master's.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import signals
from .allocation import EffectorState, MomentDemand, TranslationalDemand, TwoStageAllocator
from .allocation import FlightState as AllocFlightState
from .allocation.allocator import solver_choice
from .allocation.config import config_with_flat
from .allocation.config import default_config as default_alloc_config
from .ndi import FlightState, NDIController, ReferenceState, controller_param_table, outputs_dict
from .ndi import default_config as default_ctrl_config
from .params import default_params, param_table
from .plant import CMD_NAMES, OUTPUT_NAMES, Plant
from .scenario import Scenario, ScenarioData, scenario_param_table
from .timegrid import NS_PER_S, communication_step
from .trim import trim

ALLOC_INIT_STEP = 0.01  # s: the Allocator FMU's control period for its t0 outputs
CONTROLLER_DT_REL = 1e-12  # the Controller FMU keeps its period for steps this close to it (relative)
_BALANCE = ("minus_gamma", "zero")
_STATE = [s.name for s in signals.PLANT_STATE_OUTPUTS]
_EFFECTORS = [s.name for s in signals.PLANT_EFFECTOR_OUTPUTS]


@dataclass(frozen=True)
class LoopResult:
    """Recorded series: ``time`` (s) and ``columns`` {``Component.variable``: array}; wall time (s)."""

    time: np.ndarray
    columns: dict[str, np.ndarray]
    wall_time: float

    def __getitem__(self, name: str) -> np.ndarray:
        return self.time if name == "time" else self.columns[name]


def _vehicle(p: Mapping[str, Any]):  # noqa: ANN202
    return default_params().replace({i.name: p[i.name] for i in param_table() if i.name in p})


class ReferenceLoop:
    """Scenario, NDI controller, two-stage allocator and plant, stepped as the master steps the FMUs."""

    def __init__(self, parameters: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        pars = {k: dict(v) for k, v in (parameters or {}).items()}
        sp, cp, ap, pp = (pars.get(n, {}) for n in ("Scenario", "Controller", "Allocator", "Plant"))
        data = ScenarioData.from_flat({p.name: sp.get(p.name, p.value) for p in scenario_param_table()})
        self.scenario = Scenario(int(sp.get("scenario", 1)), bool(sp.get("disturbance_on", False)),
                                 int(sp.get("seed", 1)), bool(sp.get("fan_schedule", False)), data)
        # Plant (its FMU defaults, then the parameter set).
        plant_defaults = {"x0": 0.0, "y0": 0.0, "z0": 0.0, "vx0": 20.0, "vy0": 0.0, "vz0": 0.0,
                          "p0": 0.0, "q0": 0.0, "r0": 0.0, "h_max": 0.002, "trim_initial": True,
                          "trim_fan_on": False}
        pl = {**plant_defaults, **pp}
        if not pl["trim_initial"]:
            raise NotImplementedError("the reference loop starts trimmed (Plant.trim_initial = true)")
        vp = _vehicle(pp)
        st = trim((pl["vx0"], pl["vy0"], pl["vz0"]), (pl["x0"], pl["y0"], pl["z0"]), vp,
                  fan_on=bool(pl["trim_fan_on"])).state
        st.x[10:13] = [pl["p0"], pl["q0"], pl["r0"]]
        self.plant = Plant(params=vp, h_max=float(pl["h_max"]), state=st)
        # Controller.
        c0 = default_ctrl_config()
        cfg = c0.replace({p.name: cp[p.name] for p in controller_param_table()
                          if p.name in cp and p.name != "timing.dt"})
        self.controller = NDIController(cfg, _vehicle(cp), dt=c0.timing.dt)
        # Allocator.
        base = default_alloc_config()
        acfg = config_with_flat(base, {k: v for k, v in ap.items()
                                       if k not in ("alpha_balance", "solver_backend")
                                       and k not in {i.name for i in param_table()}})
        backend, acfg = solver_choice(acfg, int(ap.get("solver_backend", 0)))
        self.allocator = TwoStageAllocator(params=_vehicle(ap), config=acfg, backend=backend,
                                           alpha_balance=_BALANCE[int(ap.get("alpha_balance", 0))])

    # -------------------------------------------------------------- one unit each
    def _controller(self, ref: Mapping[str, float], y: Mapping[str, float],
                    stage1: tuple[float, float, float]) -> dict[str, float]:
        r = ReferenceState.from_mapping(ref)
        s = FlightState(*(float(y[n]) for n in _STATE))
        outer, inner = self.controller.step(r, s, *stage1)
        out = outputs_dict(outer, inner)
        out.update(ax_des=outer.a_des[0], ay_des=outer.a_des[1], az_des=outer.a_des[2],
                   gamma_k=outer.gamma_k, chi_k=outer.chi_k)
        return out

    def _allocator(self, c: Mapping[str, float], y: Mapping[str, float], fan_on: bool, dt: float) -> Any:
        state = AllocFlightState(*(float(y[n]) for n in ("V", "gamma", "chi", "alpha", "beta", "mu",
                                                          "p", "q", "r")))
        measured = EffectorState(*(float(y[n]) for n in _EFFECTORS))
        demand = TranslationalDemand(c["Vdot_des"], c["chidot_des"], c["gammadot_des"],
                                     (c["ax_des"], c["ay_des"], c["az_des"]), c["gamma_k"], c["chi_k"])
        moments = MomentDemand(c["l_c"], c["m_c"], c["n_c"])
        return self.allocator.step(demand, moments, state, fan_on, measured, dt)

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
        c = self._controller(sc, y, (0.0, 0.0, 0.0))
        self.controller.reset()
        zero = dict.fromkeys([s.name for s in signals.CONTROLLER_OUTPUTS + signals.CONTROLLER_DIAGNOSTICS], 0.0)
        a = self._allocator(zero, y, bool(sc["fan_on"]), ALLOC_INIT_STEP)
        self.allocator.reset()

        def record(t: float) -> None:
            s1, s2 = a.stage1, a.stage2
            cm = s2.commands
            row = [*(sc[s.name] for s in signals.SCENARIO_OUTPUTS),
                   *(c[s.name] for s in signals.CONTROLLER_OUTPUTS + signals.CONTROLLER_DIAGNOSTICS),
                   s1.alpha_c, s1.beta_c, s1.mu_c, s1.Tx_c, s1.Ty_c, s1.Tz_c,
                   cm.T_L, cm.T_R, cm.T_F, cm.delta_L, cm.delta_R, cm.delta_F, cm.delta_a, cm.delta_e,
                   *(y[n] for n in OUTPUT_NAMES)]
            rows.append([float(v) for v in row])
            times.append(t)

        names = ([f"Scenario.{s.name}" for s in signals.SCENARIO_OUTPUTS]
                 + [f"Controller.{s.name}" for s in signals.CONTROLLER_OUTPUTS + signals.CONTROLLER_DIAGNOSTICS]
                 + [f"Allocator.{s.name}" for s in signals.STAGE1_OUTPUTS + signals.ALLOCATOR_COMMANDS]
                 + [f"Plant.{n}" for n in OUTPUT_NAMES])
        record(0.0)
        for k in range(n_steps):
            t, h = communication_step(k * h_ns, (k + 1) * h_ns)
            stage1 = (a.stage1.alpha_c, a.stage1.beta_c, a.stage1.mu_c)
            sc = self.scenario.outputs(t + h)
            if not math.isclose(self.controller.dt, h, rel_tol=CONTROLLER_DT_REL):
                self.controller.dt = h
            c = self._controller(sc, y, stage1)
            a = self._allocator(c, y, bool(sc["fan_on"]), h)
            cm = a.stage2.commands
            u = [cm.T_L, cm.T_R, cm.T_F, cm.delta_L, cm.delta_R, cm.delta_F, cm.delta_a, cm.delta_e,
                 1.0 if sc["fan_on"] else 0.0]
            self.plant.step(u, (sc["F_xd"], sc["F_yd"], sc["F_zd"]), h)
            y = dict(zip(OUTPUT_NAMES, self.plant.outputs(), strict=False))
            if (k + 1) % record_every == 0:
                record(((k + 1) * h_ns) / NS_PER_S)
        arr = np.array(rows)
        cols = {n: arr[:, i] for i, n in enumerate(names)}
        return LoopResult(np.array(times), cols, _time.perf_counter() - t_wall)


assert len(CMD_NAMES) == 9
__all__ = ["ReferenceLoop", "LoopResult"]
