"""What a campaign is made of: dispersions, variants, metrics, run specifications, results, row statuses."""

from __future__ import annotations

import dataclasses
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchestration.errors import OrchestrationError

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
