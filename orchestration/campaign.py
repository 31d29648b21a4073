"""Campaigns: many co-simulations of one system, each a Dask task, gathered into one results table.

A *campaign* names a system (SSD folder, ``.ssd`` file or ``.ssp`` archive),
the parameter *dispersions* (random or swept values of ``Element.parameter``
names), the *variants* to compare (parameter sets such as the two weight
strategies), the number of runs per variant and the metrics to compute.  Every
variant runs the same dispersion samples (common random numbers), so the
variants are compared pairwise, sample by sample.

The campaign file (TOML), reproducibility (seeds, the environment a row records, replay) and
execution on Dask are documented in ``docs/campaigns.md``; :func:`replay` reproduces a row,
:func:`run_environment` says what a row records of its process.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import ctypes
import dataclasses
import functools
import hashlib
import itertools
import json
import logging
import math
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time as _time
import warnings
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchestration.errors import OrchestrationError, SspError

from . import ssp
from .campaign_table import read_table, write_table
from .slave import SCHEDULES, FmuSlave

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

DISTRIBUTIONS = ("uniform", "normal", "integers", "choice", "sweep")
MODES = ("absolute", "relative", "offset")
SIDES = ("both", "low", "high")
STATUS_OK = "ok"
STATUS_FAILED = "failed"
STATUS_TIMEOUT = "timeout"
"""A run that had no result within the campaign's ``run_timeout``: its worker process was stopped."""
STATUS_ENDED_EARLY = "ended early"
"""A run an FMU ended before the stop time (FMI 2.0 section 4.2.3, ``fmi2Terminated``): not a
failure; ``error`` says when and at whose request, the metrics cover the time it ran."""
FAILURES = (STATUS_FAILED, STATUS_TIMEOUT)
Value = float | int | bool | str

THREAD_ENVIRONMENT = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
                      "NUMEXPR_NUM_THREADS", "GOTO_NUM_THREADS", "BLIS_NUM_THREADS")
"""Thread-count variables that BLAS/LAPACK and OpenMP runtimes read when they load."""
SOLVER_ENVIRONMENT = ("OPENBLAS_CORETYPE", "MICRORAPTOR_CODEGEN", "MICRORAPTOR_SOLVER_PATH", "MICRORAPTOR_CACHE_DIR")
"""Variables that choose numerical kernels or solver back ends (OpenBLAS's CPU kernel; the
project's compiled or interpreted solvers and where their libraries are found)."""
REPLAY_ENVIRONMENT = THREAD_ENVIRONMENT + SOLVER_ENVIRONMENT
"""The environment variables a row records and :func:`replay` sets (or unsets) as the row had them."""
VERSIONED_PACKAGES = ("numpy", "scipy", "casadi", "fmpy", "pythonfmu")
"""Packages whose versions a row records."""
WALL_CLOCK_COLUMNS = ("wall_time", "worker_rss_mib")
"""Row columns that measure the process, not the run (time, memory): never compared bit for bit."""
WALL_CLOCK_SIGNAL_SUFFIXES = ("_solve_time",)
"""Recorded signals named so are wall-clock diagnostics (the allocator's ``stage1_solve_time``,
``stage2_solve_time``): a metric computed from one is never compared bit for bit."""


class ReplayWarning(UserWarning):
    """A replay ran where the recorded run's environment could not be reproduced (its result may differ)."""


class CampaignError(OrchestrationError, ValueError):
    """A campaign file or campaign specification is malformed or does not fit its system."""


# --------------------------------------------------------------------------- records
@dataclass(frozen=True)
class Dispersion:
    """One draw per run from ``distribution(args)``, applied to every parameter in ``targets``.

    ``mode``: ``"absolute"`` sets the drawn value, ``"relative"`` sets ``x0 (1 + d)`` and
    ``"offset"`` sets ``x0 + d``, with ``x0`` the nominal value of each target (the variant's,
    the campaign's fixed value, the SSD's binding, or the FMU's start value, in that order).
    """

    name: str
    targets: tuple[str, ...]
    distribution: str
    args: tuple[Value, ...]
    mode: str = "absolute"
    clip: tuple[float, float] | None = None

    def draw(self, run_seed: int, sample: int) -> Value:
        """The draw of run ``sample`` whose run seed is ``run_seed``."""
        if self.distribution == "sweep":
            return self.args[sample % len(self.args)]
        key = (zlib.crc32(self.name.encode()),)
        rng = np.random.default_rng(np.random.SeedSequence(run_seed, spawn_key=key))
        if self.distribution == "uniform":
            d: Value = float(rng.uniform(float(self.args[0]), float(self.args[1])))
        elif self.distribution == "normal":
            d = float(rng.normal(float(self.args[0]), float(self.args[1])))
        elif self.distribution == "integers":
            d = int(rng.integers(int(self.args[0]), int(self.args[1]), endpoint=True))
        else:  # choice
            d = self.args[int(rng.integers(len(self.args)))]
        if self.clip is not None and isinstance(d, float):
            d = min(max(d, self.clip[0]), self.clip[1])
        return d

    def apply(self, d: Value, nominal: Value | None) -> Value:
        """The parameter value for draw ``d`` and nominal value ``nominal``."""
        if self.mode == "absolute":
            return d
        if not isinstance(nominal, int | float) or isinstance(nominal, bool):
            raise CampaignError(f"dispersion {self.name!r}: mode {self.mode!r} needs a Real nominal value, "
                                f"got {nominal!r}")
        return float(nominal) * (1.0 + float(d)) if self.mode == "relative" else float(nominal) + float(d)


@dataclass(frozen=True)
class Variant:
    """A named parameter set to compare (for example one weight strategy).

    ``ssv`` lists SSV files as ``"Element=path"`` (bare names in the file, bound to
    ``Element``) or ``"path"`` (hierarchical names); ``parameters`` win over them.
    """

    name: str
    parameters: tuple[tuple[str, Value], ...] = ()
    ssv: tuple[str, ...] = ()


@dataclass(frozen=True)
class Saturation:
    """Time (s) that ``signal`` spends at a limit, or with bit ``bit`` set (an Integer saturation mask).

    Limits are numbers or ``Element.parameter`` names.
    """

    name: str
    signal: str
    low: float | str | None = None
    high: float | str | None = None
    side: str = "both"
    bit: int | None = None


@dataclass(frozen=True)
class Metrics:
    """Which recorded columns the per-run metrics are computed from (see the module docstring)."""

    tracking_actual: tuple[str, ...] = ()
    tracking_reference: tuple[str, ...] = ()
    tracking_start: float = 0.0
    peaks: tuple[tuple[str, str], ...] = ()
    saturation: tuple[Saturation, ...] = ()
    saturation_tolerance: float = 1e-6
    solver_status: tuple[str, ...] = ()
    solver_ok: tuple[int, ...] = (0,)

    def signals(self) -> tuple[str, ...]:
        """Every ``Element.variable`` the metrics read, in a fixed order, without repeats."""
        names = [*self.tracking_actual, *self.tracking_reference, *(s for _, s in self.peaks),
                 *(s.signal for s in self.saturation), *self.solver_status]
        return tuple(dict.fromkeys(names))

    def columns(self) -> tuple[str, ...]:
        """The metric columns of the results table."""
        return ("track_rms", "track_max", *(f"peak_{n}" for n, _ in self.peaks),
                *(f"sat_{s.name}" for s in self.saturation), "solver_failures")


@dataclass(frozen=True)
class Campaign:
    """A campaign: system, runs per variant, master seed, fixed values, variants, dispersions, metrics."""

    name: str
    system: str
    runs: int
    seed: int
    variants: tuple[Variant, ...] = (Variant("nominal"),)
    parameters: tuple[tuple[str, Value], ...] = ()
    dispersions: tuple[Dispersion, ...] = ()
    metrics: Metrics = field(default_factory=Metrics)
    stop_time: float | None = None
    step_size: float | None = None
    algorithm: str = "gauss-seidel"
    run_timeout: float | None = None
    """s of wall clock a run may take before its worker process is stopped (None: no limit)."""

    @property
    def total_runs(self) -> int:
        return self.runs * len(self.variants)


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs, and all it needs to be replayed alone.

    ``ssv_parameters`` (the values of the variant's SSV files) and then
    ``parameters`` (the campaign's fixed values, the variant's own, the dispersed
    ones; each name once, with the value that wins) are bound after the SSD's
    own; the results table has a column for each of ``parameters``.
    ``saturation_limits`` are the resolved ``(name, low, high)`` of each
    saturation metric.
    """

    campaign: str
    run_id: int
    variant: str
    sample: int
    seed: int
    system: str
    parameters: tuple[tuple[str, Value], ...]
    metrics: Metrics
    saturation_limits: tuple[tuple[str, float | None, float | None], ...] = ()
    stop_time: float | None = None
    step_size: float | None = None
    algorithm: str = "gauss-seidel"
    ssv_parameters: tuple[tuple[str, Value], ...] = ()

    @property
    def bindings(self) -> tuple[tuple[str, Value], ...]:
        """Every value bound after the SSD's own: the variant's SSV files, then ``parameters``."""
        return self.ssv_parameters + self.parameters

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> RunSpec:
        d = json.loads(text)
        m = d.pop("metrics")
        m["saturation"] = tuple(Saturation(**s) for s in m["saturation"])
        m["peaks"] = tuple(tuple(p) for p in m["peaks"])
        for k in ("tracking_actual", "tracking_reference", "solver_status", "solver_ok"):
            m[k] = tuple(m[k])
        d["parameters"] = tuple((n, v) for n, v in d["parameters"])
        d["ssv_parameters"] = tuple((n, v) for n, v in d["ssv_parameters"])
        d["saturation_limits"] = tuple(tuple(x) for x in d["saturation_limits"])
        return RunSpec(metrics=Metrics(**m), **d)


@dataclass(frozen=True)
class CampaignResult:
    """A finished campaign: its table (``rows`` by run id, and the Parquet file) and its cost."""

    campaign: Campaign
    rows: tuple[dict[str, Any], ...]
    table: Path | None
    report: Path | None
    wall_time: float
    workers: int
    planned: int = 0
    """Runs the campaign plans; more than ``rows`` when it was interrupted."""
    interrupted: int | None = None
    """The signal (SIGINT, SIGTERM) that stopped the campaign before every run finished, else None."""

    @property
    def failed(self) -> tuple[dict[str, Any], ...]:
        return tuple(r for r in self.rows if r["status"] in FAILURES)

    @property
    def runs_per_minute(self) -> float:
        return 60.0 * len(self.rows) / self.wall_time if self.wall_time > 0 else math.inf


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


# --------------------------------------------------------------------------- planning
def run_seed(master_seed: int, sample: int) -> int:
    """The seed of dispersion sample ``sample`` (a 32-bit integer)."""
    return int(np.random.SeedSequence(master_seed, spawn_key=(sample,)).generate_state(1)[0])


def _model_variables(path: Path) -> dict[str, Any]:
    from fmpy import read_model_description

    from .slave import inspect_fmu_archive

    inspect_fmu_archive(path, "campaign")  # bounded and secure before fmpy reads it
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises plain exceptions
        raise CampaignError(f"cannot read the FMU {path}: {exc}") from exc
    return {v.name: v for v in md.modelVariables}


def _split(name: str, components: Mapping[str, Any], what: str) -> tuple[str, str]:
    for cname in sorted(components, key=len, reverse=True):
        if name.startswith(cname + ".") and len(name) > len(cname) + 1:
            return cname, name[len(cname) + 1:]
    raise CampaignError(f"{what} {name!r}: names no element of the system (use Element.variable)")


def _start(v: Any) -> Value | None:
    if v.start is None:
        return None
    text = str(v.start)
    if v.type == "Real":
        return float(text)
    if v.type in ("Integer", "Enumeration"):
        return int(text)
    if v.type == "Boolean":
        return text.lower() in ("true", "1")
    return text


def plan(campaign: Campaign, runs: int | None = None) -> Plan:
    """Check ``campaign`` against its system and FMUs (no FMU code runs) and plan its runs.

    Run ``i`` is sample ``i % runs`` of variant ``i // runs``; the :class:`Plan` makes each
    run's specification when it is asked for.

    Raises
    ------
    CampaignError
        A parameter or signal that the system does not have, a non-settable
        target, a relative dispersion of a non-Real parameter.
    SspError
        The system cannot be loaded.
    """
    n = campaign.runs if runs is None else int(runs)
    if n < 1:
        raise CampaignError(f"runs = {n}: a campaign needs at least one run per variant")
    structure = ssp.load(campaign.system)
    comps = {c.name: c for c in structure.components}
    variables = {c.name: _model_variables(c.path) for c in structure.components}

    def var(name: str, what: str) -> Any:
        cname, local = _split(name, comps, what)
        v = variables[cname].get(local)
        if v is None:
            raise CampaignError(f"{what} {name!r}: element {cname!r} ({comps[cname].source}) has no variable "
                                f"{local!r}")
        return v

    def settable(name: str, what: str) -> Any:
        v = var(name, what)
        if v.causality not in ("parameter", "input") or v.variability == "constant":
            raise CampaignError(f"{what} {name!r}: a {v.causality} variable cannot be set")
        return v

    for name, _ in campaign.parameters:
        settable(name, "parameter")
    ssv_values: dict[str, dict[str, Value]] = {}
    for vt in campaign.variants:
        for name, _ in vt.parameters:
            settable(name, f"variant {vt.name!r}: parameter")
        ssv_values[vt.name] = {}
        for spec in vt.ssv:
            element, sep, file = spec.rpartition("=")
            if sep and element not in comps:
                raise CampaignError(f"variant {vt.name!r}: ssv {spec!r}: no element {element!r}")
            for pv in ssp.load_ssv(file):
                name = f"{element}.{pv.name}" if sep else pv.name
                settable(name, f"variant {vt.name!r}: {Path(file).name}:")
                ssv_values[vt.name][name] = pv.value
    for d in campaign.dispersions:
        for t in d.targets:
            v = settable(t, f"dispersion {d.name!r}: target")
            if d.mode != "absolute" and v.type != "Real":
                raise CampaignError(f"dispersion {d.name!r}: mode {d.mode!r} on the {v.type} {t!r}")
    for s in campaign.metrics.signals():
        var(s, "metric signal")
    for s in campaign.metrics.saturation:
        for lim in (s.low, s.high):
            if isinstance(lim, str):
                var(lim, f"saturation {s.name!r}: limit")

    def nominal(name: str, bound: Mapping[str, Value]) -> Value | None:
        if name in bound:
            return bound[name]
        cname, local = _split(name, comps, "parameter")
        pv = comps[cname].parameters.get(local)
        return pv.value if pv is not None else _start(variables[cname][local])

    start = float(structure.default_experiment.start_time)
    if campaign.stop_time is not None and not campaign.stop_time > start:
        raise CampaignError(f"stop_time = {campaign.stop_time:g} s is not after the start time {start:g} s of "
                            f"{structure.ssd_path.name}")
    dispersed = {t for d in campaign.dispersions for t in d.targets}
    variants = []
    for vt in campaign.variants:
        from_ssv = {k: v for k, v in ssv_values[vt.name].items()
                    if k not in dict(vt.parameters) and k not in dict(campaign.parameters)}
        variants.append((vt.name, from_ssv, from_ssv | dict(campaign.parameters) | dict(vt.parameters)))

    def spec(run_id: int) -> RunSpec:
        iv, k = divmod(run_id, n)
        name, from_ssv, bound = variants[iv]
        seed = run_seed(campaign.seed, k)
        values = dict(bound)
        for d in campaign.dispersions:
            draw = d.draw(seed, k)
            for t in d.targets:
                values[t] = d.apply(draw, nominal(t, bound))
        limits = tuple(
            (s.name, *(None if lim is None else float(nominal(lim, values)) if isinstance(lim, str)
                       else float(lim) for lim in (s.low, s.high)))
            for s in campaign.metrics.saturation
        )
        own = tuple((k2, v) for k2, v in values.items() if k2 not in from_ssv or k2 in dispersed)
        rest = tuple((k2, v) for k2, v in values.items() if k2 in from_ssv and k2 not in dispersed)
        return RunSpec(campaign.name, run_id, name, k, seed, campaign.system, own, campaign.metrics, limits,
                       campaign.stop_time, campaign.step_size, campaign.algorithm, rest)

    return Plan(n * len(variants), spec)


class Plan(Sequence[RunSpec]):
    """The runs of a campaign, made as they are asked for: planning a billion runs costs nothing.

    Run ``i`` is sample ``i % runs`` of variant ``i // runs``; indexing and iteration give
    the same :class:`RunSpec` each time (every value is drawn from the run's own seed).
    """

    def __init__(self, count: int, make: Callable[[int], RunSpec]) -> None:
        self._count, self._make = count, make

    def __len__(self) -> int:
        return self._count

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, slice):
            return [self._make(i) for i in range(*index.indices(self._count))]
        i = index + self._count if index < 0 else index
        if not 0 <= i < self._count:
            raise IndexError(index)
        return self._make(i)

    def __iter__(self) -> Iterator[RunSpec]:
        return (self._make(i) for i in range(self._count))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and len(other) == len(self) and all(
            a == b for a, b in zip(self, other, strict=True))

    __hash__ = None  # type: ignore[assignment]


# --------------------------------------------------------------------------- metrics
def compute_metrics(result: np.ndarray, metrics: Metrics,
                    limits: Sequence[tuple[str, float | None, float | None]] = ()) -> dict[str, float]:
    """The metric columns of one run from its recorded series (structured array, first field ``time``).

    - ``track_rms``, ``track_max``: RMS and maximum over ``t >= tracking_start`` of the
      Euclidean distance between the ``tracking_actual`` and ``tracking_reference`` columns
      (their unit; m for positions);
    - ``peak_<name>``: maximum of ``|signal|``;
    - ``sat_<name>``: time (s) with the signal within ``saturation_tolerance * (high - low)``
      (absolute, if only one limit is given) of a limit, or with bit ``bit`` of the signal set,
      each sample counted for the interval to the next one;
    - ``solver_failures``: number of recorded samples with a ``solver_status`` not in ``solver_ok``.
    """
    t = np.asarray(result["time"], dtype=float)
    out: dict[str, float] = {c: math.nan for c in metrics.columns()}
    if len(t) == 0:
        return out
    if metrics.tracking_actual:
        sel = t >= metrics.tracking_start - 1e-12
        e2 = np.zeros(int(sel.sum()))
        for a, r in zip(metrics.tracking_actual, metrics.tracking_reference, strict=True):
            e2 += (np.asarray(result[a], float)[sel] - np.asarray(result[r], float)[sel]) ** 2
        if len(e2):
            out["track_rms"] = float(np.sqrt(np.mean(e2)))
            out["track_max"] = float(np.sqrt(np.max(e2)))
    for name, column in metrics.peaks:
        out[f"peak_{name}"] = float(np.max(np.abs(np.asarray(result[column], float))))
    dt = np.append(np.diff(t), 0.0)
    lim = {name: (lo, hi) for name, lo, hi in limits}
    for s in metrics.saturation:
        if s.bit is not None:
            mask = np.asarray(result[s.signal]).astype(np.int64)
            out[f"sat_{s.name}"] = float(np.sum(dt[(mask >> s.bit) & 1 == 1]))
            continue
        lo, hi = lim.get(s.name, (s.low, s.high))
        x = np.asarray(result[s.signal], float)
        span = (hi - lo) if lo is not None and hi is not None else 1.0
        tol = metrics.saturation_tolerance * abs(span)
        at = np.zeros(len(x), dtype=bool)
        if lo is not None and s.side in ("both", "low"):
            at |= x <= lo + tol
        if hi is not None and s.side in ("both", "high"):
            at |= x >= hi - tol
        out[f"sat_{s.name}"] = float(np.sum(dt[at]))
    failures = 0
    for col in metrics.solver_status:
        failures += int(np.sum(~np.isin(np.asarray(result[col]).astype(np.int64), metrics.solver_ok)))
    out["solver_failures"] = float(failures)
    return out


# --------------------------------------------------------------------------- one run (worker side)
_STRUCTURES: dict[tuple[str, int], Any] = {}
_EXTRACTED: dict[tuple[str, str, int, int], str] = {}
_CACHE_DIR: list[str] = []


_CACHE_PREFIX = "mr_campaign_fmus_"


def _process_gone(pid: int) -> bool:
    """True when no process ``pid`` exists (POSIX; elsewhere never claimed)."""
    if os.name != "posix" or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:  # it exists (another user's: EPERM)
        return False
    return False


def _host_tag() -> str:
    """This host as a CRC-32 of its name (8 hex digits)."""
    return f"{zlib.crc32(socket.gethostname().encode()):08x}"


def _cache_tag() -> str:
    """``<host>_<pid>_`` of this process (the folder prefix after ``_CACHE_PREFIX``)."""
    return f"{_host_tag()}_{os.getpid()}_"


def _owner_pid(folder: Path) -> int | None:
    """Process id in an FMU folder name of this host (``None``: another host's, or no id)."""
    head = f"{_CACHE_PREFIX}{_host_tag()}_"
    pid = folder.name[len(head):].split("_", 1)[0] if folder.name.startswith(head) else ""
    return int(pid) if pid.isdigit() else None


def _sweep_stale_cache_dirs(root: str) -> list[str]:
    """Remove the FMU folders of worker processes that died without cleaning up (a crashed FMU).

    A worker removes its folder at exit; one that an FMU killed cannot.  The folder name
    carries the worker's host and process id, and a folder of this host whose process is gone
    is removed by the next worker that starts here (folders of other hosts sharing the
    folder are left alone).  Returns the folders removed.
    """
    gone = []
    for p in Path(root).glob(f"{_CACHE_PREFIX}{_host_tag()}_*_*"):
        pid = _owner_pid(p)
        if pid is not None and _process_gone(pid):
            shutil.rmtree(p, ignore_errors=True)
            gone.append(str(p))
    return gone


def _cache_dir() -> str:
    if not _CACHE_DIR:
        _sweep_stale_cache_dirs(tempfile.gettempdir())
        d = tempfile.mkdtemp(prefix=f"{_CACHE_PREFIX}{_cache_tag()}")
        _CACHE_DIR.append(d)
        atexit.register(shutil.rmtree, d, True)
    return _CACHE_DIR[0]


def _structure(system: str) -> Any:
    p = Path(system)
    key = (str(p), p.stat().st_mtime_ns if p.exists() else 0)
    if key not in _STRUCTURES:
        _STRUCTURES[key] = ssp.load(system)
    return _STRUCTURES[key]


def _extracted(element: str, path: Path) -> str:
    """The FMU of ``element`` extracted once per process.

    A pythonfmu FMU loads its modules from one place only, so every run in a
    process must use one extraction; and each element keeps its own copy, as the
    master's default does (one shared library per element: an FMU's logger
    proxy is per loaded library).
    """
    from .input_files import extract_archive

    st = path.stat()
    key = (element, str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _EXTRACTED:
        folder = tempfile.mkdtemp(dir=_cache_dir())
        try:
            _EXTRACTED[key] = str(extract_archive(path, folder, "FMU").resolve())
        except SspError as exc:
            raise SspError(f"Component {element!r}: cannot extract the FMU: {exc}") from None
    return _EXTRACTED[key]


def _folder(comp: Any) -> str:
    """The folder the worker runs ``comp``'s FMU from (its extraction, or the FMU folder itself)."""
    return str(comp.path) if comp.path.is_dir() else _extracted(comp.name, comp.path)


def _slave(comp: Any) -> Any:
    return FmuSlave(comp.name, _folder(comp))


# --------------------------------------------------------------------------- what a run depends on
_LIBRARY_SUFFIXES = (".so", ".dylib", ".dll")
_BUNDLED: dict[str, frozenset[str]] = {}
_LIBRARY_OWNERS: dict[str, set[str]] = {}
"""Mapped solver library (path) -> the elements during whose calls this process loaded it.

Kept for the process: a library loaded once stays loaded for later runs of the same FMU
wherever the FMU's code caches it, and is then still that element's."""


def _is_library(name: str) -> bool:
    return name.endswith(_LIBRARY_SUFFIXES) or ".so." in name


def _base_name(path: str) -> str:
    name = path.rsplit("/", 1)[-1]
    return name[len("memfd:"):] if name.startswith("memfd:") else name


def _bundled_libraries(folder: str) -> frozenset[str]:
    """File names of the shared libraries an FMU carries in ``resources/`` (its solvers; not its FMI binary)."""
    if folder not in _BUNDLED:
        res = Path(folder, "resources")
        _BUNDLED[folder] = frozenset(p.name for p in res.rglob("*") if _is_library(p.name)) if res.is_dir() \
            else frozenset()
    return _BUNDLED[folder]


def _mapped_files() -> list[str] | None:
    """Paths of the files mapped into this process, in map order (Linux); ``None`` where unknown."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    out: dict[str, None] = {}
    for ln in lines:
        parts = ln.split(None, 5)
        if len(parts) == 6 and parts[5].strip():
            path = parts[5].strip()
            out[path[:-len(" (deleted)")] if path.endswith(" (deleted)") else path] = None
    return list(out)


@functools.lru_cache(maxsize=1)
def _foreign_prefixes() -> tuple[str, ...]:
    """Folders whose libraries are no FMU's solver: the Python installation and the system's."""
    import site
    import sysconfig

    dirs = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix,
            *(sysconfig.get_paths().get(k, "") for k in ("purelib", "platlib", "stdlib")),
            *getattr(site, "getsitepackages", lambda: [])(), "/usr", "/lib", "/lib32", "/lib64", "/etc"}
    return tuple(str(Path(d).resolve()) + os.sep for d in dirs if d)


def _solver_libraries(folders: Sequence[str]) -> set[str] | None:
    """The mapped libraries that may be an FMU's solver libraries (``None``: the maps cannot be read).

    A library is one if an FMU of ``folders`` carries its file name in ``resources/``
    (wherever it was loaded from: the FMU's extraction, another FMU's copy of the same
    code, a private copy), or if it is loaded from outside the Python installation, the
    system and the FMUs' FMI binaries (``binaries/``): a library compiled on first use
    into a cache, or loaded from memory.  :class:`_LibraryWatch` gives a library to the
    element during whose call it was loaded.
    """
    mapped = _mapped_files()
    if mapped is None:
        return None
    names = frozenset().union(*(_bundled_libraries(f) for f in folders))
    binaries = tuple(str(Path(f, "binaries").resolve()) + os.sep for f in folders)
    foreign = _foreign_prefixes()
    out = set()
    for p in mapped:
        name = _base_name(p)
        if p.startswith("/memfd:") or name in names or (
                _is_library(name) and p.startswith("/") and not p.startswith(binaries + foreign)):
            out.add(p)
    return out


class _LibraryWatch:
    """Notes which solver libraries each element's calls load, and which it has when it ends."""

    def __init__(self, folders: Mapping[str, str]) -> None:
        self.folders = dict(folders)
        self.final: dict[str, list[str] | None] = {}
        self._depth = 0

    @contextlib.contextmanager
    def call(self, element: str) -> Iterator[None]:
        if self._depth:  # a call made from a watched call (setup -> instantiate)
            yield
            return
        self._depth += 1
        before = _solver_libraries(list(self.folders.values()))
        try:
            yield
        finally:
            self._depth -= 1
            after = _solver_libraries(list(self.folders.values()))
            if before is not None and after is not None:
                for p in after - before:
                    _LIBRARY_OWNERS.setdefault(p, set()).add(element)

    def libraries(self, element: str) -> list[str] | None:
        """File names of the solver libraries ``element`` loaded that are still loaded (None: unknown)."""
        mapped = _solver_libraries(list(self.folders.values()))
        if mapped is None:
            return None
        for p in [p for p in _LIBRARY_OWNERS if p not in mapped]:  # unloaded since: no one's any more
            del _LIBRARY_OWNERS[p]
        return sorted({_base_name(p) for p in mapped if element in _LIBRARY_OWNERS.get(p, ())})

    def close(self, element: str) -> None:
        """The instance ends (before it can release its libraries): note what it has."""
        if element not in self.final:
            self.final[element] = self.libraries(element)


class _WatchedSlave(FmuSlave):
    """An :class:`~orchestration.slave.FmuSlave` whose loading calls the run's :class:`_LibraryWatch` sees."""

    def __init__(self, name: str, path: str, watch: _LibraryWatch) -> None:
        super().__init__(name, path)
        self._watch = watch
        self._stepped = False

    def setup(self, *args: Any, **kwargs: Any) -> None:
        with self._watch.call(self.name):
            super().setup(*args, **kwargs)

    def instantiate(self) -> None:
        with self._watch.call(self.name):
            super().instantiate()

    def enter_initialization(self) -> None:
        with self._watch.call(self.name):
            super().enter_initialization()

    def exit_initialization(self) -> None:
        with self._watch.call(self.name):
            super().exit_initialization()

    def do_step(self, t: float, h: float) -> None:
        if self._stepped:
            super().do_step(t, h)
            return
        self._stepped = True  # code loaded on first use (the plant's step) loads in the first step
        with self._watch.call(self.name):
            super().do_step(t, h)

    def terminate(self) -> None:
        self._watch.close(self.name)
        super().terminate()

    def free(self) -> None:
        self._watch.close(self.name)
        super().free()


_BLAS_THREAD_GETTERS = (
    ("openblas", ("openblas_get_num_threads", "openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
                  "scipy_openblas_get_num_threads64_")),
    ("mkl_rt", ("MKL_Get_Max_Threads",)),
    ("blis", ("bli_thread_get_num_threads",)),
    ("gomp", ("omp_get_max_threads",)),
    ("libomp", ("omp_get_max_threads",)),
    ("iomp", ("omp_get_max_threads",)),
)


def _blas_threads() -> dict[str, int | None]:
    """The thread count of every BLAS and OpenMP runtime loaded in this process, by library file name."""
    out: dict[str, int | None] = {}
    mode = getattr(os, "RTLD_NOLOAD", 0) | getattr(os, "RTLD_LAZY", 0)
    for path in _mapped_files() or ():
        name = _base_name(path)
        getters = next((g for key, g in _BLAS_THREAD_GETTERS if key in name.lower()), None)
        if getters is None or not _is_library(name) or name in out:
            continue
        out[name] = None
        try:
            lib = ctypes.CDLL(path, mode=mode)  # already loaded: this loads nothing
        except OSError:
            continue
        for sym in getters:
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn.restype, fn.argtypes = ctypes.c_int, []
                out[name] = int(fn())
                break
    return out


_CODE_HASHES: dict[str, str] = {}


def _code_fingerprint() -> dict[str, str]:
    """This package's code that ran here: SHA-256 (16 hex digits) of the sources of its loaded modules.

    Each module's source is hashed the first time it is seen loaded (a worker runs the code
    it imported, whatever the files hold later)."""
    pkg = __name__.split(".")[0]
    h = hashlib.sha256()
    for name in sorted(m for m in list(sys.modules) if m == pkg or m.startswith(pkg + ".")):
        if name not in _CODE_HASHES:
            file = getattr(sys.modules.get(name), "__file__", None)
            try:
                _CODE_HASHES[name] = hashlib.sha256(Path(file).read_bytes()).hexdigest() if file else ""
            except OSError:
                _CODE_HASHES[name] = ""
        h.update(f"{name} {_CODE_HASHES[name]}\n".encode())
    return {pkg: h.hexdigest()[:16]}


def _versions() -> dict[str, str | None]:
    """Versions of :data:`VERSIONED_PACKAGES`: of the module loaded here, else of the one installed."""
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in VERSIONED_PACKAGES:
        mod = sys.modules.get(name)
        version = getattr(mod, "__version__", None) if mod is not None else None
        if version is None:
            try:
                version = metadata.version(name)
            except metadata.PackageNotFoundError:
                version = None
        out[name] = None if version is None else str(version)
    return out


def _cpus() -> int | None:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count()


def _guid(folder: str) -> str | None:
    import xml.etree.ElementTree as ET

    try:
        for _, elem in ET.iterparse(str(Path(folder, "modelDescription.xml")), events=("start",)):
            return elem.get("guid")
    except (OSError, ET.ParseError):
        return None
    return None


def _host_environment() -> dict[str, Any]:
    """What this process's results depend on, that is known before anything runs."""
    return {"host": socket.gethostname(), "platform": f"{platform.system()} {platform.machine()}",
            "python": platform.python_version(), "cpus": _cpus(), "versions": _versions(),
            "environ": {k: os.environ.get(k) for k in REPLAY_ENVIRONMENT}}


def run_environment(folders: Mapping[str, str] | None = None,
                    libraries: Mapping[str, Sequence[str] | None] | None = None) -> dict[str, Any]:
    """What a run's result depends on besides its specification, as seen by this process.

    ``host``, ``platform``, ``python``, ``cpus``; ``versions`` of :data:`VERSIONED_PACKAGES`;
    ``code``: a hash of the sources of this package's modules that ran (the master);
    ``environ``: each of :data:`REPLAY_ENVIRONMENT` (``None``: unset); ``blas_threads``: the
    thread count of each BLAS / OpenMP runtime loaded (by library file name; read from the
    library); and per element of the run (``folders``: element -> FMU folder): ``fmus`` (the
    FMU's GUID), ``libraries`` (the solver libraries it loaded that were still loaded when it
    ended, by file name: the names carry a hash of their content) and ``backends``:
    ``"compiled"`` (it loaded a solver library), ``"interpreted"`` (it carries solver libraries
    and loaded none), ``"none"`` (it carries none) or ``"unknown"`` (the loaded libraries cannot
    be read here: Linux only).  Where the FMUs' code keeps a library loaded across runs, the
    libraries of a row are those its element's runs in the worker loaded so far.
    """
    env = _host_environment()
    env["code"] = _code_fingerprint()
    env["blas_threads"] = _blas_threads()
    folders = dict(folders or {})
    libraries = dict(libraries or {})
    env["fmus"] = {e: _guid(f) for e, f in sorted(folders.items())}
    env["libraries"], env["backends"] = {}, {}
    for e, f in sorted(folders.items()):
        libs = libraries.get(e)
        env["libraries"][e] = None if libs is None else list(libs)
        env["backends"][e] = ("unknown" if libs is None else "compiled" if libs
                              else "interpreted" if _bundled_libraries(f) else "none")
    return env


def _summaries(env: Mapping[str, Any]) -> dict[str, str]:
    """The readable columns ``backends``, ``versions`` and ``threads`` of a row's environment."""
    backends = ", ".join(f"{e} {b}" for e, b in sorted((env.get("backends") or {}).items()))
    versions = ", ".join([f"python {env.get('python')}",
                          *(f"{k} {v}" for k, v in (env.get("versions") or {}).items())])
    variables = " ".join(f"{k}={v}" for k, v in (env.get("environ") or {}).items()
                         if k in THREAD_ENVIRONMENT and v is not None) or "no thread variables set"
    loaded = ", ".join(f"{k} {v}" for k, v in sorted((env.get("blas_threads") or {}).items()))
    threads = f"{variables}; {loaded or 'no BLAS loaded'}; {env.get('cpus')} CPUs"
    return {"backends": backends, "versions": versions, "threads": threads}


def recorded_environment(row: Mapping[str, Any]) -> dict[str, Any] | None:
    """The environment a row recorded (:func:`run_environment`); ``None`` for a row without one."""
    text = row.get("environment")
    if not text:
        return None
    try:
        env = json.loads(text)
    except (TypeError, ValueError):
        return None
    return env if isinstance(env, dict) else None


def environment_differences(recorded: Mapping[str, Any], here: Mapping[str, Any]) -> list[str]:
    """What differs between a run's recorded environment and another's (keys absent from ``here``
    are not compared), one readable line each."""
    out = []
    for key, what in (("host", "host"), ("platform", "platform"), ("python", "Python"), ("cpus", "CPUs")):
        if key in here and recorded.get(key) != here.get(key):
            out.append(f"{what}: {recorded.get(key)} in the run, {here.get(key)} here")
    for key, what in (("versions", "version of {}"), ("code", "sources of {}"), ("environ", "{}"),
                      ("blas_threads", "threads of {}"),
                      ("fmus", "FMU {} (GUID)"), ("backends", "back end of {}"),
                      ("libraries", "solver libraries of {}")):
        if key not in here:
            continue
        a, b = recorded.get(key) or {}, here.get(key) or {}
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                x, y = (("unset" if v is None else v) if key == "environ" else v for v in (a.get(k), b.get(k)))
                out.append(f"{what.format(k)}: {x} in the run, {y} here")
    return out


def _base_row(spec: RunSpec) -> dict[str, Any]:
    row: dict[str, Any] = {"run_id": spec.run_id, "variant": spec.variant, "sample": spec.sample,
                           "seed": spec.seed, "status": STATUS_FAILED, "error": ""}
    row.update({c: math.nan for c in spec.metrics.columns()})
    row.update({"sim_time": 0.0, "steps": 0, "wall_time": math.nan, "worker": ""})
    row.update({"backends": "", "versions": "", "threads": "", "environment": ""})
    row.update(dict(spec.parameters))
    row["spec"] = spec.to_json()
    return row


RUN_STARTED = "microraptor-run-started"
"""The event topic on which a run tells the client when and where it started (for ``run_timeout``)."""


def _announce_start(worker: str) -> None:
    try:
        from distributed import get_worker

        w = get_worker()
    except (ImportError, ValueError):  # not in a Dask worker (a replay, a test)
        return
    w.log_event(RUN_STARTED, {"key": w.get_current_task(), "address": w.address, "worker": worker,
                              "host": socket.gethostname(), "pid": os.getpid()})


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Run one co-simulation of a campaign and return its row; never raises for a failed run.

    The row holds the run's identity and seed, ``status`` (``"ok"``, ``"failed"`` or
    ``"ended early"``), ``error`` (empty on success; for a run an FMU ended, when and at
    whose request), the metric columns (computed from what was recorded, also for a run
    that failed midway), the simulated time (s), the steps, the wall time
    (s) and the worker's resident memory after it (``worker_rss_mib``, MiB), the worker
    (host:pid), every parameter value set, and ``spec`` (JSON); and what
    the result depends on besides ``spec``, as this process sees it: ``environment``
    (JSON, :func:`run_environment`) and its readable summary ``backends``, ``versions``,
    ``threads``.  ``wall_time`` is a wall-clock diagnostic (:data:`WALL_CLOCK_COLUMNS`).
    """
    from .run import RunFailed, simulate

    t0 = _time.perf_counter()
    row = _base_row(spec)
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    _announce_start(row["worker"])
    result = None
    watch = _LibraryWatch({})
    try:
        structure = _structure(spec.system)
        origin = f"campaign {spec.campaign!r} run {spec.run_id}"
        values = [ssp.ParameterValue(n, "auto", v, None, origin) for n, v in spec.bindings]
        structure = structure.with_parameters(values)
        variables: dict[str, list[str]] = {}
        for s in spec.metrics.signals():
            element, _, local = s.partition(".")
            variables.setdefault(element, []).append(local)
        watch.folders.update({c.name: _folder(c) for c in structure.components})
        try:
            run = simulate(structure, stop_time=spec.stop_time, step_size=spec.step_size,
                           algorithm=spec.algorithm, variables=variables or None, progress=False,
                           slave_factory=lambda comp: _WatchedSlave(comp.name, _folder(comp), watch))
            result, summary = run.result, run.summary
            row["status"] = STATUS_OK if run.ended_early is None else STATUS_ENDED_EARLY
            if run.ended_early is not None:
                row["error"] = run.ended_early.status
        except RunFailed as exc:
            result, summary = exc.partial.result, exc.partial.summary
            row["error"] = " ".join(str(exc).split())
        row["sim_time"], row["steps"] = summary.simulated_time, summary.steps
    except Exception as exc:  # a failed run is a row, not a crashed campaign
        row["status"] = STATUS_FAILED
        row["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    if result is not None and len(result):
        try:
            row.update(compute_metrics(result, spec.metrics, spec.saturation_limits))
        except Exception as exc:
            row["status"] = STATUS_FAILED
            prefix = row["error"] + "; " if row["error"] else ""
            row["error"] = f"{prefix}metrics: {type(exc).__name__}: {exc}"
    try:
        env = run_environment(watch.folders, {e: watch.final[e] if e in watch.final else watch.libraries(e)
                                              for e in watch.folders})
        row.update(_summaries(env), environment=json.dumps(env, sort_keys=True))
    except Exception as exc:  # never lose the run's row for its record of the environment
        row["environment"] = json.dumps({"error": f"{type(exc).__name__}: {exc}"})
    row["wall_time"] = _time.perf_counter() - t0
    row["worker_rss_mib"] = _resident_mib()
    return row


def _resident_mib() -> float:
    """This process's resident memory (MiB) now: Linux's VmRSS, elsewhere the peak (getrusage)."""
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS:"))
    except (OSError, StopIteration):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def failed_row(spec: RunSpec, error: BaseException | str) -> dict[str, Any]:
    """The row of a run that produced no row of its own (its worker died, the task was lost)."""
    row = _base_row(spec)
    if not isinstance(error, str):
        error = f"{type(error).__name__}: {' '.join(str(error).split())}"
    row["error"] = error
    return row


# --------------------------------------------------------------------------- the results table
def _row_of(row_or_table: Mapping[str, Any] | str | Path, run_id: int | None) -> Mapping[str, Any]:
    if isinstance(row_or_table, str | Path):
        rows = [r for r in read_table(row_or_table) if r["run_id"] == run_id]
        if not rows:
            raise CampaignError(f"{row_or_table}: no run with run_id {run_id}")
        return rows[0]
    return row_or_table


def _replay_environ(recorded: Mapping[str, Any] | None) -> dict[str, str]:
    """This process's environment with each of :data:`REPLAY_ENVIRONMENT` as the run had it."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)  # this package importable in the child
    env["PYTHONPATH"] = os.pathsep.join([root, *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
    if recorded is not None:
        for k, v in (recorded.get("environ") or {}).items():
            if k not in REPLAY_ENVIRONMENT:
                continue
            if v is None:
                env.pop(k, None)
            else:
                env[k] = str(v)
    return env


def _replay_child(spec_file: str, row_file: str) -> int:
    """Entry of the fresh replay process: run the spec in ``spec_file``, write its row to ``row_file``."""
    row = execute_run(RunSpec.from_json(Path(spec_file).read_text(encoding="utf-8")))
    Path(row_file).write_text(json.dumps(row), encoding="utf-8")
    return 0


def _execute_in_fresh_process(spec: RunSpec, environ: Mapping[str, str]) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="mr_replay_") as tmp:
        spec_file, row_file = Path(tmp, "spec.json"), Path(tmp, "row.json")
        spec_file.write_text(spec.to_json(), encoding="utf-8")
        code = (f"import sys; from {__name__} import _replay_child; "
                "sys.exit(_replay_child(sys.argv[1], sys.argv[2]))")
        proc = subprocess.run([sys.executable, "-X", "faulthandler", "-c", code, str(spec_file), str(row_file)],
                              env=dict(environ), capture_output=True, text=True)
        tail = " ".join((proc.stderr or proc.stdout or "").split())[-1500:]
        if not row_file.is_file():
            raise CampaignError(f"replay of run {spec.run_id}: the replay process ended with status "
                                f"{proc.returncode} before writing its row: {tail}")
        row = json.loads(row_file.read_text(encoding="utf-8"))
        # a process that wrote its row and then failed (a crash in native code at exit) still ran
        # the whole run: its row stands, and the failure is told (replay_exit)
        row["replay_exit"] = "" if proc.returncode == 0 else f"status {proc.returncode} after writing its row: {tail}"
        return row


def replay(row_or_table: Mapping[str, Any] | str | Path, run_id: int | None = None, *,
           fresh_process: bool = True, strict: bool = False) -> dict[str, Any]:
    """Run one recorded run again, alone; return its new row.

    ``row_or_table`` is a row of a results table, or the table's path with ``run_id``.

    By default the run goes to a fresh Python process (this interpreter) whose
    :data:`REPLAY_ENVIRONMENT` variables are as the row recorded them (set, or unset):
    thread counts are read when BLAS loads, so only a new process can take the row's.
    With ``fresh_process=False`` it runs here, as this process is (for the project's
    Python FMUs: a process that has not imported the source checkout's ``microraptor``).

    What the replay cannot make the same is named: the row's host, CPUs, Python and
    package versions are compared before the run with this host's; after it, the
    replay's whole recorded environment (thread counts of the loaded BLAS libraries,
    back ends and solver libraries of each FMU, FMU GUIDs) with the row's
    (:func:`environment_differences`).  Each difference is a :class:`ReplayWarning`
    (and listed in the new row's ``replay_differences``), or with ``strict=True`` a
    :class:`CampaignError` (before the run, for what is known then).  A row without
    a recorded environment (an older table) is replayed in this process's environment,
    with a warning (an error with ``strict``).  A replay process that fails after it
    wrote its row (a crash in native code at exit) gives that row, with the failure in
    ``replay_exit`` and a :class:`ReplayWarning`; one that fails before is an error.
    """
    row = _row_of(row_or_table, run_id)
    spec = RunSpec.from_json(row["spec"])
    recorded = recorded_environment(row)
    if recorded is None:
        before = ["the row records no environment (a table written before rows recorded it): its thread "
                  "settings and back ends are unknown, this process's are used"]
    else:
        here = _host_environment()
        if fresh_process:
            here.pop("environ")  # the fresh process gets the row's
        before = environment_differences(recorded, here)
    where = f"replay of run {spec.run_id}"
    if before and strict:
        raise CampaignError(f"{where}: cannot reproduce the run's environment: {'; '.join(before)}")
    for text in before:
        warnings.warn(f"{where}: {text}", ReplayWarning, stacklevel=2)
    new = (_execute_in_fresh_process(spec, _replay_environ(recorded)) if fresh_process
           else execute_run(spec))
    new.setdefault("replay_exit", "")
    if new["replay_exit"]:
        warnings.warn(f"{where}: the replay process failed at exit, {new['replay_exit']}", ReplayWarning,
                      stacklevel=2)
    after: list[str] = []
    if recorded is not None:
        mine = recorded_environment(new) or {}
        after = [d for d in environment_differences(recorded, mine) if d not in before]
        if after and strict:
            raise CampaignError(f"{where}: ran in another environment than the run's: {'; '.join(after)}")
        for text in after:
            warnings.warn(f"{where}: {text}", ReplayWarning, stacklevel=2)
    new["replay_differences"] = "; ".join(before + after)
    return new


def wall_clock_columns(metrics: Metrics) -> tuple[str, ...]:
    """The columns of a row that are wall-clock diagnostics, never compared bit for bit.

    :data:`WALL_CLOCK_COLUMNS` (the run's ``wall_time``, the worker's memory) and every metric computed from a
    signal named ``*_solve_time`` (:data:`WALL_CLOCK_SIGNAL_SUFFIXES`: the allocator's
    solve times), such as ``peak_<name>`` of ``Allocator.stage2_solve_time``.
    """
    def clock(signal: str) -> bool:
        return signal.endswith(WALL_CLOCK_SIGNAL_SUFFIXES)

    cols = list(WALL_CLOCK_COLUMNS)
    if any(clock(s) for s in (*metrics.tracking_actual, *metrics.tracking_reference)):
        cols += ["track_rms", "track_max"]
    cols += [f"peak_{n}" for n, s in metrics.peaks if clock(s)]
    cols += [f"sat_{s.name}" for s in metrics.saturation
             if clock(s.signal) or any(isinstance(x, str) and clock(x) for x in (s.low, s.high))]
    if any(clock(s) for s in metrics.solver_status):
        cols.append("solver_failures")
    return tuple(cols)


def same_metrics(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """Names of the metric and status columns in which two rows of one run differ, bit for bit
    (NaN equals NaN); the wall-clock columns (:func:`wall_clock_columns`) are not compared."""
    metrics = RunSpec.from_json(a["spec"]).metrics
    skip = set(wall_clock_columns(metrics))
    diff = []
    for c in ("status", "error", "steps", "sim_time", *metrics.columns()):
        if c in skip:
            continue
        x, y = a.get(c), b.get(c)
        if isinstance(x, float) and isinstance(y, float):
            if not (math.isnan(x) and math.isnan(y)) and x.hex() != y.hex():  # -0.0 is not 0.0
                diff.append(c)
        elif x != y:
            diff.append(c)
    return diff


# --------------------------------------------------------------------------- the campaign (client side)
def local_cluster(workers: int | None = None, **kwargs: Any) -> Any:
    """A ``dask.distributed`` local cluster of ``workers`` processes (default: CPU count), one task each.

    The workers inherit this process's BLAS/OpenMP thread settings: Dask's default
    ``pre-spawn-environ`` (one thread each) is applied without its thread variables.  Dask's
    statistical profiler is off in them (its trees grew with every run).
    The nannies write what remains of it into *this* process's environment before each
    spawn; it is put back as it was once the cluster is up (and, by :func:`run_campaign`,
    once the campaign ends), so that nothing a later child of this process inherits
    depends on a campaign having run here.
    """
    import dask
    from distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    opts: dict[str, Any] = {"n_workers": n, "threads_per_worker": 1, "processes": True,
                            "dashboard_address": ":0", "silence_logs": 40}
    opts.update(kwargs)
    saved = _nanny_environment()
    # the nannies read this when made and apply it before every (re)spawn: no thread settings
    spawn = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
             if k not in THREAD_ENVIRONMENT}
    # Dask's statistical profiler samples a worker's stacks every 10 ms and keeps the trees for
    # an hour; every FMU instance runs code from a folder of its own, so no two runs' frames
    # merge and a worker grew by about 1.5 MiB a run.  The workers take this config with them.
    settings: dict[str, Any] = {"distributed.nanny.pre-spawn-environ": spawn,
                                "distributed.worker.profile.enabled": False}
    if opts.get("local_directory"):  # the scheduler's and nannies' scratch space too, not TMPDIR's
        settings["temporary-directory"] = opts["local_directory"]
    try:
        with dask.config.set(settings):
            return LocalCluster(**opts)
    finally:
        _restore_environment(saved)


NANNY_ENVIRONMENT = (*THREAD_ENVIRONMENT, "MALLOC_TRIM_THRESHOLD_", "PYTHONHASHSEED")
"""What distributed's nannies write into the environment of the process that starts them
(``pre-spawn-environ``, and a hash seed) before each spawn, and never put back."""


def _nanny_environment() -> dict[str, str | None]:
    return {k: os.environ.get(k) for k in NANNY_ENVIRONMENT}


def _restore_environment(saved: Mapping[str, str | None]) -> None:
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _worker_count(client: Any) -> int:
    try:
        info = client.scheduler_info(n_workers=-1)
    except TypeError:  # older distributed lists every worker
        info = client.scheduler_info()
    return len(info["workers"])


def run_campaign(
    campaign: Campaign,
    *,
    output: str | Path | None = None,
    client: Any = None,
    scheduler: str | None = None,
    workers: int | None = None,
    runs: int | None = None,
    progress: bool | None = None,
    report: bool = True,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    resume: bool = False,
) -> CampaignResult:
    """Run every run of ``campaign`` as a Dask task and gather one results table.

    Parameters
    ----------
    output
        Folder for ``<name>.parquet`` (and the report); ``None`` writes nothing.  The
        table is written as rows finish, to ``<name>.parquet.partial``, and renamed when
        the campaign ends (its ``microraptor.campaign_status`` says whether complete).
    client, scheduler, workers
        An existing ``distributed.Client``; else a scheduler address (``tcp://host:8786``)
        to connect to; else a new local cluster of ``workers`` processes, closed at the end.
        Workers of an existing cluster must see the system's files under the same path.
    runs
        Runs per variant (default: the campaign's).
    progress
        A progress bar over the runs (``None``: on a terminal).
    report
        Write the summary report and plots next to the table.
    resume
        Keep the rows of the table already in ``output`` (or of its ``.partial`` file, which
        a killed campaign leaves) and run only the planned runs it lacks; a kept row whose
        specification is not the planned run's is refused.

    SIGINT or SIGTERM (in the main thread) cancels the runs not yet finished, keeps every
    finished row and returns with ``interrupted`` set.
    """
    from distributed import Client

    from .interrupts import held
    from .output_files import table_partial

    # distributed sets its loggers to INFO when imported; below the host's own level (the command
    # line logs errors only unless told -v) its cluster start and shutdown chatter stays out.
    root = logging.getLogger().getEffectiveLevel()
    if root > logging.INFO:
        logging.getLogger("distributed").setLevel(root)
    planned = plan(campaign, runs)
    table_path = Path(output) / f"{campaign.name}.parquet" if output is not None else None
    partial = table_partial(table_path) if table_path is not None else None
    rows: dict[int, dict[str, Any]] = _resumed_rows(planned, table_path) if resume and table_path else {}
    kept = set(rows)
    specs = (s for s in planned if s.run_id not in kept)  # made as they are submitted
    missing = len(planned) - len(kept)

    def ordered() -> tuple[dict[str, Any], ...]:
        return tuple(rows[i] for i in sorted(rows))  # run ids are the plan's order

    own_cluster = own_client = None
    scratch: str | None = None
    nanny_environment = _nanny_environment()  # a restarted worker's nanny sets it again
    t0 = _time.perf_counter()
    n_workers = 0
    with held() as signals:
        try:
            if missing and client is None:
                if scheduler is not None:
                    client = own_client = Client(scheduler)
                else:  # its workers' scratch folder is removed with it (Dask leaves its own behind)
                    scratch = tempfile.mkdtemp(prefix="microraptor_dask_")
                    own_cluster = local_cluster(workers, local_directory=scratch)
                    client = own_client = Client(own_cluster)
            n_workers = _worker_count(client) if client is not None else 0
            if missing:
                _gather(client, campaign, specs, missing, n_workers, rows, signals, progress,
                        lambda row: _row_written(row, on_row, partial, ordered(), campaign))
        finally:
            if own_client is not None:
                own_client.close()
            if own_cluster is not None:
                own_cluster.close()
            if scratch is not None:
                shutil.rmtree(scratch, ignore_errors=True)
            _restore_environment(nanny_environment)
    wall = _time.perf_counter() - t0
    done = ordered()
    table = report_path = None
    if table_path is not None and partial is not None:
        status = "complete" if len(done) == len(planned) else f"interrupted: {len(done)} of {len(planned)} runs"
        write_table(done, partial, campaign, status)
        partial.replace(table_path)
        table = table_path
        if report and signals.received is None:
            from .campaign_report import write_report

            report_path = write_report(table, Path(output))  # type: ignore[arg-type]
    return CampaignResult(campaign, done, table, report_path, wall, n_workers, len(planned), signals.received)


def _gather(client: Any, campaign: Campaign, specs: Iterator[RunSpec], count: int, n_workers: int,
            rows: dict[int, dict[str, Any]], signals: Any, progress: bool | None,
            on_row: Callable[[dict[str, Any]], None]) -> None:
    """Submit the ``count`` runs of ``specs``, put each row in ``rows`` as it finishes; stop at a noted signal.

    Runs are submitted as earlier ones finish, a few per worker (of ``n_workers``) at a time, so neither this
    process nor the scheduler ever holds more than that many runs' specifications.

    The wait is a poll, not a blocking ``as_completed``, so a signal is acted on within a
    fraction of a second; the runs not yet finished are then cancelled.  A run still
    going ``campaign.run_timeout`` s after it started (each run announces its start,
    :data:`RUN_STARTED`) is cancelled, its worker process restarted by its nanny (the
    one way to stop code stuck in an FMU: killed, on this host), and its row recorded as
    ``timeout``.
    """
    from distributed import wait
    from tqdm import tqdm

    t0 = _time.perf_counter()
    window = max(4 * n_workers, 8)
    by_key: dict[str, RunSpec] = {}
    pending: set[Any] = set()

    def submit() -> None:
        for s in itertools.islice(specs, max(window - len(pending), 0)):
            fut = client.submit(execute_run, s, pure=False,
                                key=f"{campaign.name}-run-{s.run_id}-{os.getpid()}-{t0}")
            by_key[fut.key] = s
            pending.add(fut)

    bar = tqdm(total=count, unit="run", desc=campaign.name, leave=True,
               disable=None if progress is None else not progress, file=sys.stderr)
    failed = 0
    started: dict[str, tuple[float, dict[str, Any]]] = {}
    submit()
    try:
        while pending:
            if signals.received is not None:
                client.cancel(list(pending))
                return
            for fut in _overdue(client, campaign.run_timeout, pending, started):
                pending.discard(fut)
                row = _timeout_row(by_key.pop(fut.key), campaign.run_timeout, started[fut.key][1])
                rows[row["run_id"]] = row
                failed += 1
                bar.update(1)
                on_row(row)
            try:
                finished = wait(list(pending), timeout=0.25, return_when="FIRST_COMPLETED").done
            except TimeoutError:  # none finished in the time
                continue
            for fut in finished:
                pending.discard(fut)
                spec = by_key.pop(fut.key)
                try:
                    row = fut.result()
                except Exception as exc:  # the task itself was lost (worker died)
                    row = failed_row(spec, exc)
                rows[spec.run_id] = row
                failed += row["status"] in FAILURES
                bar.set_postfix(failed=failed, refresh=False)
                bar.update(1)
                on_row(row)
                fut.release()
            submit()
    finally:
        bar.close()


def _overdue(client: Any, limit: float | None, pending: set[Any],
             started: dict[str, tuple[float, dict[str, Any]]]) -> list[Any]:
    """The pending futures running for more than ``limit`` s: cancelled, their workers restarted."""
    if limit is None:
        return []
    for when, msg in client.get_events(RUN_STARTED):
        if isinstance(msg, dict) and msg.get("key") not in started:
            started[msg["key"]] = (when, msg)
    now = _time.time()
    late = [f for f in pending if f.key in started and now - started[f.key][0] > limit]
    if late:
        client.cancel(late)
        remote = set()
        for f in late:  # a worker of this host is killed (its nanny starts another at once)
            msg = started[f.key][1]
            if msg.get("host") == socket.gethostname() and isinstance(msg.get("pid"), int):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(msg["pid"], signal.SIGKILL)
            else:
                remote.add(msg["address"])
        if remote:  # elsewhere, its nanny is asked to restart it
            try:
                client.restart_workers(sorted(remote), raise_for_error=False)
            except Exception as exc:  # a worker already gone: the scheduler forgets it anyway
                logging.getLogger(__name__).warning("restarting worker(s) %s after a timeout failed: %s",
                                                    ", ".join(sorted(remote)), exc)
    return late


def _timeout_row(spec: RunSpec, limit: float | None, started: Mapping[str, Any]) -> dict[str, Any]:
    row = failed_row(spec, "")
    row["status"] = STATUS_TIMEOUT
    row["worker"] = started.get("worker", "")
    row["error"] = (f"no result within the run timeout of {limit:g} s: the run was cancelled and its worker "
                    f"process ({row['worker']}) restarted")
    row["wall_time"] = limit
    return row


def _row_written(row: dict[str, Any], on_row: Callable[[dict[str, Any]], None] | None, partial: Path | None,
                 done: Sequence[Mapping[str, Any]], campaign: Campaign) -> None:
    if partial is not None:
        write_table(done, partial, campaign, f"running: {len(done)} runs finished")
    if on_row is not None:
        on_row(row)


def _resumed_rows(planned: Plan, table: Path) -> dict[int, dict[str, Any]]:
    """The rows of ``table`` (else of its ``.partial`` file) that ``planned`` runs would give again."""
    from .output_files import table_partial

    source = table if table.exists() else table_partial(table)
    if not source.exists():
        return {}
    kept: dict[int, dict[str, Any]] = {}
    for r in read_table(source):
        run_id = int(r["run_id"])
        spec = planned[run_id] if 0 <= run_id < len(planned) else None
        if spec is None or r.get("spec") != spec.to_json():
            raise CampaignError(f"{source}: run {r['run_id']} is not a run of this campaign as planned "
                                "(another campaign file, run count or system): resume into another folder")
        kept[run_id] = r
    return kept


# --------------------------------------------------------------------------- command line
def _run_count(text: str) -> int:
    """``--runs``: a whole number, at least 1 (argparse turns the ValueError into a usage error)."""
    n = int(text)
    if n < 1:
        raise ValueError(text)
    return n


def add_parser(sub: Any) -> None:
    """Add ``campaign run | replay | report`` to the ``microraptor`` command line."""
    c = sub.add_parser("campaign", help="Monte Carlo campaigns on Dask: run, replay one run, report")
    csub = c.add_subparsers(dest="campaign_command", required=True)
    r = csub.add_parser("run", help="run a campaign file (TOML)")
    r.add_argument("file", help="campaign file (TOML)")
    r.add_argument("--output-dir", help="folder of the table and report (default: <campaign name>/)")
    r.add_argument("--runs", type=_run_count, help="runs per variant, at least 1 (default: the file's)")
    r.add_argument("--stop-time", type=float, help="stop time of every run in s (default: the file's)")
    r.add_argument("--workers", type=int, help="local worker processes (default: the CPU count)")
    r.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:port)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--no-report", action="store_true", help="table only, no report")
    r.add_argument("--run-timeout", type=float, help="s of wall clock a run may take, after which its worker "
                                                     "process is restarted and its row is a timeout "
                                                     "(default: the file's run_timeout, else none)")
    r.add_argument("--resume", action="store_true",
                   help="keep the rows already in the output folder's table and run only the others")
    p = csub.add_parser("replay", help="run one row of a results table again, in a fresh process with the "
                                       "row's thread settings, and compare its metrics")
    p.add_argument("table", help="results table (.parquet)")
    p.add_argument("run_id", type=int)
    p.add_argument("--strict", action="store_true",
                   help="refuse to replay where the row's environment (versions, host, back ends, thread "
                        "counts) cannot be reproduced, instead of warning")
    q = csub.add_parser("report", help="summary report and plots of a results table")
    q.add_argument("table")
    q.add_argument("--output-dir", help="default: the table's folder")


def main(args: argparse.Namespace) -> int:
    """Run a ``campaign`` subcommand; return the exit status."""
    if args.campaign_command == "run":
        camp = load_campaign(args.file)
        if args.stop_time is not None:
            camp = dataclasses.replace(camp, stop_time=args.stop_time)
        if args.run_timeout is not None:
            timeout = positive_seconds(args.run_timeout, f"--run-timeout {args.run_timeout:g}")
            camp = dataclasses.replace(camp, run_timeout=timeout)
        out = Path(args.output_dir or camp.name)
        res = run_campaign(camp, output=out, scheduler=args.scheduler, workers=args.workers, runs=args.runs,
                           progress=False if args.no_progress else None, report=not args.no_report,
                           resume=args.resume)
        if res.interrupted is not None:
            print(f"microraptor: interrupted: {len(res.rows)} of {res.planned} runs finished, kept in {res.table}; "
                  "--resume runs the others", file=sys.stderr)
            return 128 + res.interrupted
        n_failed = len(res.failed)
        print(f"{camp.name}: {len(res.rows)} runs ({n_failed} failed) in {res.wall_time:.1f} s on "
              f"{res.workers} worker(s), {res.runs_per_minute:.1f} runs/min")
        for r in res.failed:
            print(f"  run {r['run_id']} ({r['variant']}, sample {r['sample']}): {r['error']}")
        print(f"table: {res.table}")
        if res.report is not None:
            print(f"report: {res.report}")
        return 0
    if args.campaign_command == "replay":
        rows = [r for r in read_table(args.table) if r["run_id"] == args.run_id]
        if not rows:
            raise CampaignError(f"{args.table}: no run with run_id {args.run_id}")
        with warnings.catch_warnings():  # printed below, once each
            warnings.simplefilter("ignore", ReplayWarning)
            new = replay(rows[0], strict=getattr(args, "strict", False))
        diff = same_metrics(rows[0], new)
        spec_metrics = RunSpec.from_json(rows[0]["spec"]).metrics
        clock = wall_clock_columns(spec_metrics)
        for c in ("status", *spec_metrics.columns()):
            note = "  (wall clock: not compared)" if c in clock else ""
            print(f"{c:<20s} {rows[0][c]!s:>24s} {new[c]!s:>24s}{note}")
        for text in filter(None, new.get("replay_differences", "").split("; ")):
            print(f"warning: replay of run {args.run_id}: {text}", file=sys.stderr)
        if new.get("replay_exit"):
            print(f"warning: replay of run {args.run_id}: the replay process failed at exit, {new['replay_exit']}",
                  file=sys.stderr)
        if diff:
            print(f"replay of run {args.run_id} differs in: {', '.join(diff)}", file=sys.stderr)
            return 1
        print(f"replay of run {args.run_id}: identical metrics")
        return 0
    from .campaign_report import write_report

    path = write_report(args.table, args.output_dir or Path(args.table).parent)
    print(f"report: {path}")
    return 0


__all__ = [
    "NANNY_ENVIRONMENT", "REPLAY_ENVIRONMENT", "THREAD_ENVIRONMENT", "WALL_CLOCK_COLUMNS", "WALL_CLOCK_SIGNAL_SUFFIXES",
    "Campaign", "CampaignError", "CampaignResult", "Dispersion", "Metrics", "ReplayWarning", "RunSpec",
    "Saturation", "Variant",
    "campaign_from_dict", "compute_metrics", "environment_differences", "execute_run", "failed_row",
    "load_campaign", "local_cluster", "plan", "read_table", "recorded_environment", "replay", "run_campaign",
    "run_environment", "run_seed", "same_metrics", "wall_clock_columns", "write_table",
]
