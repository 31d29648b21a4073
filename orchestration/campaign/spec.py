"""The campaign file (TOML, ``docs/campaigns.md``): read and checked into a :class:`Campaign`."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..slave import SCHEDULES
from .records import (
    DISTRIBUTIONS,
    MODES,
    SIDES,
    Campaign,
    CampaignError,
    Dispersion,
    Metrics,
    Saturation,
    Value,
    Variant,
)


# --------------------------------------------------------------------------- campaign file
def _pairs(table: Any, where: str) -> tuple[tuple[str, Value], ...]:
    if table is None:
        return ()
    if not isinstance(table, Mapping):
        raise CampaignError(f"{where}: expected a table of Element.parameter = value")
    out = []
    for k, v in table.items():
        if "." not in k:
            raise CampaignError(f"{where}: {k!r} is not of the form Element.parameter")
        if not isinstance(v, bool | int | float | str):
            raise CampaignError(f"{where}: {k} = {v!r}: only Real, Integer, Boolean and String values")
        out.append((k, v))
    return tuple(out)


def _seq(value: Any, where: str) -> tuple[Any, ...]:
    if isinstance(value, str):
        return (value,)
    if not isinstance(value, Sequence):
        raise CampaignError(f"{where}: expected a list")
    return tuple(value)


def _dispersion(d: Mapping[str, Any], where: str) -> Dispersion:
    d = dict(d)
    name = d.pop("name", None)
    if not isinstance(name, str) or not name:
        raise CampaignError(f"{where}: a dispersion needs a name")
    where = f"{where} {name!r}"
    targets = _seq(d.pop("targets", None) or (), f"{where}: targets")
    if not targets or any(not isinstance(t, str) or "." not in t for t in targets):
        raise CampaignError(f"{where}: targets must be a non-empty list of Element.parameter names")
    mode = d.pop("mode", "absolute")
    if mode not in MODES:
        raise CampaignError(f"{where}: mode {mode!r} is not one of {', '.join(MODES)}")
    clip = d.pop("clip", None)
    kinds = [k for k in DISTRIBUTIONS if k in d]
    if len(kinds) != 1:
        raise CampaignError(f"{where}: give exactly one of {', '.join(DISTRIBUTIONS)}")
    kind = kinds[0]
    args = _seq(d.pop(kind), f"{where}: {kind}")
    if d:
        raise CampaignError(f"{where}: unknown key(s) {', '.join(sorted(d))}")
    if kind in ("uniform", "normal", "integers"):
        if len(args) != 2 or not all(isinstance(a, int | float) and not isinstance(a, bool) for a in args):
            raise CampaignError(f"{where}: {kind} takes two numbers")
        if kind == "uniform" and not args[0] <= args[1]:
            raise CampaignError(f"{where}: uniform bounds must be ordered")
        if kind == "normal" and not args[1] >= 0:
            raise CampaignError(f"{where}: normal sigma must be >= 0")
        if kind == "integers" and (not all(isinstance(a, int) for a in args) or args[0] > args[1]):
            raise CampaignError(f"{where}: integers takes two ordered integers")
    elif not args:
        raise CampaignError(f"{where}: {kind} needs at least one value")
    if clip is not None:
        clip = tuple(float(c) for c in _seq(clip, f"{where}: clip"))
        if len(clip) != 2 or clip[0] > clip[1]:
            raise CampaignError(f"{where}: clip takes two ordered numbers")
    return Dispersion(name, tuple(targets), kind, tuple(args), mode, clip)


def _limit(x: Any, where: str) -> float | str | None:
    if x is None or isinstance(x, str):
        return x
    if isinstance(x, int | float) and not isinstance(x, bool):
        return float(x)
    raise CampaignError(f"{where}: a limit is a number or an Element.parameter name")


def _metrics(m: Mapping[str, Any], where: str) -> Metrics:
    m = dict(m)
    sat = []
    for name, s in dict(m.pop("saturation", {})).items():
        w = f"{where}.saturation.{name}"
        if not isinstance(s, Mapping) or "signal" not in s:
            raise CampaignError(f"{w}: expected {{signal = ..., low = ..., high = ...}}")
        side = s.get("side", "both")
        if side not in SIDES:
            raise CampaignError(f"{w}: side {side!r} is not one of {', '.join(SIDES)}")
        extra = set(s) - {"signal", "low", "high", "side", "bit"}
        if extra:
            raise CampaignError(f"{w}: unknown key(s) {', '.join(sorted(extra))}")
        bit = s.get("bit")
        if bit is not None and (not isinstance(bit, int) or isinstance(bit, bool) or not 0 <= bit < 63
                                or "low" in s or "high" in s):
            raise CampaignError(f"{w}: bit is an integer 0..62, and excludes low and high")
        if bit is None and "low" not in s and "high" not in s:
            raise CampaignError(f"{w}: give low and/or high, or bit")
        low, high = _limit(s.get("low"), w), _limit(s.get("high"), w)
        sat.append(Saturation(name, s["signal"], low, high, side, bit))
    peaks = m.pop("peaks", {})
    if not isinstance(peaks, Mapping):
        raise CampaignError(f"{where}.peaks: expected a table name = \"Element.variable\"")
    out = Metrics(
        tracking_actual=_seq(m.pop("tracking_actual", ()), f"{where}.tracking_actual"),
        tracking_reference=_seq(m.pop("tracking_reference", ()), f"{where}.tracking_reference"),
        tracking_start=float(m.pop("tracking_start", 0.0)),
        peaks=tuple((str(k), str(v)) for k, v in peaks.items()),
        saturation=tuple(sat),
        saturation_tolerance=float(m.pop("saturation_tolerance", 1e-6)),
        solver_status=_seq(m.pop("solver_status", ()), f"{where}.solver_status"),
        solver_ok=tuple(int(x) for x in _seq(m.pop("solver_ok", (0,)), f"{where}.solver_ok")),
    )
    if m:
        raise CampaignError(f"{where}: unknown key(s) {', '.join(sorted(m))}")
    if len(out.tracking_actual) != len(out.tracking_reference):
        raise CampaignError(f"{where}: tracking_actual and tracking_reference must pair up one to one")
    return out


def campaign_from_dict(data: Mapping[str, Any], base_dir: str | Path = ".",
                       where: str = "campaign") -> Campaign:
    """Build a :class:`Campaign` from the parsed campaign file; relative paths are taken from ``base_dir``."""
    data = dict(data)
    head = dict(data.pop("campaign", {}))
    try:
        name = str(head.pop("name"))
        system = str(head.pop("system"))
        runs = head.pop("runs")
        seed = head.pop("seed")
    except KeyError as exc:
        raise CampaignError(f"{where}: [campaign] needs {exc.args[0]!r}") from None
    if not _is_int(runs) or runs < 1:
        raise CampaignError(f"{where}: runs = {runs!r}: expected a whole number of runs per variant, at least 1")
    if not _is_int(seed) or seed < 0:
        raise CampaignError(f"{where}: seed = {seed!r}: expected a non-negative integer")
    stop = head.pop("stop_time", None)
    step = head.pop("step_size", None)
    if stop is not None:
        stop = positive_seconds(stop, f"{where}: stop_time = {stop!r}")
    if step is not None:
        step = positive_seconds(step, f"{where}: step_size = {step!r}")
    algorithm = head.pop("algorithm", "gauss-seidel")
    timeout = head.pop("run_timeout", None)
    if timeout is not None:
        timeout = positive_seconds(timeout, f"{where}: run_timeout = {timeout!r}")
    if algorithm not in SCHEDULES:
        raise CampaignError(f"{where}: algorithm {algorithm!r} is not one of {', '.join(SCHEDULES)}")
    if head:
        raise CampaignError(f"{where}: [campaign]: unknown key(s) {', '.join(sorted(head))}")
    variants = []
    for i, v in enumerate(data.pop("variant", [{"name": "nominal"}])):
        if "name" not in v:
            raise CampaignError(f"{where}: [[variant]] {i + 1} needs a name")
        pairs = _pairs(v.get("parameters"), f"{where}: variant {v['name']!r}")
        files = []
        for spec in _seq(v.get("ssv", ()), f"{where}: variant {v['name']!r}: ssv"):
            element, sep, file = str(spec).rpartition("=")
            fp = Path(file)
            fp = fp if fp.is_absolute() else Path(base_dir) / fp
            files.append(f"{element}={fp.resolve()}" if sep else str(fp.resolve()))
        extra = set(v) - {"name", "parameters", "ssv"}
        if extra:
            raise CampaignError(f"{where}: variant {v['name']!r}: unknown key(s) {', '.join(sorted(extra))}")
        variants.append(Variant(str(v["name"]), pairs, tuple(files)))
    if len({v.name for v in variants}) != len(variants):
        raise CampaignError(f"{where}: variant names must be unique")
    dispersions = tuple(_dispersion(d, f"{where}: dispersion") for d in data.pop("dispersion", []))
    if len({d.name for d in dispersions}) != len(dispersions):
        raise CampaignError(f"{where}: dispersion names must be unique")
    fixed = _pairs(data.pop("parameters", None), f"{where}: [parameters]")
    metrics = _metrics(data.pop("metrics", {}), f"{where}: [metrics]")
    if data:
        raise CampaignError(f"{where}: unknown section(s) {', '.join(sorted(data))}")
    sys_path = Path(system)
    if not sys_path.is_absolute():
        sys_path = Path(base_dir) / sys_path
    return Campaign(name, str(sys_path.resolve()), runs, seed, tuple(variants), fixed, dispersions, metrics,
                    None if stop is None else float(stop), None if step is None else float(step), algorithm,
                    timeout)


def _is_int(value: Any) -> bool:
    """A TOML integer (not a Boolean, a float or a string that looks like one)."""
    return isinstance(value, int) and not isinstance(value, bool)


def positive_seconds(value: Any, what: str) -> float:
    """``value`` as a finite, positive number of seconds; else a CampaignError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value > 0):
        raise CampaignError(f"{what}: expected a positive number of seconds")
    return float(value)


def load_campaign(path: str | Path) -> Campaign:
    """Read a campaign file (TOML)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise CampaignError(f"{p}: {exc}") from exc
    return campaign_from_dict(data, p.parent, str(p))
