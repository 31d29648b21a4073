"""Vehicle data: loaded once from ``data/vehicle.toml`` into frozen records.

All values are converted to SI on load (angles to rad, angular rates to rad/s).
Every value has a flat name ``group.key`` (for example ``mass.Ixx``) which is
also its FMU parameter name, so an SSV file can override it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

from .data_tables import (
    Check,
    ParamInfo,
    flat_of,
    positive_checks,
    read_data_table,
    read_document,
    records_from_flat,
    refuse_violated,
)
from .errors import ParameterError


@dataclass(frozen=True)
class Environment:
    g: float
    rho: float


@dataclass(frozen=True)
class Mass:
    m: float
    Ixx: float
    Iyy: float
    Izz: float
    Ixz: float


@dataclass(frozen=True)
class Geometry:
    S: float
    b: float
    c: float
    d_xt: float
    d_yt: float
    d_xf: float


@dataclass(frozen=True)
class Aero:
    CL_c0: float
    CL_sc: float
    CD0: float
    CD_s2: float
    CY_sc: float
    Cm_sc: float
    Cl_beta: float
    Cn_beta: float
    Clp: float
    Cmq: float
    Cnr: float
    Cl_da: float
    Cm_de: float
    Cn_da: float


@dataclass(frozen=True)
class Engines:
    T_max: float
    T_min: float
    tau_T: float
    delta_max: float
    delta_min: float
    delta_rate: float


@dataclass(frozen=True)
class Fan:
    T_max: float
    T_idle: float
    tau_T: float
    vane_max: float
    vane_rate: float


@dataclass(frozen=True)
class Surfaces:
    delta_max: float
    rate: float
    tau: float
    channel_max: float


_GROUPS: dict[str, type] = {
    "environment": Environment,
    "mass": Mass,
    "geometry": Geometry,
    "aero": Aero,
    "engines": Engines,
    "fan": Fan,
    "surfaces": Surfaces,
}

# Values that must be strictly positive for the model to make sense.
_POSITIVE = {
    "environment.g", "environment.rho", "mass.m", "mass.Ixx", "mass.Iyy", "mass.Izz",
    "geometry.S", "geometry.b", "geometry.c", "engines.T_max", "engines.tau_T",
    "engines.delta_rate", "fan.T_max", "fan.tau_T", "fan.vane_max", "fan.vane_rate",
    "surfaces.delta_max", "surfaces.rate", "surfaces.tau", "surfaces.channel_max",
}


@dataclass(frozen=True)
class VehicleParams:
    """All vehicle data in SI units."""

    environment: Environment
    mass: Mass
    geometry: Geometry
    aero: Aero
    engines: Engines
    fan: Fan
    surfaces: Surfaces

    @property
    def inertia(self) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
        """Inertia tensor about the centre of mass, body FRD axes (kg m^2)."""
        m = self.mass
        return ((m.Ixx, 0.0, m.Ixz), (0.0, m.Iyy, 0.0), (m.Ixz, 0.0, m.Izz))

    def to_flat(self) -> dict[str, float]:
        """Flat ``{"group.key": SI value}`` mapping."""
        return flat_of(self, _GROUPS)

    def replace(self, overrides: Mapping[str, float]) -> VehicleParams:
        """Return a copy with flat-named values (SI) replaced and checked."""
        flat = self.to_flat()
        for key, val in overrides.items():
            if key not in flat:
                raise ParameterError(f"unknown vehicle parameter '{key}'")
            flat[key] = float(val)
        return VehicleParams.from_flat(flat)

    @staticmethod
    def from_flat(flat: Mapping[str, float]) -> VehicleParams:
        p = VehicleParams(**records_from_flat(_GROUPS, flat, "vehicle"))
        refuse_violated(vehicle_checks(p), flat)
        return p


def vehicle_checks(p: VehicleParams) -> list[Check]:
    """The conditions vehicle data must meet (:data:`~.data_tables.Check`), in checking order.

    Built from floats or CasADi symbols alike, so the native plant refuses the same data with the
    same words.
    """
    e, m, f, s = p.engines, p.mass, p.fan, p.surfaces
    checks = positive_checks(p, _GROUPS, _POSITIVE, "vehicle")
    checks += [
        (e.delta_min >= e.delta_max, "engines.delta_min must be below engines.delta_max", None),
        ((e.T_min < 0.0) + (e.T_min >= e.T_max), "engines.T_min must be in [0, engines.T_max)", None),
        ((f.T_idle < 0.0) + (f.T_idle >= f.T_max), "fan.T_idle must be in [0, fan.T_max)", None),
        (s.channel_max * 2.0 > s.delta_max * (1.0 + 1e-12),
         "surfaces.channel_max must be at most half of surfaces.delta_max", None),
        (m.Ixz**2 >= m.Ixx * m.Izz, "inertia tensor is not positive definite (Ixz^2 >= Ixx Izz)", None),
    ]
    return checks


@lru_cache(maxsize=1)
def param_table() -> tuple[ParamInfo, ...]:
    """Every vehicle parameter with its SI value, SI unit and source, in file order."""
    return read_data_table("vehicle.toml", tuple(_GROUPS))


@lru_cache(maxsize=1)
def data_version() -> str:
    return str(read_document("vehicle.toml")["meta"]["data_version"])


@lru_cache(maxsize=1)
def default_params() -> VehicleParams:
    """The nominal vehicle of ``data/vehicle.toml``."""
    return VehicleParams.from_flat({p.name: p.value for p in param_table()})


__all__ = [
    "VehicleParams", "ParamInfo", "param_table", "default_params", "data_version",
    "Environment", "Mass", "Geometry", "Aero", "Engines", "Fan", "Surfaces",
]
