"""The vehicle data of a unit's parameters."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from ..params import VehicleParams, default_params, param_table


def vehicle(values: Mapping[str, Any]) -> VehicleParams:
    """The vehicle data of ``values`` (flat names of ``data/vehicle.toml``), the nominal vehicle elsewhere."""
    return default_params().replace({p.name: values[p.name] for p in param_table() if p.name in values})


def vehicle_checks_function() -> Any:
    """:func:`~.params.vehicle_checks` as a CasADi function of the data (``to_flat`` order): 1 where violated."""
    import casadi as ca

    from ..ops import checks_function
    from ..params import vehicle_checks
    from ..plant import symbolic_params

    vp, syms = symbolic_params(lambda name: ca.SX.sym(name))
    return checks_function("vehicle_checks", vehicle_checks(vp), syms)


def not_vehicle(values: Mapping[str, Any], *also: Iterable[str]) -> dict[str, Any]:
    """``values`` but the vehicle data and the names ``also`` (what a unit's own tuning must know)."""
    skip = {p.name for p in param_table()}.union(*also)
    return {k: v for k, v in values.items() if k not in skip}


