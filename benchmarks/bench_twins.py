"""Benchmark: the native twins against their Python FMUs, per communication step and in the paper's system.

1. One FMU alone under fmpy, each form in turn: set its inputs, ``fmi2DoStep(h = 10 ms)``, get its
   Real outputs; median and p99 per step over ``--steps`` steps, ``--repeat`` rounds interleaved
   (Python, twin, Python, twin, ...), and the ratio Python / twin of the medians of each round.
2. Example 1 through our master (``microraptor run``, whole command, fresh process), with the
   Python FMUs and with the four twins swapped in by ``--replace`` (results as CSV, and as Parquet),
   interleaved; and through
   libcosim (its own clock around the run), the twins swapped in by their elements' ``source``.

Each FMU runs in a fresh process that has not imported the checkout's core (the Python FMUs
refuse to share an interpreter with it).  Needs ``microraptor build`` first.

    python benchmarks/bench_twins.py [--steps 2000] [--repeat 3] [--stop-time 60]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
H = 0.01
TWINS = ("Scenario", "Plant", "Controller", "Allocator")

# One FMU, stepped in this child process: prints the per-step times (s) as JSON pairs
# (set + doStep + get, doStep alone).
_CHILD = r'''
import json, math, sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, steps, h = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
ins = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="bench")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
refs = [v.valueReference for v in ins]
base = [float(v.start or 0.0) for v in ins]
times, t = [], 0.0
for k in range(steps):
    u = [b + 0.01 * math.sin(0.01 * k + i) for i, b in enumerate(base)]
    t0 = time.perf_counter()
    if refs:
        fmu.setReal(refs, u)
    t1 = time.perf_counter()
    fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    t2 = time.perf_counter()
    fmu.getReal(outs)
    times.append((time.perf_counter() - t0, t2 - t1))
    t += h
fmu.terminate()
fmu.freeInstance()
print(json.dumps(times))
'''


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def _step_times(fmu: Path, steps: int) -> np.ndarray:
    """Per-step times (us) of ``fmu``: column 0 set + doStep + get, column 1 doStep alone."""
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(fmu), str(steps), str(H)], capture_output=True,
                          text=True, env=_env(), timeout=1800)
    if proc.returncode:
        raise SystemExit(f"bench: stepping {fmu} failed:\n{proc.stderr[-2000:]}")
    return np.array(json.loads(proc.stdout.splitlines()[-1])) * 1e6  # us


def _run_system(ssp: Path, stop: float, extra: list[str], cwd: str, output: str = "r.csv") -> float:
    cmd = [sys.executable, "-m", "orchestration.cli", "run", str(ssp), "--stop-time", str(stop),
           "--output-file", str(Path(cwd) / output), "--no-progress", "--quiet", *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(), cwd=cwd, timeout=3600)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise SystemExit(f"bench: {' '.join(cmd[2:6])} failed:\n{proc.stderr[-2000:]}")
    return wall


def _swapped_folder(archive: Path, native: Path, tmp: str) -> Path:
    """A copy of the unpacked archive whose elements' sources name the twins."""
    folder = Path(tmp) / "swapped"
    shutil.copytree(archive, folder)
    (folder / "resources" / "native").mkdir()
    ssd = (folder / "SystemStructure.ssd").read_text(encoding="utf-8")
    for n in TWINS:
        shutil.copy(native / f"{n}.fmu", folder / "resources" / "native" / f"{n}.fmu")
        ssd = re.sub(f'source="resources/{n}.fmu"', f'source="resources/native/{n}.fmu"', ssd)
    (folder / "SystemStructure.ssd").write_text(ssd, encoding="utf-8")
    return folder


def _libcosim(folder: Path, stop: float, cwd: str) -> float:
    """libcosim's own wall time (s) of the run (loading excluded)."""
    out = Path(cwd) / "lc.npz"
    proc = subprocess.run([sys.executable, "-m", "orchestration.libcosim_run", str(folder), str(stop), str(out),
                           "Plant.x"], capture_output=True, text=True, env=_env(), cwd=cwd, timeout=3600)
    if proc.returncode:
        raise SystemExit(f"bench: libcosim on {folder} failed:\n{proc.stderr[-2000:]}")
    return float(np.load(out)["wall"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3, help="rounds of each form, interleaved")
    ap.add_argument("--stop-time", type=float, default=60.0, help="seconds of Example 1 for part 2")
    ap.add_argument("--variant", default="example1_strategy1")
    a = ap.parse_args()
    fmus, native, ssp = ROOT / "build" / "fmus", ROOT / "build" / "fmus" / "native", ROOT / "build" / "ssp"
    missing = [p for p in (*(fmus / f"{n}.fmu" for n in TWINS), *(native / f"{n}.fmu" for n in TWINS),
                           ssp / f"{a.variant}.ssp") if not p.exists()]
    if missing:
        print(f"bench: build first (microraptor build): no {missing[0]}", file=sys.stderr)
        return 1

    print(f"1. one FMU under fmpy: set inputs, doStep(h = {H * 1e3:g} ms), get outputs; us a step "
          f"(median, p99 over {a.steps} steps; {a.repeat} rounds interleaved); [doStep alone]")
    floor = 0.0
    for name in TWINS:
        rounds: dict[str, list[np.ndarray]] = {"python": [], "twin": []}
        for _ in range(a.repeat):
            rounds["python"].append(_step_times(fmus / f"{name}.fmu", a.steps))
            rounds["twin"].append(_step_times(native / f"{name}.fmu", a.steps))
        med = {k: [float(np.median(r[:, 0])) for r in v] for k, v in rounds.items()}
        own = {k: float(np.median([np.median(r[:, 1]) for r in v])) for k, v in rounds.items()}
        p99 = {k: float(np.median([np.percentile(r[:, 0], 99) for r in v])) for k, v in rounds.items()}
        ratios = [p / n for p, n in zip(med["python"], med["twin"], strict=True)]
        floor += own["twin"]
        print(f"   {name:10s} python {np.median(med['python']):7.1f} (p99 {p99['python']:7.1f}) [{own['python']:7.1f}]"
              f"   twin {np.median(med['twin']):6.2f} (p99 {p99['twin']:6.2f}) [{own['twin']:6.2f}]"
              f"   python / twin {min(ratios):5.1f} to {max(ratios):5.1f}")
    print(f"   the twins' doStep together: {floor:.2f} us a communication step (fmpy's ctypes call included)")

    print(f"2. {a.variant}, {a.stop_time:g} s through our master (whole command, fresh process)")
    swaps = [x for n in TWINS for x in ("--replace", f"{n}={native / f'{n}.fmu'}")]
    walls: dict[str, list[float]] = {"python FMUs": [], "twins swapped in": [], "twins, Parquet": []}
    with tempfile.TemporaryDirectory(prefix="mr_bench_") as tmp:
        for _ in range(a.repeat):
            walls["python FMUs"].append(_run_system(ssp / f"{a.variant}.ssp", a.stop_time, [], tmp))
            walls["twins swapped in"].append(_run_system(ssp / f"{a.variant}.ssp", a.stop_time, swaps, tmp))
            walls["twins, Parquet"].append(_run_system(ssp / f"{a.variant}.ssp", a.stop_time, swaps, tmp,
                                                       "r.parquet"))
    for label, w in walls.items():
        print(f"   {label:17s} best {min(w):6.2f} s, median {np.median(w):6.2f} s: "
              f"{a.stop_time / np.median(w):5.1f}x real time")
    ratio = [p / t for p, t in zip(walls["python FMUs"], walls["twins swapped in"], strict=True)]
    print(f"   python / twins, round by round: {', '.join(f'{r:.2f}' for r in ratio)}"
          + ("" if math.isfinite(sum(ratio)) else " (a run failed)"))

    print(f"3. {a.variant}, {a.stop_time:g} s through libcosim (its clock around the run)")
    lc: dict[str, list[float]] = {"python FMUs": [], "twins swapped in": []}
    with tempfile.TemporaryDirectory(prefix="mr_bench_") as tmp:
        swapped = _swapped_folder(ssp / a.variant, native, tmp)
        for _ in range(a.repeat):
            lc["python FMUs"].append(_libcosim(ssp / a.variant, a.stop_time, tmp))
            lc["twins swapped in"].append(_libcosim(swapped, a.stop_time, tmp))
    for label, w in lc.items():
        print(f"   {label:17s} best {min(w):6.2f} s, median {np.median(w):6.2f} s: "
              f"{a.stop_time / np.median(w):5.1f}x real time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
