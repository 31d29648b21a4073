"""Per-cycle cost of the two-stage allocator along an Example 1-like trajectory: the compiled cycle, CasADi SQP, SLSQP.

The reference of Eq. 21 (vertical take-off, three transitions) is sampled every
``--stride`` seconds; each sample is one control cycle of period ``--dt``.  The
"measured" state is the reference flown perfectly (V, gamma from the reference
velocity, wind angles = the previous stage-1 command, effectors = the previous
command), so both back ends see the same sequence of warm-started problems.
The moments demanded are those that trim the airframe pitching moment plus a
small roll/yaw wobble.  Prints the median and p99 per cycle (stage 1 + stage 2)
of each back end and the ratios against the SLSQP baseline of the same run:
``casadi-i`` is sqpmethod interpreted by CasADi, ``casadi-c`` the same solver as
generated, compiled C, both driven by the float allocator's Python, and ``cycle`` the whole
allocation cycle as compiled graphs (one call a stage: what the FMUs and the reference loop run
where a C compiler or a bundled library is found).

Run: ``python benchmarks/bench_allocator.py [--stride 0.1] [--dt 0.01] [--strategy strategy1]``
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from microraptor.aero import FullEnvelopeAero
from microraptor.allocation import (
    EffectorState,
    FlightState,
    MomentDemand,
    TranslationalDemand,
    TwoStageAllocator,
)
from microraptor.allocation.compiled import CompiledAllocator
from microraptor.allocation.config import default_config
from microraptor.params import default_params


def reference(t: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 21 reference velocity and acceleration (NED, m/s and m/s^2)."""
    v = np.array([15.0 * math.sin(t / 30.0 - 0.5 * math.pi) + 16.0, 0.0, -2.0 if t <= 40.0 else 0.0])
    a = np.array([0.5 * math.cos(t / 30.0 - 0.5 * math.pi), 0.0, 0.0])
    return v, a


def run(backend: str, times: np.ndarray, dt: float, strategy: str, codegen: str = "auto") -> dict[str, float]:
    vp = default_params()
    aero = FullEnvelopeAero(vp.aero, vp.geometry, vp.environment)
    cfg = default_config()
    cfg = replace(cfg, casadi_options={**cfg.casadi_options, "codegen": codegen})
    alloc: TwoStageAllocator | CompiledAllocator
    if backend == "cycle":
        alloc = CompiledAllocator(params=vp, config=cfg, strategy=strategy)
    else:
        alloc = TwoStageAllocator(params=vp, config=cfg, strategy=strategy, backend=backend)
    v0, _ = reference(times[0])
    eff = EffectorState(6.0, 6.0, 20.0, -1.2, -1.2, 0.0, 0.0, 0.0)
    alpha, beta, mu = 0.0, 0.0, 0.0
    cycle, fallbacks, it1, it2 = [], 0, [], []
    for k, t in enumerate(times):
        v, a = reference(t)
        V = float(np.linalg.norm(v))
        gamma = math.atan2(-v[2], math.hypot(v[0], v[1]))
        Vdot = float(v @ a) / V
        state = FlightState(V, gamma, 0.0, alpha, beta, mu)
        _, m_A, _ = aero.airframe_moments(V, alpha, beta, 0.0, 0.0, 0.0)
        moments = MomentDemand(0.05 * math.sin(0.7 * t), -m_A, 0.02 * math.cos(0.5 * t))
        t0 = time.perf_counter()
        demand = TranslationalDemand(Vdot, 0.0, 0.0, (float(a[0]), float(a[1]), float(a[2])), gamma, 0.0)
        r = alloc.step(demand, moments, state, True, eff, dt)
        cycle.append(time.perf_counter() - t0)
        alpha, beta, mu = r.stage1.alpha_c, r.stage1.beta_c, r.stage1.mu_c
        eff = r.commands
        fallbacks += r.stage1.info.fallback + r.stage2.info.fallback
        if k:
            it1.append(r.stage1.info.iterations)
            it2.append(r.stage2.info.iterations)
    c = np.array(cycle[1:]) * 1e6
    return {"median_us": float(np.median(c)), "p99_us": float(np.percentile(c, 99)), "max_us": float(c.max()),
            "fallbacks": fallbacks, "it1": float(np.mean(it1)), "it2": float(np.mean(it2)), "n": len(c)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stride", type=float, default=0.1, help="reference sampling step (s)")
    ap.add_argument("--dt", type=float, default=0.01, help="control period given to the allocator (s)")
    ap.add_argument("--t-end", type=float, default=280.0, help="end of the trajectory (s)")
    ap.add_argument("--strategy", default="strategy1")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each back end, interleaved (best shown)")
    args = ap.parse_args()
    times = np.arange(0.0, args.t_end, args.stride)
    runs: dict[str, list[dict[str, float]]] = {"slsqp": [], "casadi-i": [], "casadi-c": [], "cycle": []}
    for _ in range(args.repeat):  # interleaved: this machine's speed drifts by tens of per cent
        runs["slsqp"].append(run("slsqp", times, args.dt, args.strategy))
        runs["casadi-i"].append(run("casadi", times, args.dt, args.strategy, codegen="never"))
        runs["casadi-c"].append(run("casadi", times, args.dt, args.strategy, codegen="always"))
        runs["cycle"].append(run("cycle", times, args.dt, args.strategy))
    # the run with the best median of each back end; the spread of the medians is shown beside it
    res = {b: min(r, key=lambda x: x["median_us"]) for b, r in runs.items()}
    spread = {b: (min(x["median_us"] for x in r), max(x["median_us"] for x in r)) for b, r in runs.items()}
    base = res["slsqp"]
    print(f"{len(times)} cycles, stride {args.stride} s, dt {args.dt} s, {args.strategy}, best of {args.repeat} runs")
    print(f"{'backend':8s} {'median us':>10s} {'p99 us':>10s} {'max us':>10s} {'it1':>5s} {'it2':>5s} "
          f"{'fallb':>5s} {'median x':>9s} {'p99 x':>7s}  medians of the runs")
    for b, r in res.items():
        print(f"{b:8s} {r['median_us']:10.1f} {r['p99_us']:10.1f} {r['max_us']:10.1f} {r['it1']:5.2f} "
              f"{r['it2']:5.2f} {r['fallbacks']:5d} {base['median_us'] / r['median_us']:9.2f} "
              f"{base['p99_us'] / r['p99_us']:7.2f}  {spread[b][0]:.0f}..{spread[b][1]:.0f}")


if __name__ == "__main__":
    main()
