"""The Controller's port: its tuning, its inputs to the NDI loops, its outputs."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from .. import signals
from ..ndi import FlightState as ControllerState
from ..ndi import NDIController, ReferenceState
from ..ndi import default_config as default_controller_config
from .vehicle import not_vehicle, vehicle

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


def controller_step(ctrl: NDIController, inputs: Mapping[str, Any], h: float) -> dict[str, float]:
    """One control cycle of period ``h`` on the controller's inputs: its outputs (:data:`CONTROLLER_OUTPUTS`)."""
    if not math.isclose(ctrl.dt, h, rel_tol=CONTROLLER_DT_REL):
        ctrl.dt = h
    state = ControllerState(*(float(inputs[n]) for n in _PLANT_STATE))
    outer, inner = ctrl.step(ReferenceState.from_mapping(inputs), state,
                             inputs["alpha_c"], inputs["beta_c"], inputs["mu_c"])
    return {
        "Vdot_des": outer.Vdot_des, "chidot_des": outer.chidot_des, "gammadot_des": outer.gammadot_des,
        "p_c": inner.p_c, "q_c": inner.q_c, "r_c": inner.r_c, "l_c": inner.l_c, "m_c": inner.m_c, "n_c": inner.n_c,
        "ax_des": outer.a_des[0], "ay_des": outer.a_des[1], "az_des": outer.a_des[2],
        "gamma_k": outer.gamma_k, "chi_k": outer.chi_k,
    }


