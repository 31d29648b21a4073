"""Benchmark: Example 1 (strategy 1), 280 s at 100 Hz, three ways, one after the other.

1. the in-process reference loop (pure core, the baseline);
2. the four FMUs through our master (Gauss-Seidel), in a fresh process;
3. the same SSP through libcosim (libcosimpy), in a fresh process.

Prints wall times, real-time factors and ratios against the baseline.  Needs
``python -m fmus.build`` first.

    python benchmarks/bench_closed_loop.py [--stop-time 280] [--variant example1_strategy1]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stop-time", type=float, default=280.0)
    ap.add_argument("--variant", default="example1_strategy1")
    a = ap.parse_args()
    ssp = ROOT / "build" / "ssp"
    if not (ssp / f"{a.variant}.ssp").exists():
        print("bench: build first (python -m fmus.build)", file=sys.stderr)
        return 2
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", (
            "import sys; from microraptor.closed_loop import ReferenceLoop; from orchestration.ssp import load_ssv;"
            "from orchestration.variants import variant; v = variant(sys.argv[1]);"
            "P = {c: {p.name: p.value for p in load_ssv(sys.argv[3] + '/' + f)} for c, f in v.parameter_sets.items()};"
            "r = ReferenceLoop(P).run(float(sys.argv[2])); print(r.wall_time)"),
            a.variant, str(a.stop_time), str(ROOT / "ssp")], capture_output=True, text=True, env=_env(), cwd=tmp)
        if proc.returncode:
            print(proc.stderr, file=sys.stderr)
            return 1
        rows["in-process reference loop (baseline)"] = float(proc.stdout.strip().splitlines()[-1])
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "orchestration.cli", "run", str(ssp / f"{a.variant}.ssp"),
                               "--stop-time", str(a.stop_time), "--output-file", f"{tmp}/fmu.csv"],
                              capture_output=True, text=True, env=_env(), cwd=tmp)
        if proc.returncode:
            print(proc.stderr, file=sys.stderr)
            return 1
        rows["four FMUs, our master (Gauss-Seidel)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "orchestration.libcosim_run", str(ssp / a.variant),
                               str(a.stop_time), f"{tmp}/lc.npz", "Plant.x"], capture_output=True, text=True,
                              env=_env(), cwd=tmp)
        if proc.returncode:
            print(proc.stderr[-2000:], file=sys.stderr)
            return 1
        rows["four FMUs, libcosim"] = time.perf_counter() - t0
    base = rows["in-process reference loop (baseline)"]
    print(f"{a.variant}: {a.stop_time:g} s simulated at 100 Hz (process start-up included for the FMU paths)")
    print(f"{'path':42s} {'wall s':>8s} {'x real time':>12s} {'x baseline':>11s}")
    for k, w in rows.items():
        print(f"{k:42s} {w:8.1f} {a.stop_time / w:12.1f} {w / base:11.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
