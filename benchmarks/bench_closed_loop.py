"""Benchmark: Example 1 (strategy 1), 280 s at 100 Hz, three ways, one after the other.

1. the in-process reference loop (pure core, the baseline);
2. the four FMUs through our master (Gauss-Seidel), in a fresh process;
3. the same SSP through libcosim (libcosimpy), in a fresh process.

Each path runs ``--repeat`` times, interleaved (this machine's timings vary by tens of
per cent from run to run); prints the best and the median wall time, real-time factors
and ratios against the baseline, for the whole command and for the tool's own clock.
Needs ``microraptor build`` first.

    python benchmarks/bench_closed_loop.py [--stop-time 280] [--variant example1_strategy1] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


_IN_PROCESS = (
    "import sys, time; t0 = time.perf_counter(); from microraptor.closed_loop import ReferenceLoop;"
    "from orchestration.ssp import load_ssv; from orchestration.variants import variant; v = variant(sys.argv[1]);"
    "P = {c: {p.name: p.value for p in load_ssv(sys.argv[3] + '/' + f)} for c, f in v.parameter_sets.items()};"
    "t1 = time.perf_counter(); r = ReferenceLoop(P).run(float(sys.argv[2])); print(time.perf_counter() - t1)")
_WALL = re.compile(r"wall time ([0-9.]+) s")


def _run(cmd: list[str], cwd: str) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(), cwd=cwd)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise SystemExit(f"bench: {' '.join(cmd[:4])} failed:\n{proc.stderr[-2000:]}")
    return wall, proc.stdout + proc.stderr


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stop-time", type=float, default=280.0)
    ap.add_argument("--variant", default="example1_strategy1")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each path, interleaved (min and median shown)")
    a = ap.parse_args()
    ssp = ROOT / "build" / "ssp"
    if not (ssp / f"{a.variant}.ssp").exists():
        print("bench: build first (microraptor build)", file=sys.stderr)
        return 2
    names = ("in-process reference loop (baseline)", "four FMUs, our master (Gauss-Seidel)",
             "four FMUs, our master, streamed CSV", "four FMUs, libcosim")
    proc_s: dict[str, list[float]] = {n: [] for n in names}
    sim_s: dict[str, list[float]] = {n: [] for n in names}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(a.repeat):
            w, out = _run([sys.executable, "-c", _IN_PROCESS, a.variant, str(a.stop_time), str(ROOT / "ssp")], tmp)
            proc_s[names[0]].append(w)
            sim_s[names[0]].append(float(out.strip().splitlines()[-1]))
            w, out = _run([sys.executable, "-m", "orchestration.cli", "run", str(ssp / f"{a.variant}.ssp"),
                           "--stop-time", str(a.stop_time), "--output-file", f"{tmp}/fmu.parquet",
                           "--no-progress"], tmp)
            proc_s[names[1]].append(w)
            sim_s[names[1]].append(float(_WALL.search(out).group(1)))  # type: ignore[union-attr]
            w, out = _run([sys.executable, "-m", "orchestration.cli", "run", str(ssp / f"{a.variant}.ssp"),
                           "--stop-time", str(a.stop_time), "--output-file", f"{tmp}/fmu.csv", "--no-progress"], tmp)
            proc_s[names[2]].append(w)
            sim_s[names[2]].append(float(_WALL.search(out).group(1)))  # type: ignore[union-attr]
            w, _ = _run([sys.executable, "-m", "orchestration.libcosim_run", str(ssp / a.variant), str(a.stop_time),
                         f"{tmp}/lc.npz", "Plant.x"], tmp)
            proc_s[names[3]].append(w)
            sim_s[names[3]].append(float(np.load(f"{tmp}/lc.npz")["wall"]))
    print(f"{a.variant}: {a.stop_time:g} s simulated at 100 Hz, {a.repeat} runs of each path, interleaved")
    print("process: the whole command (interpreter start-up, imports, set-up, run, results);")
    print("simulation: the tool's own clock (in-process: loop set-up and run; master: instantiation to end;")
    print("libcosim: loading the SSP to end).  Every output of every FMU is recorded at each step; our master")
    print("writes Parquet at the end (or streams CSV: second row).  Best of the runs, median in brackets.")
    print(f"{'path':40s} {'process s':>16s} {'x real':>7s} {'x base':>7s} {'simulation s':>16s} {'x real':>7s} "
          f"{'x base':>7s}")
    b_p, b_s = min(proc_s[names[0]]), min(sim_s[names[0]])
    for n in names:
        p, q = proc_s[n], sim_s[n]
        print(f"{n:40s} {min(p):7.1f} [{np.median(p):6.1f}] {a.stop_time / min(p):7.1f} {min(p) / b_p:7.2f} "
              f"{min(q):7.1f} [{np.median(q):6.1f}] {a.stop_time / min(q):7.1f} {min(q) / b_s:7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
