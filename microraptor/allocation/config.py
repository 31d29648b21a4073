"""Allocation tuning data: ``data/allocation.toml`` loaded into frozen records.

Angles are converted to rad on load.  A strategy is a set of judgement matrices
per flight task; the expert system (:mod:`.ahp`) blends them from the flight
state.  Nothing else in the allocation package holds tuning numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import lru_cache
from importlib import resources
from typing import Any

import tomllib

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
    # within [delta_min, nozzle] and the fan vane within +-vane, Tz + |Ty| / tan(vane) <=
    # Tx tan(nozzle) (Eq. 14: the engines push down only as much as they push forward, the fan
    # pushes sideways only as much as it lifts).  pi/2 for either leaves that bound out.
    coupling_angles: tuple[float, float] = (math.pi / 2, math.pi / 2)
    # Exact L1 penalty (per N) on the elastic slacks of Eq. 2: the missed force of an
    # unattainable demand; zero slack whenever the demand is attainable (larger than the multipliers).
    w_slack: float = 1.0
    # 1: the vane's side force is limited to what the engines' forward thrust holds in yaw,
    # d_xf |Ty| <= d_yt Tx; 0: no such bound.
    yaw_balance: float = 0.0
    # Yaw reserve (rad): stage 1 keeps Tx >= q S b |Cn_beta| beta / d_yt, the forward thrust whose
    # differential holds this much sideslip against the airframe's directional moment; 0: none.
    yaw_reserve_beta: float = 0.0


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


def config_from_dict(doc: Mapping[str, Any]) -> AllocationConfig:
    """Build the records from a parsed TOML document (raises :class:`ParameterError`)."""
    try:
        s1, s2, sc, ex = doc["stage1"], doc["stage2"], doc["self_correction"], doc["expert"]
        stage1 = Stage1Config(
            correction=tuple(float(v) for v in s1["correction"]),  # type: ignore[arg-type]
            alpha_balance=str(s1["alpha_balance"]),
            alpha_bounds=_pair(s1["alpha_bounds_deg"], _DEG),
            beta_bounds=_pair(s1["beta_bounds_deg"], _DEG),
            mu_bounds=_pair(s1["mu_bounds_deg"], _DEG),
            ranges=_ranges(s1["ranges"]),
            pitch_limit=float(s1["pitch_limit_deg"]) * _DEG,
            angle_rate=tuple(float(v) * _DEG for v in s1["angle_rate_deg_s"]),  # type: ignore[arg-type]
            pitch_referenced=1.0 if bool(s1["pitch_referenced"]) else 0.0,
            coupling_angles=tuple(float(v) * _DEG for v in s1.get("coupling_angles_deg", [90.0, 90.0])),  # type: ignore[arg-type]
            w_slack=float(s1["w_slack"]),
            yaw_balance=1.0 if bool(s1.get("yaw_balance", False)) else 0.0,
            yaw_reserve_beta=float(s1.get("yaw_reserve_beta_deg", 0.0)) * _DEG,
        )
        stage2 = Stage2Config(
            correction=tuple(float(v) for v in s2["correction"]),  # type: ignore[arg-type]
            w_slack=float(s2["w_slack"]),
            moment_priority=float(s2["moment_priority"]),
            fan_on_threshold=float(s2["fan_on_threshold"]),
            fan_off_threshold=float(s2["fan_off_threshold"]),
            gain_eps=float(s2["gain_eps"]),
            rescue_backend=str(s2.get("rescue_backend", "")),
            ranges=_ranges(s2["ranges"]),
            nozzle_pairing=float(s2.get("nozzle_pairing", 0.0)),
            nozzle_pairing_thrust=float(s2.get("nozzle_pairing_thrust", 8.0)),
        )
        cfg = AllocationConfig(
            data_version=str(doc["meta"]["data_version"]),
            default_strategy=str(doc["meta"]["default_strategy"]),
            stage1=stage1,
            stage2=stage2,
            self_correction=SelfCorrection(float(sc["factor"]), float(sc["cap"]), float(sc["tau"])),
            expert=ExpertRules(_pair(ex["V_hover"]), _pair(ex["V_cruise"]),
                               _pair(ex["gamma_climb_deg"], _DEG), _pair(ex["a_lateral"])),
            casadi_options=dict(doc["solver"]["casadi"]),
            slsqp_options=dict(doc["solver"]["slsqp"]),
            strategies={k: _strategy(k, v) for k, v in doc["strategies"].items()},
        )
    except KeyError as exc:
        raise ParameterError(f"allocation data: entry {exc} missing") from exc
    if len(stage1.correction) != 3 or len(stage2.correction) != 2:
        raise ParameterError("allocation data: correction factors need 3 (stage 1) and 2 (stage 2) values")
    _validate(cfg)
    return cfg


def _validate(cfg: AllocationConfig) -> None:
    stage1, stage2 = cfg.stage1, cfg.stage2
    if any(not (math.isfinite(c) and c > 0) for c in stage1.correction + stage2.correction):
        raise ParameterError("allocation data: correction factors must be positive")
    if not (math.isfinite(stage1.w_slack) and stage1.w_slack > 0):
        raise ParameterError("stage1: w_slack must be positive")
    if not (math.isfinite(stage2.w_slack) and stage2.w_slack > 0 and stage2.gain_eps > 0):
        raise ParameterError("stage2: w_slack and gain_eps must be positive")
    if not (math.isfinite(stage2.nozzle_pairing) and stage2.nozzle_pairing >= 0.0
            and math.isfinite(stage2.nozzle_pairing_thrust) and stage2.nozzle_pairing_thrust > 0.0):
        raise ParameterError("stage2: nozzle_pairing must be >= 0 and nozzle_pairing_thrust > 0 N")
    if not (math.isfinite(stage1.yaw_reserve_beta) and 0.0 <= stage1.yaw_reserve_beta < math.pi / 2):
        raise ParameterError("stage1: yaw_reserve_beta must lie in [0, 90) deg")
    if len(stage1.angle_rate) != 3 or any(not r > 0.0 for r in stage1.angle_rate):
        raise ParameterError("stage1.angle_rate: need three positive rates (alpha, beta, mu)")
    if any(not 0.0 < a <= math.pi / 2 for a in stage1.coupling_angles):
        raise ParameterError("stage1.coupling_angles: need two angles in (0, 90] deg")
    if stage1.alpha_balance not in ("minus_gamma", "zero"):
        raise ParameterError("stage1.alpha_balance must be 'minus_gamma' or 'zero'")
    if not 0.0 <= stage2.fan_off_threshold <= stage2.fan_on_threshold:
        raise ParameterError("stage2: need 0 <= fan_off_threshold <= fan_on_threshold")
    if not (cfg.self_correction.factor >= 1.0 and cfg.self_correction.cap >= 1.0
            and cfg.self_correction.tau > 0.0):
        raise ParameterError("self_correction: need factor >= 1, cap >= 1, tau > 0")
    if cfg.expert.V_hover[1] > cfg.expert.V_cruise[0]:
        raise ParameterError("expert: V_hover must end before V_cruise begins")
    cfg.strategy(None)


@lru_cache(maxsize=1)
def default_config() -> AllocationConfig:
    """The allocation data of ``microraptor/data/allocation.toml``."""
    core = __package__.rsplit(".", 1)[0]  # this copy of the core, whatever its package is named
    text = resources.files(core).joinpath("data/allocation.toml").read_text("utf-8")
    return config_from_dict(tomllib.loads(text))


__all__ = [
    "TASKS", "VariableRange", "TaskMatrices", "Strategy", "ExpertRules", "SelfCorrection",
    "Stage1Config", "Stage2Config", "AllocationConfig", "config_from_dict", "default_config",
    "FlatParam", "flat_table", "config_with_flat",
]


# ---------------------------------------------------------------------------
# Flat parameter names (FMU parameters, SSV files)
# ---------------------------------------------------------------------------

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
    ``strategy.<task>.<matrix>.a<i><j>`` (1-based) sets a_ij and 1 / a_ij.
    """
    s = cfg.strategy(strategy)
    out: list[FlatParam] = []
    for task, tm in zip(TASKS, s.tasks, strict=True):
        for key in STAGE1_MATRICES + STAGE2_MATRICES:
            for i, j, v in _upper(getattr(tm, key)):
                out.append(FlatParam(f"strategy.{task}.{key}.a{i + 1}{j + 1}", v, "1",
                                     f"judgement a{i + 1}{j + 1} of {key}, task {task} (inverted AHP scale)"))
    out.append(FlatParam("stage1.pitch_limit", cfg.stage1.pitch_limit, "rad",
                         "largest commanded pitch attitude |gamma_k + alpha_c| of stage 1"))
    for name, r in zip(("alpha", "beta", "mu"), cfg.stage1.angle_rate, strict=True):
        out.append(FlatParam(f"stage1.rate.{name}", r, "rad/s",
                             f"largest rate of the commanded {name}_c of stage 1"))
    out.append(FlatParam("stage1.pitch_referenced", cfg.stage1.pitch_referenced, "1",
                         "1: stage 1's change term and alpha rate window refer to the pitch attitude"))
    for name, v in zip(("nozzle", "vane"), cfg.stage1.coupling_angles, strict=True):
        out.append(FlatParam(f"stage1.coupling.{name}", v, "rad",
                             f"usable {name} angle of the stage-1 thrust coupling (pi/2: no bound)"))
    out.append(FlatParam("stage1.w_slack", cfg.stage1.w_slack, "1",
                         "exact-penalty weight (per N) of the elastic Eq. 2 slacks of stage 1"))
    out.append(FlatParam("stage1.yaw_reserve_beta", cfg.stage1.yaw_reserve_beta, "rad",
                         "sideslip the engines' forward-thrust reserve holds in yaw (0: no reserve)"))
    out.append(FlatParam("stage1.yaw_balance", cfg.stage1.yaw_balance, "1",
                         "1: vane side force within the engines' yaw balance, d_xf |Ty| <= d_yt Tx"))
    for k, v in enumerate(cfg.stage1.correction):
        out.append(FlatParam(f"stage1.correction.S{k + 1}", v, "1",
                             f"Eq. 11 correction factor of group S{k + 1}"))
    for k, (g, v) in enumerate(zip(("thrusts", "deflections"), cfg.stage2.correction, strict=True)):
        out.append(FlatParam(f"stage2.correction.{g}", v, "1", f"stage-2 correction factor of group {k + 1}"))
    for stage, ranges in (("stage1", cfg.stage1.ranges), ("stage2", cfg.stage2.ranges)):
        for vr in ranges:
            u = _range_unit(vr.name)
            for end, v in (("lo", vr.lo), ("hi", vr.hi)):
                out.append(FlatParam(f"{stage}.range.{vr.name}.{end}", v, u,
                                     f"self-correction range of {vr.name} ({end})"))
    sc = cfg.self_correction
    out += [FlatParam("self_correction.factor", sc.factor, "1", "judgement step when out of range"),
            FlatParam("self_correction.cap", sc.cap, "1", "largest correction against the nominal"),
            FlatParam("self_correction.tau", sc.tau, "s", "relaxation time constant")]
    ex = cfg.expert
    for key, unit in (("V_hover", "m/s"), ("V_cruise", "m/s"), ("gamma_climb", "rad"), ("a_lateral", "m/s2")):
        lo, hi = getattr(ex, key)
        out += [FlatParam(f"expert.{key}.lo", lo, unit, f"expert-system ramp {key}, start"),
                FlatParam(f"expert.{key}.hi", hi, unit, f"expert-system ramp {key}, end")]
    c2 = cfg.stage2
    out += [FlatParam("stage2.w_slack", c2.w_slack, "1", "exact-penalty weight of the elastic slacks"),
            FlatParam("stage2.moment_priority", c2.moment_priority, "1",
                      "price of a moment slack (per N m) over a force slack (per N)"),
            FlatParam("stage2.fan_on_threshold", c2.fan_on_threshold, "N", "fan model on above this thrust"),
            FlatParam("stage2.fan_off_threshold", c2.fan_off_threshold, "N", "fan model off below this"),
            FlatParam("stage2.gain_eps", c2.gain_eps, "N.m", "Eq. 20 regularisation near V = 0 (per rad)"),
            FlatParam("stage2.nozzle_pairing", c2.nozzle_pairing, "1",
                      "weight of (delta_L - delta_R)^2 over the nozzle weights (0: Eq. 18 alone)"),
            FlatParam("stage2.nozzle_pairing_thrust", c2.nozzle_pairing_thrust, "N",
                      "mean engine thrust at which the pairing weight has halved")]
    return tuple(out)


def config_with_flat(cfg: AllocationConfig, values: Mapping[str, float], strategy: str | None = None,
                     name: str = "custom") -> AllocationConfig:
    """``cfg`` with the flat values applied; the judgement matrices start from ``strategy``.

    The result's default strategy is the new one, called ``name``.
    """
    known = {p.name for p in flat_table(cfg, strategy)}
    for k in values:
        if k not in known:
            raise ParameterError(f"unknown allocation parameter '{k}'")

    def get(key: str, default: float) -> float:
        v = float(values.get(key, default))
        if not math.isfinite(v):
            raise ParameterError(f"allocation parameter '{key}' = {v} is not finite")
        return v

    def matrix(task: str, key: str, m: Matrix) -> Matrix:
        a = [list(r) for r in m]
        for i, j, v in _upper(m):
            x = get(f"strategy.{task}.{key}.a{i + 1}{j + 1}", v)
            if x <= 0.0:
                raise ParameterError(f"judgement strategy.{task}.{key}.a{i + 1}{j + 1} must be positive")
            a[i][j], a[j][i] = x, 1.0 / x
        return tuple(tuple(r) for r in a)

    base = cfg.strategy(strategy)
    tasks = tuple(TaskMatrices(**{k: matrix(t, k, getattr(tm, k)) for k in STAGE1_MATRICES + STAGE2_MATRICES})
                  for t, tm in zip(TASKS, base.tasks, strict=True))

    def ranges(stage: str, rs: tuple[VariableRange, ...]) -> tuple[VariableRange, ...]:
        out = []
        for r in rs:
            lo, hi = get(f"{stage}.range.{r.name}.lo", r.lo), get(f"{stage}.range.{r.name}.hi", r.hi)
            if not lo < hi:
                raise ParameterError(f"{stage}.range.{r.name}: lo must be below hi")
            out.append(VariableRange(r.name, lo, hi, r.group, r.index))
        return tuple(out)

    s1, s2, sc, ex = cfg.stage1, cfg.stage2, cfg.self_correction, cfg.expert
    stage1 = Stage1Config(
        correction=tuple(get(f"stage1.correction.S{k + 1}", v) for k, v in enumerate(s1.correction)),  # type: ignore[arg-type]
        alpha_balance=s1.alpha_balance, alpha_bounds=s1.alpha_bounds, beta_bounds=s1.beta_bounds,
        mu_bounds=s1.mu_bounds, ranges=ranges("stage1", s1.ranges),
        pitch_limit=get("stage1.pitch_limit", s1.pitch_limit),
        angle_rate=tuple(get(f"stage1.rate.{n}", r) for n, r in zip(("alpha", "beta", "mu"),  # type: ignore[arg-type]
                                                                    s1.angle_rate, strict=True)),
        pitch_referenced=1.0 if get("stage1.pitch_referenced", s1.pitch_referenced) > 0.5 else 0.0,
        coupling_angles=(get("stage1.coupling.nozzle", s1.coupling_angles[0]),
                         get("stage1.coupling.vane", s1.coupling_angles[1])),
        w_slack=get("stage1.w_slack", s1.w_slack),
        yaw_balance=1.0 if get("stage1.yaw_balance", s1.yaw_balance) > 0.5 else 0.0,
        yaw_reserve_beta=get("stage1.yaw_reserve_beta", s1.yaw_reserve_beta))
    stage2 = Stage2Config(
        correction=(get("stage2.correction.thrusts", s2.correction[0]),
                    get("stage2.correction.deflections", s2.correction[1])),
        w_slack=get("stage2.w_slack", s2.w_slack),
        moment_priority=get("stage2.moment_priority", s2.moment_priority),
        fan_on_threshold=get("stage2.fan_on_threshold", s2.fan_on_threshold),
        fan_off_threshold=get("stage2.fan_off_threshold", s2.fan_off_threshold),
        gain_eps=get("stage2.gain_eps", s2.gain_eps), rescue_backend=s2.rescue_backend,
        ranges=ranges("stage2", s2.ranges),
        nozzle_pairing=get("stage2.nozzle_pairing", s2.nozzle_pairing),
        nozzle_pairing_thrust=get("stage2.nozzle_pairing_thrust", s2.nozzle_pairing_thrust))
    pair = {k: (get(f"expert.{k}.lo", getattr(ex, k)[0]), get(f"expert.{k}.hi", getattr(ex, k)[1]))
            for k in ("V_hover", "V_cruise", "gamma_climb", "a_lateral")}
    new = replace(cfg, default_strategy=name, stage1=stage1, stage2=stage2,
                  self_correction=SelfCorrection(get("self_correction.factor", sc.factor),
                                                 get("self_correction.cap", sc.cap),
                                                 get("self_correction.tau", sc.tau)),
                  expert=ExpertRules(**pair), strategies={**cfg.strategies, name: Strategy(name, tasks)})
    _validate(new)
    return new
