"""Benchmark: one 10 ms plant communication step.

Measures, in one run: the pure-Python reference (baseline), the compiled
CasADi core in-process, the FMU wrapper class in-process, and the built FMU
through fmpy (set the 12 inputs, doStep, get the 26 outputs).  Prints median
and p99 per step and the ratio of each against the baseline.

    python benchmarks/bench_plant.py [--steps 3000]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT / "fmus"), str(ROOT / "fmus" / "plant"), str(ROOT / "tests")]

from microraptor.plant import Plant  # noqa: E402
from microraptor.signals import PLANT_INPUTS, PLANT_OUTPUTS  # noqa: E402
from microraptor.trim import trim  # noqa: E402

DT = 0.01


def _cmds(k: int) -> list[float]:
    t = k * DT
    return [4 + math.sin(t), 4 - math.sin(t), 2.0, -0.1, -0.1, 0.01, 0.0, 0.01, 1.0]


def _stats(ts: list[float]) -> tuple[float, float]:
    a = np.array(ts) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def bench_core(backend: str, n: int, codegen: str = "auto") -> tuple[float, float]:
    tr = trim((20.0, 0.0, 0.0), fan_on=False)
    p = Plant(backend=backend, state=tr.state.copy(), codegen=codegen)
    p.step(_cmds(0), (0, 0, 0), DT)  # build outside the timing
    ts = []
    for k in range(n):
        u = _cmds(k)
        t0 = time.perf_counter()
        p.step(u, (0.0, 0.0, 0.0), DT)
        p.outputs()
        ts.append(time.perf_counter() - t0)
    return _stats(ts)


def _drive(runner, n: int) -> tuple[float, float]:
    names_in = [s.name for s in PLANT_INPUTS]
    names_out = [s.name for s in PLANT_OUTPUTS]
    runner.step(DT)
    ts = []
    for k in range(n):
        u = _cmds(k)
        vals = dict(zip(names_in, u[:8] + [bool(u[8]), 0.0, 0.0, 0.0], strict=False))
        t0 = time.perf_counter()
        runner.set(vals)
        runner.step(DT)
        runner.get(names_out)
        ts.append(time.perf_counter() - t0)
    return _stats(ts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=3000)
    a = ap.parse_args()
    from fmu_driver import SlaveRunner, isolated, time_fmu_steps
    from wrappers import wrapper_class

    from fmus.build import build_all

    rows = {}
    rows["core, pure Python reference (baseline)"] = bench_core("math", max(300, a.steps // 10))
    rows["core, CasADi step, interpreted (SX VM)"] = bench_core("casadi", a.steps, "never")
    rows["core, CasADi step, generated C"] = bench_core("casadi", a.steps, "always")
    rows["FMU class in-process (pythonfmu API)"] = _drive(SlaveRunner(wrapper_class("Plant")), a.steps)
    names_in = [s.name for s in PLANT_INPUTS]
    names_out = [s.name for s in PLANT_OUTPUTS]
    seq = []
    for k in range(a.steps):
        u = _cmds(k)
        seq.append(dict(zip(names_in, u[:8] + [bool(u[8]), 0.0, 0.0, 0.0], strict=True)))
    with tempfile.TemporaryDirectory() as tmp:
        fmu_path = build_all(Path(tmp), ["Plant"], quiet=True)[0]
        # a fresh interpreter, as a host running the FMU alone
        rows["built FMU through fmpy FMU2Slave"] = _stats(isolated(time_fmu_steps, str(fmu_path), seq, names_out))
    base = rows["core, pure Python reference (baseline)"][0]
    print(f"Plant: one {DT * 1e3:.0f} ms communication step (5 RK4 substeps of 2 ms), {a.steps} steps")
    print(f"{'path':44s} {'median us':>10s} {'p99 us':>10s} {'x baseline':>11s}")
    for name, (med, p99) in rows.items():
        print(f"{name:44s} {med:10.1f} {p99:10.1f} {med / base:11.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
