"""Flight scenarios: reference paths, the Eq. 22 disturbance and the lift-fan schedule.

Three reference paths (NED earth frame, position in m, velocity in m/s,
acceleration in m/s^2, time in s from the start of the run):

1. Example 1 (paper Eq. 21): ``V_cx = 15 sin(t/30 - pi/2) + 16``, ``V_cy = 0``,
   ``V_cz = -2`` until 40 s then 0 (altitude hold 80 m above the start), 280 s.
   Position is the exact integral from the origin:
   ``x_c = 16 t - 450 (cos(t/30 - pi/2) - cos(-pi/2))``.  The climb stops with a
   velocity step at 40 s; the acceleration output is the derivative away from
   that instant (0 in z), so the step itself is left to the feedback.
2. Example 2 (the reading of docs/readings.md): ``V_cx = min(5 + 0.18 t, 15)``,
   ``V_cy = A(t) sin(w t + phi)`` about zero, its lateral acceleration at its extremes
   +2.9 m/s^2 at 16.03 s and -4.9 m/s^2 at 25.71 s (Table 4's times), its amplitude
   growing from rest; altitude held at 40 m, 40 s.
3. Hover hold at rest above the origin.

The disturbance (Eq. 22, body FRD axes) is ``F_id = amp_i U_i sin(omega t)`` with
``U_i ~ Uniform[0, 1]`` drawn per axis and zero-order held over each ``hold`` = 3 s
interval ``[k hold, (k + 1) hold)``: ``U_i`` of interval ``k`` is draw ``3 k + i`` of the
SplitMix64 generator seeded with ``seed`` (:mod:`.splitmix64`, the same in the native
twins' C), so the same seed gives the same forces for any query order.

The lift-fan schedule (strategy 2): ``fan_on`` is false for ``t_off <= t < t_on``
(60 s to 130 s) when the schedule is enabled, true otherwise.

All numbers live in ``data/scenario.toml``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from .data_tables import Check, flat_of, positive_checks, read_data_table, records_from_flat, refuse_violated
from .errors import ParameterError
from .ops import MATH
from .params import ParamInfo
from .splitmix64 import uniform

Vec3 = tuple[float, float, float]

EXAMPLE_1, EXAMPLE_2, HOVER_HOLD = 1, 2, 3
SCENARIO_NAMES = {EXAMPLE_1: "example 1 (Eq. 21)", EXAMPLE_2: "example 2 (lateral manoeuvre)",
                  HOVER_HOLD: "hover hold"}


# --------------------------------------------------------------------------- data
@dataclass(frozen=True)
class Example1Data:
    V_mean: float
    V_amp: float
    T_x: float
    climb_rate: float
    t_climb: float
    duration: float


@dataclass(frozen=True)
class Example2Data:
    V_x0: float
    a_x: float
    V_x_max: float
    t_1: float
    t_2: float
    A_1: float
    A_2: float
    altitude: float
    duration: float


@dataclass(frozen=True)
class HoverData:
    altitude: float
    duration: float


@dataclass(frozen=True)
class DisturbanceData:
    amp_x: float
    amp_y: float
    amp_z: float
    omega: float
    hold: float


@dataclass(frozen=True)
class FanData:
    t_off: float
    t_on: float


_GROUPS: dict[str, type] = {"example1": Example1Data, "example2": Example2Data, "hover": HoverData,
                            "disturbance": DisturbanceData, "fan": FanData}


@dataclass(frozen=True)
class ScenarioData:
    """All scenario numbers in SI units."""

    example1: Example1Data
    example2: Example2Data
    hover: HoverData
    disturbance: DisturbanceData
    fan: FanData

    def to_flat(self) -> dict[str, float]:
        return flat_of(self, _GROUPS)

    def replace(self, overrides: Mapping[str, float]) -> ScenarioData:
        flat = self.to_flat()
        for key, val in overrides.items():
            if key not in flat:
                raise ParameterError(f"unknown scenario parameter '{key}'")
            flat[key] = float(val)
        return ScenarioData.from_flat(flat)

    @staticmethod
    def from_flat(flat: Mapping[str, float]) -> ScenarioData:
        d = ScenarioData(**records_from_flat(_GROUPS, flat, "scenario"))
        refuse_violated(data_checks(d), flat)
        return d


_POSITIVE = ("example1.T_x", "example1.duration", "example2.t_1", "example2.duration", "hover.duration",
             "disturbance.hold")


def data_checks(d: ScenarioData) -> list[Check]:
    """The conditions scenario data must meet (:data:`~.data_tables.Check`), in checking order.

    Built from floats or CasADi symbols alike, so the native Scenario refuses the same data with
    the same words.
    """
    checks = positive_checks(d, _GROUPS, _POSITIVE, "scenario")
    e2 = d.example2
    checks += [
        ((e2.a_x <= 0.0) + (e2.V_x_max < e2.V_x0), "example2 needs a_x > 0 and V_x_max >= V_x0", None),
        (e2.t_2 <= e2.t_1, "example2 needs t_2 > t_1 (the two extremes of the lateral acceleration)", None),
        (d.fan.t_on < d.fan.t_off, "fan.t_on must not be before fan.t_off", None),
    ]
    return checks


@lru_cache(maxsize=1)
def scenario_param_table() -> tuple[ParamInfo, ...]:
    """Every scenario parameter (SI value, unit, source), in file order."""
    return read_data_table("scenario.toml", tuple(_GROUPS))


@lru_cache(maxsize=1)
def default_scenario_data() -> ScenarioData:
    return ScenarioData.from_flat({p.name: p.value for p in scenario_param_table()})


# --------------------------------------------------------------------------- paths
@dataclass(frozen=True)
class ReferenceSample:
    """One point of a reference path (NED): position (m), velocity (m/s), acceleration (m/s^2)."""

    t: float
    pos: Vec3
    vel: Vec3
    acc: Vec3


def example1(t: Any, d: Example1Data, ops: Any = MATH) -> ReferenceSample:
    """Eq. 21 and its integral from the origin."""
    ph = t / d.T_x - 0.5 * math.pi
    x = d.V_mean * t - d.V_amp * d.T_x * (ops.cos(ph) - math.cos(-0.5 * math.pi))
    vx = d.V_amp * ops.sin(ph) + d.V_mean
    ax = d.V_amp / d.T_x * ops.cos(ph)
    climbing = t <= d.t_climb
    z = ops.if_else(climbing, -d.climb_rate * t, -d.climb_rate * d.t_climb)
    vz = ops.if_else(climbing, -d.climb_rate, 0.0)
    return ReferenceSample(t, (x, 0.0, z), (vx, 0.0, vz), (ax, 0.0, 0.0))


def _lateral_terms(d: Example2Data) -> list[tuple[Any, tuple[tuple[Any, Any, Any], ...]]]:
    """Example 2's ``V_cy`` as sums of sines ``a sin(f t + p)``, piece by piece: ``[(start, terms)]``.

    ``V_cy = A(t) sin(w t + phi)``, ``w = pi / (t_2 - t_1)`` and ``phi`` such that ``V_cy``
    crosses zero upwards at ``t_1``.  ``A(t)`` rises as a half cosine from 0 at t = 0 to
    ``A_1`` at ``t_1``, then to ``A_2`` at ``t_2``, and stays there; its slope is zero at
    ``t_1`` and ``t_2``, so the lateral acceleration ``A w cos(w t + phi)`` has its extremes
    there: ``+A_1 w`` and ``-A_2 w``.  A half cosine ``c0 + c1 cos(W t + q)`` times the sine
    is three sines (product to sum), so position and acceleration stay in closed form.
    """
    w = math.pi / (d.t_2 - d.t_1)
    phi = -w * d.t_1
    pieces = []
    for start, end, a_from, a_to in ((0.0, d.t_1, 0.0, d.A_1), (d.t_1, d.t_2, d.A_1, d.A_2)):
        big_w = math.pi / (end - start)
        c0, c1, q = 0.5 * (a_from + a_to), -0.5 * (a_to - a_from), -big_w * start
        pieces.append((start, ((c0, w, phi), (0.5 * c1, w + big_w, phi + q), (0.5 * c1, w - big_w, phi - q))))
    pieces.append((d.t_2, ((d.A_2, w, phi),)))
    return pieces


def _sines(terms: tuple[tuple[Any, Any, Any], ...], t0: Any, t: Any, ops: Any = MATH) -> tuple[Any, Any, Any]:
    """Integral from ``t0``, value and derivative at ``t`` of a sum of ``a sin(f t + p)``."""
    y = v = acc = 0.0
    for a, f, p in terms:
        v += a * ops.sin(f * t + p)
        acc += a * f * ops.cos(f * t + p)
        flat = ops.fabs(f) < 1e-12  # a term of frequency 0 (w = W) integrates to a ramp
        y += ops.if_else(flat, a * ops.sin(p) * (t - t0),
                         -a / ops.if_else(flat, 1.0, f) * (ops.cos(f * t + p) - ops.cos(f * t0 + p)))
    return y, v, acc


def example2(t: Any, d: Example2Data, ops: Any = MATH) -> ReferenceSample:
    """The lateral manoeuvre (docs/readings.md, Example 2), from (0, 0, -altitude); see :func:`_lateral_terms`."""
    t_cap = (d.V_x_max - d.V_x0) / d.a_x
    accelerating = t <= t_cap
    x = ops.if_else(accelerating, d.V_x0 * t + 0.5 * d.a_x * t * t,
                    d.V_x0 * t_cap + 0.5 * d.a_x * t_cap * t_cap + d.V_x_max * (t - t_cap))
    vx = ops.if_else(accelerating, d.V_x0 + d.a_x * t, d.V_x_max)
    ax = ops.if_else(accelerating, d.a_x, 0.0)
    # each piece from its start, on the lateral position where the pieces before it ended;
    # the last piece that has begun is the answer
    pieces = _lateral_terms(d)
    y0: Any = 0.0
    lateral = []
    for k, (start, terms) in enumerate(pieces):
        dy, vy, ay = _sines(terms, start, t, ops)
        lateral.append((y0 + dy, vy, ay))
        if k + 1 < len(pieces):
            y0 = y0 + _sines(terms, start, pieces[k + 1][0], ops)[0]
    y, vy, ay = lateral[-1]
    for k in reversed(range(len(pieces) - 1)):
        now = t <= pieces[k + 1][0]
        y, vy, ay = (ops.if_else(now, a, b) for a, b in zip(lateral[k], (y, vy, ay), strict=True))
    return ReferenceSample(t, (x, y, -d.altitude), (vx, vy, 0.0), (ax, ay, 0.0))


def hover(t: Any, d: HoverData) -> ReferenceSample:
    """At rest at (0, 0, -altitude)."""
    return ReferenceSample(t, (0.0, 0.0, -d.altitude), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


# --------------------------------------------------------------------------- disturbance, events
class Eq22Disturbance:
    """Eq. 22 body-axis disturbance force with seeded, 3-s zero-order-held U ~ Uniform[0, 1]."""

    def __init__(self, d: DisturbanceData, seed: int) -> None:
        self.d = d
        self.seed = int(seed)

    def hold_index(self, t: float) -> int:
        """Index k of the hold interval [k hold, (k + 1) hold) containing t (s)."""
        return int(hold_index(t, self.d))

    def factors(self, t: float) -> Vec3:
        """The held (U_x, U_y, U_z) in [0, 1) at time t (s)."""
        k = self.hold_index(t)
        return (uniform(self.seed, 3 * k), uniform(self.seed, 3 * k + 1), uniform(self.seed, 3 * k + 2))

    def force(self, t: float) -> Vec3:
        """(F_xd, F_yd, F_zd) in N, body FRD axes."""
        return eq22_force(t, self.factors(t), self.d)


def hold_index(t: Any, d: DisturbanceData, ops: Any = MATH) -> Any:
    """Index k (a whole number) of the hold interval [k hold, (k + 1) hold) containing t (s)."""
    return ops.fmax(0.0, ops.floor(t / d.hold + 1e-9))


def eq22_force(t: Any, u: tuple[Any, Any, Any], d: DisturbanceData, ops: Any = MATH) -> tuple[Any, Any, Any]:
    """Eq. 22: (F_xd, F_yd, F_zd) in N, body FRD axes, with the held factors ``u``."""
    s = ops.sin(d.omega * t)
    return (d.amp_x * u[0] * s, d.amp_y * u[1] * s, d.amp_z * u[2] * s)


@dataclass(frozen=True)
class FanSchedule:
    """Lift fan off for ``t_off <= t < t_on`` (s) when ``enabled``."""

    enabled: bool
    t_off: float
    t_on: float

    def fan_on(self, t: float) -> bool:
        return bool(fan_on(t, self.enabled, self.t_off, self.t_on))

    def event_times(self) -> tuple[float, ...]:
        """Times (s) at which ``fan_on`` changes."""
        return (self.t_off, self.t_on) if self.enabled and self.t_on > self.t_off else ()


# --------------------------------------------------------------------------- the scenario
class Scenario:
    """A reference path, a disturbance and the fan schedule, chosen by parameters.

    Parameters
    ----------
    scenario : 1 = Example 1 (Eq. 21), 2 = Example 2, 3 = hover hold.
    disturbance_on : add the Eq. 22 disturbance.
    seed : seed of the disturbance's random factors.
    fan_schedule : switch the lift fan off from ``fan.t_off`` to ``fan.t_on`` (strategy 2).
    data : scenario numbers (default ``data/scenario.toml``).
    """

    def __init__(self, scenario: int = EXAMPLE_1, disturbance_on: bool = False, seed: int = 1,
                 fan_schedule: bool = False, data: ScenarioData | None = None) -> None:
        if scenario not in SCENARIO_NAMES:
            raise ParameterError(f"scenario = {scenario} is not one of {sorted(SCENARIO_NAMES)}")
        self.scenario = int(scenario)
        self.data = data if data is not None else default_scenario_data()
        self.disturbance_on = bool(disturbance_on)
        self.disturbance = Eq22Disturbance(self.data.disturbance, seed)
        self.fan = FanSchedule(bool(fan_schedule), self.data.fan.t_off, self.data.fan.t_on)

    @property
    def name(self) -> str:
        return SCENARIO_NAMES[self.scenario]

    @property
    def duration(self) -> float:
        """Length of the run (s)."""
        d = self.data
        return {EXAMPLE_1: d.example1.duration, EXAMPLE_2: d.example2.duration,
                HOVER_HOLD: d.hover.duration}[self.scenario]

    def reference(self, t: float) -> ReferenceSample:
        """The reference path at time t (s)."""
        if not math.isfinite(t):
            raise ParameterError(f"scenario time t = {t} is not finite")
        return reference(t, self.scenario, self.data)

    def disturbance_force(self, t: float) -> Vec3:
        """(F_xd, F_yd, F_zd) in N, body axes; zero when the disturbance is off."""
        return self.disturbance.force(t) if self.disturbance_on else (0.0, 0.0, 0.0)

    def outputs(self, t: float) -> dict[str, float]:
        """Every output of ``signals.SCENARIO_OUTPUTS`` at time t (s); ``fan_on`` as 0.0 / 1.0."""
        if not math.isfinite(t):
            raise ParameterError(f"scenario time t = {t} is not finite")
        u = self.disturbance.factors(t)
        values = scenario_outputs(t, u, self.scenario, self.disturbance_on, self.fan.enabled, self.data)
        return dict(zip(OUTPUT_NAMES, (float(v) for v in values), strict=True))


OUTPUT_NAMES = ("x_c", "y_c", "z_c", "vx_c", "vy_c", "vz_c", "ax_c", "ay_c", "az_c", "fan_on",
                "F_xd", "F_yd", "F_zd")
"""The scenario's outputs, in the order of ``signals.SCENARIO_OUTPUTS``."""


def fan_on(t: Any, enabled: Any, t_off: Any, t_on: Any, ops: Any = MATH) -> Any:
    """1 where the lift fan may run at time t (s), 0 inside ``[t_off, t_on)`` when the schedule is enabled."""
    off = ops.if_else(t >= t_off, ops.if_else(t < t_on, 1.0, 0.0), 0.0)
    return ops.if_else(enabled, 1.0 - off, 1.0)


def reference(t: Any, scenario: Any, data: ScenarioData, ops: Any = MATH) -> ReferenceSample:
    """The reference path ``scenario`` (1, 2 or 3) at time t (s, times before 0 read as 0)."""
    t = ops.fmax(t, 0.0)
    if ops is MATH:  # floats: the one path asked for
        path = {EXAMPLE_1: lambda: example1(t, data.example1), EXAMPLE_2: lambda: example2(t, data.example2)}
        return path.get(int(scenario), lambda: hover(t, data.hover))()
    one, two, three = example1(t, data.example1, ops), example2(t, data.example2, ops), hover(t, data.hover)

    def pick(a: tuple[Any, ...], b: tuple[Any, ...], c: tuple[Any, ...]) -> tuple[Any, ...]:
        return tuple(ops.if_else(scenario == EXAMPLE_1, x, ops.if_else(scenario == EXAMPLE_2, y, z))
                     for x, y, z in zip(a, b, c, strict=True))

    return ReferenceSample(t, pick(one.pos, two.pos, three.pos), pick(one.vel, two.vel, three.vel),  # type: ignore[arg-type]
                           pick(one.acc, two.acc, three.acc))


def scenario_outputs(t: Any, u: tuple[Any, Any, Any], scenario: Any, disturbance_on: Any, fan_schedule: Any,
                     data: ScenarioData, ops: Any = MATH) -> list[Any]:
    """The outputs of :data:`OUTPUT_NAMES` at time t (s), with the disturbance's held factors ``u``.

    The native Scenario evaluates this very function, compiled from CasADi symbols; only the
    factors ``u`` come from outside (the seeded draws of :mod:`.splitmix64`, at :func:`hold_index`).
    """
    r = reference(t, scenario, data, ops)
    F = eq22_force(t, u, data.disturbance, ops)
    F = tuple(ops.if_else(disturbance_on, f, 0.0) for f in F)
    return [*r.pos, *r.vel, *r.acc, fan_on(t, fan_schedule, data.fan.t_off, data.fan.t_on, ops), *F]


__all__ = [
    "EXAMPLE_1", "EXAMPLE_2", "HOVER_HOLD", "SCENARIO_NAMES", "ScenarioData", "default_scenario_data",
    "scenario_param_table", "ReferenceSample", "example1", "example2", "hover", "Eq22Disturbance",
    "FanSchedule", "Scenario", "OUTPUT_NAMES", "fan_on", "hold_index", "eq22_force", "reference",
    "scenario_outputs",
]


def symbolic_data(sym: Any) -> tuple[ScenarioData, list[Any]]:
    """A ScenarioData of symbols ``sym(flat_name)``, and the symbols in :func:`scenario_param_table` order."""
    made = {p.name: sym(p.name) for p in scenario_param_table()}
    groups = {g: t(**{f: made[f"{g}.{f}"] for f in t.__dataclass_fields__}) for g, t in _GROUPS.items()}
    return ScenarioData(**groups), [made[p.name] for p in scenario_param_table()]


def scenario_functions() -> tuple[Any, Any]:
    """The scenario's laws as CasADi functions, for the native Scenario's generated C.

    ``scenario_step(t, u[3], choice[3], data) -> (y[13], k)``: :func:`scenario_outputs` with
    ``choice = (scenario, disturbance_on, fan_schedule)``, and the :func:`hold_index` whose
    draws ``u`` are at time t; ``scenario_checks(data) -> violated``: :func:`data_checks`.
    ``data`` is in :func:`scenario_param_table` order.
    """
    import casadi as ca

    from .ops import casadi_ops, checks_function

    ops = casadi_ops()
    data, syms = symbolic_data(ca.SX.sym)
    T, U, C = ca.SX.sym("t"), ca.SX.sym("u", 3), ca.SX.sym("choice", 3)
    P = ca.vertcat(*syms)
    y = scenario_outputs(T, (U[0], U[1], U[2]), C[0], C[1], C[2], data, ops)
    k = hold_index(T, data.disturbance, ops)
    step = ca.Function("scenario_step", [T, U, C, P], [ca.vertcat(*y), k], ["t", "u", "choice", "data"], ["y", "k"])
    return step, checks_function("scenario_checks", data_checks(data), syms)
