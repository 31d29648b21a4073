"""The vehicle data of a unit's parameters."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from ..params import VehicleParams, default_params, param_table


def vehicle(values: Mapping[str, Any]) -> VehicleParams:
    """The vehicle data of ``values`` (flat names of ``data/vehicle.toml``), the nominal vehicle elsewhere."""
    return default_params().replace({p.name: values[p.name] for p in param_table() if p.name in values})


def not_vehicle(values: Mapping[str, Any], *also: Iterable[str]) -> dict[str, Any]:
    """``values`` but the vehicle data and the names ``also`` (what a unit's own tuning must know)."""
    skip = {p.name for p in param_table()}.union(*also)
    return {k: v for k, v in values.items() if k not in skip}


