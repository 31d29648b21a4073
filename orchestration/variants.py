"""The paper's simulation variants as SSP descriptions (one system structure, several parameter sets).

``python -m orchestration.variants`` rewrites the sources in ``ssp/``:

* ``ssp/<variant>/SystemStructure.ssd``: the four-unit closed loop (scenario,
  controller, allocator, plant; docs/readings.md, section 8), its FMUs and SSV files named as
  ``resources/...`` (the layout of an ``.ssp`` archive);
* ``ssp/*.ssv``: the parameter sets (scenario choice and disturbance, initial
  state of the plant) and the allocator's two weight strategies, each setting
  every allocation parameter of the Allocator FMU to one strategy of
  ``microraptor/data/allocation.toml`` (the tests check the committed files).

The build (``microraptor build``: :mod:`orchestration.build`) packs each variant
with the FMUs and its SSV files into ``build/ssp/<variant>.ssp`` and an
unpacked copy next to it.  The SSDs stay in the libcosim subset (one SSV binding
per component).
"""

from __future__ import annotations

import argparse
import shutil
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from .ssd_writer import BoundSpec, closed_loop_ssd, write_ssd, write_ssv

ROOT = Path(__file__).resolve().parent.parent
SSP = ROOT / "ssp"
COMPONENTS = ("Scenario", "Controller", "Allocator", "Plant")
DISTURBANCE_SEED = 2024

# Parameter sets: file name -> {parameter: value} (SI units, FMU parameter names).
PARAMETER_SETS: dict[str, dict[str, float | int | bool]] = {
    "scenario_example1.ssv": {"scenario": 1, "disturbance_on": False, "seed": DISTURBANCE_SEED,
                              "fan_schedule": False},
    "scenario_example1_disturbed.ssv": {"scenario": 1, "disturbance_on": True, "seed": DISTURBANCE_SEED,
                                        "fan_schedule": False},
    "scenario_example1_fan_schedule.ssv": {"scenario": 1, "disturbance_on": False, "seed": DISTURBANCE_SEED,
                                           "fan_schedule": True},
    "scenario_example1_fan_schedule_disturbed.ssv": {"scenario": 1, "disturbance_on": True,
                                                     "seed": DISTURBANCE_SEED, "fan_schedule": True},
    "scenario_example2.ssv": {"scenario": 2, "disturbance_on": False, "seed": DISTURBANCE_SEED,
                              "fan_schedule": False},
    # Start on the reference, trimmed (docs/readings.md): Example 1 at (1, 0, -2) m/s from the origin,
    # Example 2 at 5 m/s north, 40 m up.
    "plant_example1.ssv": {"vx0": 1.0, "vy0": 0.0, "vz0": -2.0, "x0": 0.0, "y0": 0.0, "z0": 0.0,
                           "trim_fan_on": True},
    "plant_example2.ssv": {"vx0": 5.0, "vy0": 0.0, "vz0": 0.0, "x0": 0.0, "y0": 0.0, "z0": -40.0,
                           "trim_fan_on": True},
}
PARAMETER_UNITS = {"vx0": "m/s", "vy0": "m/s", "vz0": "m/s", "x0": "m", "y0": "m", "z0": "m"}

# Physical envelope: a run that leaves it has diverged (the master stops with a clear message).
ENVELOPE = (
    BoundSpec("Plant", "V", None, 80.0),
    BoundSpec("Plant", "z", -2000.0, 500.0),
    BoundSpec("Plant", "p", -20.0, 20.0),
    BoundSpec("Plant", "q", -20.0, 20.0),
    BoundSpec("Plant", "r", -20.0, 20.0),
)


@dataclass(frozen=True)
class Variant:
    """One runnable configuration: name, title, parameter set per component, stop time (s)."""

    name: str
    title: str
    parameter_sets: dict[str, str] = field(default_factory=dict)
    stop_time: float = 280.0
    step_size: float = 0.01


VARIANTS: tuple[Variant, ...] = (
    Variant("example1_strategy1", "Example 1, strategy 1 (small attitude), no disturbance",
            {"Scenario": "scenario_example1.ssv", "Allocator": "allocator_strategy1.ssv",
             "Plant": "plant_example1.ssv"}),
    Variant("example1_strategy1_disturbed", "Example 1, strategy 1, Eq. 22 disturbance",
            {"Scenario": "scenario_example1_disturbed.ssv", "Allocator": "allocator_strategy1.ssv",
             "Plant": "plant_example1.ssv"}),
    Variant("example1_strategy2", "Example 1, strategy 2 (less fan and nozzle), fan off 60-130 s",
            {"Scenario": "scenario_example1_fan_schedule.ssv", "Allocator": "allocator_strategy2.ssv",
             "Plant": "plant_example1.ssv"}),
    Variant("example1_strategy2_disturbed", "Example 1, strategy 2, Eq. 22 disturbance",
            {"Scenario": "scenario_example1_fan_schedule_disturbed.ssv",
             "Allocator": "allocator_strategy2.ssv", "Plant": "plant_example1.ssv"}),
    Variant("example2", "Example 2, lateral manoeuvre in transition flight, strategy 1",
            {"Scenario": "scenario_example2.ssv", "Allocator": "allocator_strategy1.ssv",
             "Plant": "plant_example2.ssv"}, stop_time=40.0),
)


def variant(name: str) -> Variant:
    for v in VARIANTS:
        if v.name == name:
            return v
    raise KeyError(f"unknown variant '{name}'; known: {', '.join(v.name for v in VARIANTS)}")


ALLOCATOR_STRATEGIES = {"strategy1": "allocator_strategy1.ssv", "strategy2": "allocator_strategy2.ssv"}
"""The allocator's weight strategies and their SSV files."""


def allocator_strategy_values(strategy: str) -> dict[str, float]:
    """Every allocation parameter of the Allocator FMU (flat names) at one strategy's values."""
    # the core is imported here only: a process that hosts the FMUs must not have it loaded
    from microraptor.allocation.config import default_config, flat_table

    return {p.name: float(p.value) for p in flat_table(default_config(), strategy)}


def write_allocator_strategies(ssp_dir: Path = SSP) -> list[Path]:
    """The SSV file of each of :data:`ALLOCATOR_STRATEGIES` under ``ssp_dir``."""
    return [write_ssv(f"Allocator {name}", allocator_strategy_values(name), ssp_dir / fname)
            for name, fname in ALLOCATOR_STRATEGIES.items()]


def write_sources(ssp_dir: Path = SSP) -> list[Path]:
    """Write every variant's SSD, every SSV of :data:`PARAMETER_SETS` and the allocator strategies."""
    written = write_allocator_strategies(ssp_dir)
    for fname, values in PARAMETER_SETS.items():
        written.append(write_ssv(fname[:-4], values, ssp_dir / fname, PARAMETER_UNITS))
    for v in VARIANTS:
        spec = closed_loop_ssd(
            v.name, {c: f"resources/{c}.fmu" for c in COMPONENTS},
            parameter_sets={c: f"resources/{f}" for c, f in v.parameter_sets.items()},
            stop_time=v.stop_time, step_size=v.step_size)
        spec = type(spec)(**{**spec.__dict__, "envelope": ENVELOPE})
        written.append(write_ssd(spec, ssp_dir / v.name / "SystemStructure.ssd"))
    return written


NATIVE_SUFFIX = "_native"
"""The archives of the native twins: ``<variant>_native.ssp``."""


def pack(fmu_dir: Path, out_dir: Path, ssp_dir: Path = SSP, suffix: str = "") -> list[Path]:
    """Pack each variant into ``out_dir/<variant><suffix>.ssp`` (and an unpacked ``out_dir/<variant><suffix>/``)
    with the FMUs of ``fmu_dir`` (the native twins' folder makes the ``_native`` archives: the same system)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    archives = []
    for v in VARIANTS:
        ssd = ssp_dir / v.name / "SystemStructure.ssd"
        if not ssd.exists():
            raise SystemExit(f"pack: {ssd} is missing; run python -m orchestration.variants")
        files = {"SystemStructure.ssd": ssd}
        for c in COMPONENTS:
            fmu = fmu_dir / f"{c}.fmu"
            if not fmu.exists():
                raise SystemExit(f"pack: {fmu} is missing; build the FMUs first")
            files[f"resources/{c}.fmu"] = fmu
        for f in v.parameter_sets.values():
            files[f"resources/{f}"] = ssp_dir / f
        unpacked = out_dir / f"{v.name}{suffix}"
        shutil.rmtree(unpacked, ignore_errors=True)
        tmp = out_dir / f".{v.name}{suffix}.ssp.part"
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for arc, src in files.items():
                z.write(src, arc)
                dst = unpacked / arc
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dst)
        final = out_dir / f"{v.name}{suffix}.ssp"
        tmp.replace(final)  # no half-written archive under the final name
        archives.append(final)
    return archives


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orchestration.variants", description=__doc__.split("\n\n")[0])
    ap.add_argument("--ssp-dir", type=Path, default=SSP)
    a = ap.parse_args(argv)
    for p in write_sources(a.ssp_dir):
        print(f"wrote {p.relative_to(ROOT) if p.is_relative_to(ROOT) else p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
