"""The NDI controller's tuning: its gains, low-speed blends, observer and limits, in SI units.

Read from ``data/controller.toml``; flat names ``group.key`` are the Controller FMU's parameters.
:func:`controller_checks` states what tuning is refused, for floats and CasADi symbols alike.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Any

from .data_tables import Check, ParamInfo, flat_of, positive_checks, read_data_table, records_from_flat, refuse_violated
from .errors import ParameterError

Vec3 = tuple[float, float, float]

@dataclass(frozen=True)
class Timing:
    dt: float


@dataclass(frozen=True)
class PositionGains:
    K_x: float
    K_y: float
    K_z: float


@dataclass(frozen=True)
class VelocityGains:
    K_V: float
    K_chi: float
    K_gamma: float


@dataclass(frozen=True)
class AttitudeGains:
    K_x: float
    K_y: float
    K_z: float
    rate_ff: float
    rate_ff_max: float
    omega_max: float


@dataclass(frozen=True)
class RateGains:
    K_p: float
    K_q: float
    K_r: float
    zoh_comp: float


@dataclass(frozen=True)
class LowSpeed:
    V_min: float
    V_heading_hi: float
    V_heading_lo: float
    V_course_hi: float
    V_course_lo: float


@dataclass(frozen=True)
class Observer:
    enabled: float
    tau: float
    a_max: float


@dataclass(frozen=True)
class Limits:
    a_max: float


_GROUPS: dict[str, type] = {
    "timing": Timing, "position": PositionGains, "velocity": VelocityGains, "attitude": AttitudeGains,
    "rate": RateGains, "low_speed": LowSpeed, "dob": Observer, "limits": Limits,
}

_POSITIVE = {
    "timing.dt", "position.K_x", "position.K_y", "position.K_z", "velocity.K_V", "velocity.K_chi",
    "velocity.K_gamma", "attitude.K_x", "attitude.K_y", "attitude.K_z", "attitude.rate_ff_max",
    "attitude.omega_max", "rate.K_p", "rate.K_q", "rate.K_r", "low_speed.V_min",
    "low_speed.V_heading_hi", "dob.tau", "limits.a_max",
}


@dataclass(frozen=True)
class ControllerConfig:
    """All controller tuning in SI units (gains in 1/s, angles in rad)."""

    timing: Timing
    position: PositionGains
    velocity: VelocityGains
    attitude: AttitudeGains
    rate: RateGains
    low_speed: LowSpeed
    dob: Observer
    limits: Limits

    def to_flat(self) -> dict[str, float]:
        """Flat ``{"group.key": SI value}`` mapping (the FMU parameter names)."""
        return flat_of(self, _GROUPS)

    def replace(self, overrides: Mapping[str, float]) -> ControllerConfig:
        """A copy with flat-named values (SI) replaced and checked."""
        flat = self.to_flat()
        for key, val in overrides.items():
            if key not in flat:
                raise ParameterError(f"unknown controller parameter '{key}'")
            flat[key] = float(val)
        return ControllerConfig.from_flat(flat)

    @staticmethod
    def from_flat(flat: Mapping[str, float]) -> ControllerConfig:
        cfg = ControllerConfig(**records_from_flat(_GROUPS, flat, "controller"))
        refuse_violated(controller_checks(cfg), flat)
        return cfg

    def time_constants(self) -> dict[str, Vec3]:
        """Designed closed-loop time constant 1/K (s) of each loop, per axis."""
        p, v, a, r = self.position, self.velocity, self.attitude, self.rate
        return {
            "position": (1 / p.K_x, 1 / p.K_y, 1 / p.K_z),
            "velocity": (1 / v.K_V, 1 / v.K_chi, 1 / v.K_gamma),
            "attitude": (1 / a.K_x, 1 / a.K_y, 1 / a.K_z),
            "rate": (1 / r.K_p, 1 / r.K_q, 1 / r.K_r),
        }


def controller_checks(cfg: ControllerConfig) -> list[Check]:
    """The conditions controller tuning must meet (:data:`~.data_tables.Check`), in checking order.

    Built from floats or CasADi symbols alike, so the native controller refuses the same tuning
    with the same words.
    """
    checks = positive_checks(cfg, _GROUPS, _POSITIVE, "controller")
    ls = cfg.low_speed
    checks += [
        ((ls.V_heading_lo < 0.0) + (ls.V_heading_lo >= ls.V_heading_hi),
         "low_speed.V_heading_lo must be in [0, low_speed.V_heading_hi)", None),
        ((ls.V_course_lo < 0.0) + (ls.V_course_lo >= ls.V_course_hi),
         "low_speed.V_course_lo must be in [0, low_speed.V_course_hi)", None),
    ]
    return checks


@lru_cache(maxsize=1)
def controller_param_table() -> tuple[ParamInfo, ...]:
    """Every controller parameter (SI value, unit, source), in file order."""
    return read_data_table("controller.toml", tuple(_GROUPS))


@lru_cache(maxsize=1)
def default_config() -> ControllerConfig:
    """The tuning of ``data/controller.toml``."""
    return ControllerConfig.from_flat({p.name: p.value for p in controller_param_table()})


def symbolic_config(sym_factory: Callable[[str], Any]) -> tuple[ControllerConfig, list[Any]]:
    """A ControllerConfig whose fields are symbols, and the symbol list in ``to_flat`` order."""
    groups: dict[str, Any] = {}
    syms: list[Any] = []
    for group, cls in _GROUPS.items():
        kw = {}
        for f in fields(cls):
            kw[f.name] = sym_factory(f"{group}.{f.name}")
            syms.append(kw[f.name])
        groups[group] = cls(**kw)
    return ControllerConfig(**groups), syms
