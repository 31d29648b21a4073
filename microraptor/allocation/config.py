"""Allocation tuning data: ``data/allocation.toml`` loaded into frozen records.

Angles are converted to rad on load.  A strategy is a set of judgement matrices
per flight task; the expert system (:mod:`.ahp`) blends them from the flight
state.  Nothing else in the allocation package holds tuning numbers.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, fields, replace
from functools import lru_cache
from importlib import resources
from typing import Any

from ..data_tables import Check, refuse_violated
from ..errors import ParameterError

TASKS = ("vertical_takeoff", "hover", "transition", "cruise", "lateral_manoeuvre")
STAGE1_MATRICES = ("group", "S1", "S2", "S3")
STAGE2_MATRICES = ("stage2_group", "thrusts", "deflections")
_DEG = math.pi / 180.0

Matrix = tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class VariableRange:
    """Self-correction range of one optimisation variable (SI: rad or N)."""

    name: str
    lo: float
    hi: float
    group: int
    index: int


@dataclass(frozen=True)
class TaskMatrices:
    """Judgement matrices of one flight task (inverted AHP scale, see docs/readings.md)."""

    group: Matrix
    S1: Matrix
    S2: Matrix
    S3: Matrix
    stage2_group: Matrix
    thrusts: Matrix
    deflections: Matrix

    @property
    def stage1(self) -> tuple[Matrix, tuple[Matrix, Matrix, Matrix]]:
        return self.group, (self.S1, self.S2, self.S3)

    @property
    def stage2(self) -> tuple[Matrix, tuple[Matrix, Matrix]]:
        return self.stage2_group, (self.thrusts, self.deflections)


@dataclass(frozen=True)
class Strategy:
    """A weight strategy: one :class:`TaskMatrices` per flight task (order of :data:`TASKS`)."""

    name: str
    tasks: tuple[TaskMatrices, ...]

    def task(self, name: str) -> TaskMatrices:
        return self.tasks[TASKS.index(name)]


@dataclass(frozen=True)
class ExpertRules:
    """Thresholds of the flight-task memberships (m/s, rad, m/s^2)."""

    V_hover: tuple[float, float]
    V_cruise: tuple[float, float]
    gamma_climb: tuple[float, float]
    a_lateral: tuple[float, float]


@dataclass(frozen=True)
class SelfCorrection:
    factor: float
    cap: float
    tau: float


@dataclass(frozen=True)
class Stage1Config:
    correction: tuple[float, float, float]
    alpha_balance: str
    alpha_bounds: tuple[float, float]
    beta_bounds: tuple[float, float]
    mu_bounds: tuple[float, float]
    ranges: tuple[VariableRange, ...]
    pitch_limit: float = math.radians(85.0)
    # Largest change of alpha_c, beta_c, mu_c per second (rad/s).
    angle_rate: tuple[float, float, float] = (math.inf, math.inf, math.inf)
    # 1: the S1 change term and the rate window of alpha refer to the pitch attitude
    # gamma_k + alpha (alpha_0 shifted by the frame's change of gamma_k); 0: to alpha itself.
    pitch_referenced: float = 0.0
    # Usable nozzle-up and vane angles (rad) of the stage-1 thrust coupling: with the engines
    # within [delta_min, nozzle] and the fan vane within +-vane, Tz <= Tx tan(nozzle) and
    # |Ty| <= tan(vane) (W - vane_lift_floor), W the fan's lift (Eq. 14: the engines push down only
    # as much as they push forward, the fan pushes sideways only as much as it lifts).  pi/2 for
    # either leaves that bound out.
    coupling_angles: tuple[float, float] = (math.pi / 2, math.pi / 2)
    # Exact L1 penalty (per N) on the elastic slacks of Eq. 2: the missed force of an
    # unattainable demand; zero slack whenever the demand is attainable (larger than the multipliers).
    w_slack: float = 1.0
    # k >= 1: the vane's side force is limited to 1 / k of what the engines' forward thrust holds in
    # yaw, k d_xf |Ty| <= d_yt Tx (the rest is left for the moments); 0: no such bound.
    yaw_balance: float = 0.0
    # Yaw reserve (rad): stage 1 keeps Tx >= q S b |Cn_beta| beta / d_yt, the forward thrust whose
    # differential holds this much sideslip against the airframe's directional moment; 0: none.
    yaw_reserve_beta: float = 0.0
    # Thrust (N) each engine keeps free of stage 1's plan, for the differential the moments need.
    engine_reserve: float = 0.0
    # Fan lift (N) the vane's side force leaves out: stage 1 asks |Ty| <= tan(vane) (W - floor).
    vane_lift_floor: float = 0.0


@dataclass(frozen=True)
class Stage2Config:
    correction: tuple[float, float]
    w_slack: float
    moment_priority: float
    fan_on_threshold: float
    fan_off_threshold: float
    gain_eps: float
    rescue_backend: str
    ranges: tuple[VariableRange, ...]
    # Weight of the nozzle-pairing term (delta_L - delta_R)^2, relative to the nozzle weights, at
    # low thrust; it falls as 1 / (1 + (T / nozzle_pairing_thrust)^2) with the mean engine thrust T.
    nozzle_pairing: float = 0.0
    nozzle_pairing_thrust: float = 8.0
    # Time (s) the fan model stays on once the allocation has engaged it (the engines alone missed
    # their demand), while the fan's thrust builds up from rest; 0: only the thresholds switch it.
    fan_engage_hold: float = 0.0
    # Least fan thrust (N) of the Eq. 14 model: at zero thrust the fan's columns of the Eq. 14
    # Jacobian vanish with the vane's, and the SQP stalls there; below ``fan_off_threshold``,
    # so a fan the allocation leaves at this floor still switches to Eq. 15.
    fan_floor: float = 0.0


@dataclass(frozen=True)
class AllocationConfig:
    """All allocation tuning data (SI)."""

    data_version: str
    default_strategy: str
    stage1: Stage1Config
    stage2: Stage2Config
    self_correction: SelfCorrection
    expert: ExpertRules
    casadi_options: Mapping[str, Any]
    slsqp_options: Mapping[str, Any]
    strategies: Mapping[str, Strategy]

    def strategy(self, name: str | None = None) -> Strategy:
        key = name or self.default_strategy
        if key not in self.strategies:
            raise ParameterError(f"unknown allocation strategy '{key}' (have {sorted(self.strategies)})")
        return self.strategies[key]


def _matrix(value: Any, where: str, n: int) -> Matrix:
    try:
        rows = tuple(tuple(float(v) for v in row) for row in value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{where}: not a matrix of numbers") from exc
    if len(rows) != n or any(len(r) != n for r in rows):
        raise ParameterError(f"{where}: expected a {n}x{n} matrix")
    for i, row in enumerate(rows):
        for j, v in enumerate(row):
            if not (math.isfinite(v) and v > 0.0):
                raise ParameterError(f"{where}[{i}][{j}] = {v}: judgements must be positive")
            if abs(v * rows[j][i] - 1.0) > 1e-6:
                raise ParameterError(f"{where}: a[{i}][{j}] a[{j}][{i}] != 1 (not reciprocal)")
    return rows


def _ranges(table: Mapping[str, Any]) -> tuple[VariableRange, ...]:
    out = []
    for name, e in table.items():
        scale = _DEG if e.get("unit") == "deg" else 1.0
        lo, hi = float(e["lo"]) * scale, float(e["hi"]) * scale
        if not lo < hi:
            raise ParameterError(f"range of '{name}': lo must be below hi")
        out.append(VariableRange(name, lo, hi, int(e["group"]), int(e["index"])))
    return tuple(out)


def _pair(v: Any, scale: float = 1.0) -> tuple[float, float]:
    a, b = (float(x) * scale for x in v)
    if not a <= b:
        raise ParameterError(f"threshold pair {v}: first must not exceed second")
    return (a, b)


def _strategy(name: str, doc: Mapping[str, Any]) -> Strategy:
    if "default" not in doc:
        raise ParameterError(f"strategy '{name}' has no default task")
    for key in doc:
        if key != "default" and key not in TASKS:
            raise ParameterError(f"strategy '{name}': unknown task '{key}'")
    tasks = []
    for task in TASKS:
        merged = dict(doc["default"])
        merged.update(doc.get(task, {}))
        kw = {}
        for key in STAGE1_MATRICES + STAGE2_MATRICES:
            if key not in merged:
                raise ParameterError(f"strategy '{name}' task '{task}': matrix '{key}' missing")
            n = 2 if key == "stage2_group" else 3
            kw[key] = _matrix(merged[key], f"strategies.{name}.{task}.{key}", n)
        tasks.append(TaskMatrices(**kw))
    return Strategy(name, tuple(tasks))


# --------------------------------------------------------------------------- tunables
@dataclass(frozen=True)
class Tunable:
    """One tunable value: its flat name (FMU parameter, SSV), the field that holds it, how the TOML writes it.

    The flat name, the TOML reading and the flat editing of every tunable follow from this one
    entry; a field that is a tuple has one entry an element (``index``), in the TOML one list.
    """

    flat: str
    record: str  # "stage1", "stage2", "self_correction" or "expert"
    field: str
    index: int | None  # the element of a tuple field, or None
    unit: str  # SI unit of the flat value
    description: str
    toml: str = ""  # its key in the record's TOML table when not the field's name
    scale: float = 1.0  # TOML value -> SI (deg -> rad)
    switch: bool = False  # 1.0 or 0.0: a TOML boolean; a flat value above 0.5 is on


def _t(flat: str, field: str, index: int | None, unit: str, description: str, **kw: Any) -> Tunable:
    return Tunable(flat, flat.split(".", 1)[0], field, index, unit, description, **kw)


_DEG_KW = {"scale": _DEG}
TUNABLES: tuple[Tunable, ...] = (
    _t("stage1.pitch_limit", "pitch_limit", None, "rad",
       "largest commanded pitch attitude |gamma_k + alpha_c| of stage 1", toml="pitch_limit_deg", **_DEG_KW),
    *(_t(f"stage1.rate.{n}", "angle_rate", i, "rad/s", f"largest rate of the commanded {n}_c of stage 1",
         toml="angle_rate_deg_s", **_DEG_KW) for i, n in enumerate(("alpha", "beta", "mu"))),
    _t("stage1.pitch_referenced", "pitch_referenced", None, "1",
       "1: stage 1's change term and alpha rate window refer to the pitch attitude", switch=True),
    *(_t(f"stage1.coupling.{n}", "coupling_angles", i, "rad",
         f"usable {n} angle of the stage-1 thrust coupling (pi/2: no bound)", toml="coupling_angles_deg", **_DEG_KW)
      for i, n in enumerate(("nozzle", "vane"))),
    _t("stage1.w_slack", "w_slack", None, "1", "exact-penalty weight (per N) of the elastic Eq. 2 slacks of stage 1"),
    _t("stage1.yaw_reserve_beta", "yaw_reserve_beta", None, "rad",
       "sideslip the engines' forward-thrust reserve holds in yaw (0: no reserve)", toml="yaw_reserve_beta_deg",
       **_DEG_KW),
    _t("stage1.engine_reserve", "engine_reserve", None, "N",
       "thrust each engine keeps free of stage 1's plan, for the moments"),
    _t("stage1.vane_lift_floor", "vane_lift_floor", None, "N",
       "fan lift the vane's side force leaves out in stage 1's vane bound"),
    _t("stage1.yaw_balance", "yaw_balance", None, "1",
       "vane side force within 1 / yaw_balance of the engines' yaw balance, d_xf |Ty| <= d_yt Tx (0: none)"),
    *(_t(f"stage1.correction.S{i + 1}", "correction", i, "1", f"Eq. 11 correction factor of group S{i + 1}")
      for i in range(3)),
    *(_t(f"stage2.correction.{g}", "correction", i, "1", f"stage-2 correction factor of group {i + 1}")
      for i, g in enumerate(("thrusts", "deflections"))),
    _t("self_correction.factor", "factor", None, "1", "judgement step when out of range"),
    _t("self_correction.cap", "cap", None, "1", "largest correction against the nominal"),
    _t("self_correction.tau", "tau", None, "s", "relaxation time constant"),
    *(_t(f"expert.{key}.{end}", key, i, unit, f"expert-system ramp {key}, {word}", toml=toml or key,
         scale=scale)
      for key, unit, toml, scale in (("V_hover", "m/s", "", 1.0), ("V_cruise", "m/s", "", 1.0),
                                     ("gamma_climb", "rad", "gamma_climb_deg", _DEG), ("a_lateral", "m/s2", "", 1.0))
      for i, (end, word) in enumerate((("lo", "start"), ("hi", "end")))),
    _t("stage2.w_slack", "w_slack", None, "1", "exact-penalty weight of the elastic slacks"),
    _t("stage2.moment_priority", "moment_priority", None, "1",
       "price of a moment slack (per N m) over a force slack (per N)"),
    _t("stage2.fan_on_threshold", "fan_on_threshold", None, "N", "fan model on above this thrust"),
    _t("stage2.fan_off_threshold", "fan_off_threshold", None, "N", "fan model off below this"),
    _t("stage2.fan_engage_hold", "fan_engage_hold", None, "s",
       "fan model held on this long once the engines alone missed their demand"),
    _t("stage2.fan_floor", "fan_floor", None, "N", "least fan thrust of the fan-on (Eq. 14) model"),
    _t("stage2.gain_eps", "gain_eps", None, "N.m", "Eq. 20 regularisation near V = 0 (per rad)"),
    _t("stage2.nozzle_pairing", "nozzle_pairing", None, "1",
       "weight of (delta_L - delta_R)^2 over the nozzle weights (0: Eq. 18 alone)"),
    _t("stage2.nozzle_pairing_thrust", "nozzle_pairing_thrust", None, "N",
       "mean engine thrust at which the pairing weight has halved"),
)
"""Every tunable value but the judgement matrices and the self-correction ranges, which the data names."""

_RECORDS: dict[str, type] = {"stage1": Stage1Config, "stage2": Stage2Config,
                             "self_correction": SelfCorrection, "expert": ExpertRules}


def _fields_of(record: str) -> dict[str, list[Tunable]]:
    """The tunables of ``record``, by field, in table order."""
    out: dict[str, list[Tunable]] = {}
    for tn in TUNABLES:
        if tn.record == record:
            out.setdefault(tn.field, []).append(tn)
    return out


def _read_tunables(doc: Mapping[str, Any], record: str) -> dict[str, Any]:
    """The tunable fields of ``record`` from its TOML table; a key left out takes the field's default."""
    defaults = {f.name: f.default for f in fields(_RECORDS[record])}
    out: dict[str, Any] = {}
    for name, group in _fields_of(record).items():
        first = group[0]
        key = first.toml or name
        if key not in doc[record]:
            if defaults[name] is MISSING:
                raise KeyError(f"{record}.{key}")
            out[name] = defaults[name]
            continue
        raw = doc[record][key]
        if first.index is not None and not (isinstance(raw, list) and len(raw) == len(group)):
            raise ParameterError(f"allocation data: {record}.{key} needs a list of {len(group)} values")
        values = [raw] if first.index is None else raw
        try:
            si = [(1.0 if bool(v) else 0.0) if tn.switch else float(v) * tn.scale
                  for tn, v in zip(group, values, strict=True)]
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"allocation data: {record}.{key}: {raw!r} is not a number") from exc
        out[name] = si[0] if first.index is None else tuple(si)
    return out


def config_from_dict(doc: Mapping[str, Any]) -> AllocationConfig:
    """Build the records from a parsed TOML document (raises :class:`ParameterError`)."""
    try:
        s1, s2 = doc["stage1"], doc["stage2"]
        stage1 = Stage1Config(
            alpha_balance=str(s1["alpha_balance"]),
            alpha_bounds=_pair(s1["alpha_bounds_deg"], _DEG),
            beta_bounds=_pair(s1["beta_bounds_deg"], _DEG),
            mu_bounds=_pair(s1["mu_bounds_deg"], _DEG),
            ranges=_ranges(s1["ranges"]),
            **_read_tunables(doc, "stage1"),
        )
        stage2 = Stage2Config(rescue_backend=str(s2.get("rescue_backend", "")), ranges=_ranges(s2["ranges"]),
                              **_read_tunables(doc, "stage2"))
        cfg = AllocationConfig(
            data_version=str(doc["meta"]["data_version"]),
            default_strategy=str(doc["meta"]["default_strategy"]),
            stage1=stage1,
            stage2=stage2,
            self_correction=SelfCorrection(**_read_tunables(doc, "self_correction")),
            expert=ExpertRules(**_read_tunables(doc, "expert")),
            casadi_options=dict(doc["solver"]["casadi"]),
            slsqp_options=dict(doc["solver"]["slsqp"]),
            strategies={k: _strategy(k, v) for k, v in doc["strategies"].items()},
        )
    except KeyError as exc:
        raise ParameterError(f"allocation data: entry {exc} missing") from exc
    _validate(cfg)
    return cfg


RESCUES = ("", "convexified", "casadi", "slsqp")
"""The stage-2 rescues: none, the convexified CasADi solver, either back end (the one not in use)."""


def allocation_checks(cfg: AllocationConfig, strategy: str | None = None) -> list[Check]:
    """The conditions the allocation data must meet (:data:`~..data_tables.Check`), in checking order.

    Built from floats or CasADi symbols alike (:func:`config_of_flat`), so the native
    allocator refuses the same data with the same words; a sum of conditions is their "or".
    """
    stage1, stage2, sc, ex = cfg.stage1, cfg.stage2, cfg.self_correction, cfg.expert
    checks: list[Check] = []
    for task, tm in zip(TASKS, cfg.strategy(strategy).tasks, strict=True):
        for key in STAGE1_MATRICES + STAGE2_MATRICES:
            for i, j, v in _upper(getattr(tm, key)):
                checks.append((v <= 0.0, f"judgement strategy.{task}.{key}.a{i + 1}{j + 1} must be positive", None))
    for stage, ranges in (("stage1", stage1.ranges), ("stage2", stage2.ranges)):
        checks += [(r.lo >= r.hi, f"{stage}.range.{r.name}: lo must be below hi", None) for r in ranges]
    not_positive = 0.0
    for c in stage1.correction + stage2.correction:
        not_positive = not_positive + (c <= 0.0)
    pi2 = math.pi / 2
    checks += [
        (not_positive, "allocation data: correction factors must be positive", None),
        (stage1.w_slack <= 0.0, "stage1: w_slack must be positive", None),
        ((stage2.w_slack <= 0.0) + (stage2.gain_eps <= 0.0), "stage2: w_slack and gain_eps must be positive", None),
        ((stage2.nozzle_pairing < 0.0) + (stage2.nozzle_pairing_thrust <= 0.0),
         "stage2: nozzle_pairing must be >= 0 and nozzle_pairing_thrust > 0 N", None),
        ((stage1.yaw_reserve_beta < 0.0) + (stage1.yaw_reserve_beta >= pi2),
         "stage1: yaw_reserve_beta must lie in [0, 90) deg", None),
        (sum_of(r <= 0.0 for r in stage1.angle_rate),
         "stage1.angle_rate: need three positive rates (alpha, beta, mu)", None),
        (sum_of((a <= 0.0) + (a > pi2) for a in stage1.coupling_angles),
         "stage1.coupling_angles: need two angles in (0, 90] deg", None),
        ((stage1.yaw_balance != 0.0) * ((stage1.yaw_balance < 1.0) + (stage1.yaw_balance == math.inf)),
         "stage1.yaw_balance must be 0 (no bound) or a finite factor >= 1", None),
        (stage1.vane_lift_floor < 0.0, "stage1.vane_lift_floor must be a finite thrust >= 0 N", None),
        (stage1.engine_reserve < 0.0, "stage1.engine_reserve must be a finite thrust >= 0 N", None),
        ((stage2.fan_off_threshold < 0.0) + (stage2.fan_off_threshold > stage2.fan_on_threshold),
         "stage2: need 0 <= fan_off_threshold <= fan_on_threshold", None),
        ((stage2.fan_floor < 0.0) + (stage2.fan_floor >= stage2.fan_off_threshold)
         - (stage2.fan_floor == 0.0) * (stage2.fan_off_threshold == 0.0),
         "stage2: need 0 <= fan_floor < fan_off_threshold (or both 0)", None),
        (stage2.fan_engage_hold < 0.0, "stage2.fan_engage_hold must be a finite time >= 0 s", None),
        ((sc.factor < 1.0) + (sc.cap < 1.0) + (sc.tau <= 0.0), "self_correction: need factor >= 1, cap >= 1, tau > 0",
         None),
    ]
    for key in ("V_hover", "V_cruise", "gamma_climb", "a_lateral"):
        lo, hi = getattr(ex, key)
        checks.append((lo > hi, f"expert.{key}: the ramp's start exceeds its end", None))
    checks.append((ex.V_hover[1] > ex.V_cruise[0], "expert: V_hover must end before V_cruise begins", None))
    return checks


def sum_of(values: Any) -> Any:
    """The sum of conditions (floats: a count; symbols: an expression), the "or" of :func:`allocation_checks`."""
    total: Any = 0.0
    for v in values:
        total = total + v
    return total


def _validate(cfg: AllocationConfig) -> None:
    if cfg.stage2.rescue_backend not in RESCUES:
        raise ParameterError(f"stage2.rescue_backend = '{cfg.stage2.rescue_backend}': expected one of {RESCUES}")
    if cfg.stage1.alpha_balance not in ("minus_gamma", "zero"):
        raise ParameterError("stage1.alpha_balance must be 'minus_gamma' or 'zero'")
    cfg.strategy(None)
    finite = [*cfg.stage1.correction, *cfg.stage2.correction, cfg.stage1.w_slack, cfg.stage2.w_slack,
              cfg.stage2.nozzle_pairing, cfg.stage2.nozzle_pairing_thrust, cfg.stage1.yaw_reserve_beta,
              cfg.stage1.vane_lift_floor, cfg.stage1.engine_reserve, cfg.stage2.fan_engage_hold]
    if not all(math.isfinite(v) for v in finite):
        raise ParameterError("allocation data: a tuning value is not finite")
    refuse_violated(allocation_checks(cfg), {})


@lru_cache(maxsize=1)
def default_config() -> AllocationConfig:
    """The allocation data of ``microraptor/data/allocation.toml``."""
    core = __package__.rsplit(".", 1)[0]  # this copy of the core, whatever its package is named
    text = resources.files(core).joinpath("data/allocation.toml").read_text("utf-8")
    return config_from_dict(tomllib.loads(text))


# --------------------------------------------------------------------------- flat names
@dataclass(frozen=True)
class FlatParam:
    """One tunable allocation value under a flat name (SI value and unit)."""

    name: str
    value: float
    unit: str
    description: str


def _upper(m: Matrix) -> list[tuple[int, int, float]]:
    n = len(m)
    return [(i, j, m[i][j]) for i in range(n) for j in range(i + 1, n)]


def _range_unit(name: str) -> str:
    return "N" if name.startswith("T") else "rad"


def flat_table(cfg: AllocationConfig, strategy: str | None = None) -> tuple[FlatParam, ...]:
    """Every tunable value of ``cfg`` (with the judgement matrices of ``strategy``) under a flat name.

    Judgement matrices are reciprocal, so only their upper triangle is listed:
    ``strategy.<task>.<matrix>.a<i><j>`` (1-based) sets a_ij and 1 / a_ij.  Then the
    :data:`TUNABLES`, then the self-correction ranges ``<stage>.range.<variable>.<lo|hi>``.
    """
    s = cfg.strategy(strategy)
    out: list[FlatParam] = []
    for task, tm in zip(TASKS, s.tasks, strict=True):
        for key in STAGE1_MATRICES + STAGE2_MATRICES:
            for i, j, v in _upper(getattr(tm, key)):
                out.append(FlatParam(f"strategy.{task}.{key}.a{i + 1}{j + 1}", v, "1",
                                     f"judgement a{i + 1}{j + 1} of {key}, task {task} (inverted AHP scale)"))
    for tn in TUNABLES:
        v = getattr(getattr(cfg, tn.record), tn.field)
        out.append(FlatParam(tn.flat, v if tn.index is None else v[tn.index], tn.unit, tn.description))
    for stage, ranges in (("stage1", cfg.stage1.ranges), ("stage2", cfg.stage2.ranges)):
        for vr in ranges:
            u = _range_unit(vr.name)
            for end, v in (("lo", vr.lo), ("hi", vr.hi)):
                out.append(FlatParam(f"{stage}.range.{vr.name}.{end}", v, u,
                                     f"self-correction range of {vr.name} ({end})"))
    return tuple(out)


def config_of_flat(cfg: AllocationConfig, value: Callable[[str], Any], strategy: str | None = None,
                   name: str = "custom") -> AllocationConfig:
    """``cfg`` with each value of :func:`flat_table` (``strategy``'s matrices) replaced by ``value(flat name)``:
    floats, or CasADi symbols for the allocation cycle's graphs; no check (:func:`config_with_flat` checks).

    Judgement matrices are rebuilt from their upper triangles (``a_ji = 1 / a_ij``); the other data
    (bounds, range names) stay. The result's default strategy is the new one, called ``name``.
    """
    def matrix(task: str, key: str, n: int) -> tuple[tuple[Any, ...], ...]:
        a: list[list[Any]] = [[1.0] * n for _ in range(n)]
        for i in range(n):
            for j in range(i + 1, n):
                x = value(f"strategy.{task}.{key}.a{i + 1}{j + 1}")
                a[i][j], a[j][i] = x, 1.0 / x
        return tuple(tuple(r) for r in a)

    tasks = tuple(TaskMatrices(**{k: matrix(t, k, len(getattr(tm, k))) for k in STAGE1_MATRICES + STAGE2_MATRICES})
                  for t, tm in zip(TASKS, cfg.strategy(strategy).tasks, strict=True))

    def ranges(stage: str, rs: tuple[VariableRange, ...]) -> tuple[VariableRange, ...]:
        return tuple(replace(r, lo=value(f"{stage}.range.{r.name}.lo"), hi=value(f"{stage}.range.{r.name}.hi"))
                     for r in rs)

    def tuned(record: str) -> Any:
        changes: dict[str, Any] = {}
        for field_name, group in _fields_of(record).items():
            vals = [value(tn.flat) for tn in group]
            changes[field_name] = vals[0] if group[0].index is None else tuple(vals)
        return replace(getattr(cfg, record), **changes)

    return replace(cfg, default_strategy=name,
                   stage1=replace(tuned("stage1"), ranges=ranges("stage1", cfg.stage1.ranges)),
                   stage2=replace(tuned("stage2"), ranges=ranges("stage2", cfg.stage2.ranges)),
                   self_correction=tuned("self_correction"), expert=tuned("expert"),
                   strategies={**cfg.strategies, name: Strategy(name, tasks)})


def config_with_flat(cfg: AllocationConfig, values: Mapping[str, float], strategy: str | None = None,
                     name: str = "custom") -> AllocationConfig:
    """``cfg`` with the flat values applied (:func:`config_of_flat`), checked; the judgement matrices start
    from ``strategy``.  A name of no flat value, or a value not finite, is refused."""
    table = flat_table(cfg, strategy)
    for k in values:
        if k not in {p.name for p in table}:
            raise ParameterError(f"unknown allocation parameter '{k}'")
    flat: dict[str, float] = {}
    for p in table:
        v = float(values.get(p.name, p.value))
        if not math.isfinite(v):
            raise ParameterError(f"allocation parameter '{p.name}' = {v} is not finite")
        flat[p.name] = v
    for tn in TUNABLES:
        if tn.switch:
            flat[tn.flat] = 1.0 if flat[tn.flat] > 0.5 else 0.0
    judgements = [(v, k) for k, v in flat.items() if k.startswith("strategy.")]
    refuse_violated([(v <= 0.0, f"judgement {k} must be positive", None) for v, k in judgements], flat)  # before 1 / a
    new = config_of_flat(cfg, flat.__getitem__, strategy, name)
    _validate(new)
    return new


__all__ = [
    "TASKS", "VariableRange", "TaskMatrices", "Strategy", "ExpertRules", "SelfCorrection",
    "Stage1Config", "Stage2Config", "AllocationConfig", "config_from_dict", "default_config",
    "Tunable", "TUNABLES", "FlatParam", "flat_table", "config_of_flat", "config_with_flat",
]
