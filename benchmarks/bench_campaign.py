"""Benchmark: campaign throughput (runs per minute) on a local Dask cluster of 1 and 2 worker processes.

Builds the four FMUs of this checkout into a temporary folder, writes the
closed loop (scenario, controller, allocator, plant) as an SSD with the two
strategy SSV files, and runs a campaign of Example 1 with the Eq. 22
disturbance and the parameter dispersions of ``campaigns/example1_strategies.toml``
(both strategies, ``--runs`` runs each, ``--stop-time`` s of flight per run).
For each worker count a fresh cluster is started and every worker runs one
short warm-up run first (imports, FMU extraction), so the figures are the
steady-state throughput; the scaling ratio is runs/min with 2 workers over runs/min
with 1.

    python benchmarks/bench_campaign.py [--runs 6] [--stop-time 8] [--workers 1 2]

Nothing at module level imports the core: the worker processes re-import this
script as their main module and must stay free of it.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def make_system(folder: Path) -> Path:
    """Build the FMUs and write the closed-loop SSD into ``folder``; return the folder."""
    sys.path[:0] = [str(ROOT)]
    from fmus.build import build_all
    from orchestration import ssd_writer as w

    for p in build_all(folder / "_fmus", quiet=True):
        shutil.copy(p, folder / p.name)
    for s in ("allocator_strategy1.ssv", "allocator_strategy2.ssv"):
        shutil.copy(ROOT / "ssp" / s, folder / s)
    spec = w.closed_loop_ssd("example1", {n: f"{n}.fmu" for n in w.CLOSED_LOOP_ORDER}, stop_time=280.0,
                             step_size=0.01)
    w.write_ssd(spec, folder / "SystemStructure.ssd")
    return folder


def campaign(system: Path, runs: int, stop_time: float):  # noqa: ANN201 - orchestration.campaign.Campaign
    from orchestration import campaign as cp

    shipped = cp.load_campaign(ROOT / "campaigns" / "example1_strategies.toml")
    variants = tuple(cp.Variant(v.name, v.parameters, tuple(
        f"Allocator={system / Path(f.rpartition('=')[2]).name}" for f in v.ssv)) for v in shipped.variants)
    return cp.Campaign(f"bench_{stop_time:g}s", str(system), runs, shipped.seed, variants, shipped.parameters,
                       shipped.dispersions, shipped.metrics, stop_time, shipped.step_size, shipped.algorithm)


def measure(camp, workers: int):  # noqa: ANN001, ANN201
    """The :class:`~orchestration.campaign.CampaignResult` on a fresh cluster of ``workers``."""
    import dataclasses

    from distributed import Client

    from orchestration import campaign as cp

    cluster = cp.local_cluster(workers)
    client = Client(cluster)
    try:
        warm = dataclasses.replace(cp.plan(camp, 1)[0], stop_time=0.1)
        client.run(cp.execute_run, warm)
        res = cp.run_campaign(camp, client=client, progress=False, report=False)
    finally:
        client.close()
        cluster.close()
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=6, help="runs per strategy")
    ap.add_argument("--stop-time", type=float, default=8.0, help="simulated s per run")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_campaign_") as tmp:
        system = make_system(Path(tmp))
        camp = campaign(system, args.runs, args.stop_time)
        print(f"campaign: Example 1 closed loop, {camp.total_runs} runs of {args.stop_time:g} s "
              f"({len(camp.variants)} strategies x {args.runs}), {len(camp.dispersions)} dispersions")
        from orchestration.campaign import same_metrics

        rates, first = {}, None
        for w in args.workers:
            t0 = time.perf_counter()
            res = measure(camp, w)
            rates[w] = res.runs_per_minute
            walls = [r["wall_time"] for r in res.rows]
            print(f"workers {w}: {res.runs_per_minute:7.2f} runs/min  (run wall time mean "
                  f"{statistics.mean(walls):.2f} s, median {statistics.median(walls):.2f} s; "
                  f"{len(res.rows)} runs, {len(res.failed)} failed, {time.perf_counter() - t0:.1f} s with "
                  f"cluster start)")
            if first is None:
                first = res
            else:
                diff = [r["run_id"] for a, r in zip(first.rows, res.rows, strict=True) if same_metrics(a, r)]
                print(f"  metrics identical to the {args.workers[0]}-worker campaign: "
                      f"{'yes' if not diff else f'no, runs {diff}'}")
        if 1 in rates:
            for w, r in rates.items():
                if w != 1:
                    print(f"scaling {w} workers / 1 worker: {r / rates[1]:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
