"""The Controller's port: its tuning, its inputs to the NDI loops, its outputs."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from .. import signals
from ..ndi import CYCLE_OUTPUTS, NDIController, ReferenceState
from ..ndi import FlightState as ControllerState
from ..ndi_config import default_config as default_controller_config
from .vehicle import not_vehicle, vehicle, vehicle_checks_function

CONTROLLER_TUNING_EXCLUDED = frozenset({"timing.dt"})
"""Controller tuning that is not an FMU parameter: the control period is the communication step."""

CONTROLLER_DT_REL = 1e-12
"""The controller keeps its period for a communication step this close to it (relative)."""

CONTROLLER_OUTPUTS = signals.CONTROLLER_OUTPUTS + signals.CONTROLLER_DIAGNOSTICS
_PLANT_STATE = tuple(s.name for s in signals.PLANT_STATE_OUTPUTS)


def make_controller(values: Mapping[str, Any]) -> NDIController:
    """The NDI controller of the tuning and vehicle data in ``values``, at its default control period.

    A name of neither is refused (:class:`~.errors.ParameterError`).
    """
    dt = default_controller_config().timing.dt
    tuning = not_vehicle(values, CONTROLLER_TUNING_EXCLUDED) | {"timing.dt": dt}
    return NDIController(default_controller_config().replace(tuning), vehicle(values), dt=dt)


def controller_functions() -> list[Any]:
    """The controller's laws as CasADi functions, for the native controller (the C of these same expressions).

    ``controller_cycle`` (:func:`~.ndi.cycle_function`), ``controller_checks`` (the tuning, in
    ``to_flat`` order, to 1 where :func:`~.ndi_config.controller_checks` refuses it) and
    ``vehicle_checks``.
    """
    import casadi as ca

    from ..ndi import cycle_function
    from ..ndi_config import controller_checks, symbolic_config
    from ..ops import checks_function

    cfg, syms = symbolic_config(lambda name: ca.SX.sym(name))
    return [cycle_function(), checks_function("controller_checks", controller_checks(cfg), syms),
            vehicle_checks_function()]


def controller_step(ctrl: NDIController, inputs: Mapping[str, Any], h: float) -> dict[str, float]:
    """One control cycle of period ``h`` on the controller's inputs: its outputs (:data:`CONTROLLER_OUTPUTS`)."""
    if not math.isclose(ctrl.dt, h, rel_tol=CONTROLLER_DT_REL):
        ctrl.dt = h
    state = ControllerState(*(float(inputs[n]) for n in _PLANT_STATE))
    y = ctrl.cycle(ReferenceState.from_mapping(inputs), state,
                   float(inputs["alpha_c"]), float(inputs["beta_c"]), float(inputs["mu_c"]))
    return dict(zip(CYCLE_OUTPUTS, y, strict=True))


