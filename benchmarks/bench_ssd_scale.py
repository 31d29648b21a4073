"""Benchmark: loading and checking an SSD grows linearly with its connections.

Writes SSDs of two components joined by N connections (N = 10,000, 30,000 and
100,000 by default), then loads each with ``microraptor validate --no-fmus`` in a
fresh process, ``--repeat`` times, interleaved (this machine's timings vary by tens
of per cent from run to run).  Prints each size's best and median wall time, the
time per connection and the ratio of each size's best to the smallest's: linear
loading keeps the time per connection flat (the ratio near N / N_smallest); a
quadratic one multiplies it by the same factor again.

    python benchmarks/bench_ssd_scale.py [--sizes 10000 30000 100000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def write_ssd(folder: Path, n: int) -> Path:
    """Components A (N outputs) and B (N inputs), output i of A feeding input i of B."""
    def connectors(kind: str) -> str:
        return "".join(f'<ssd:Connector name="x{i}" kind="{kind}"><ssc:Real/></ssd:Connector>' for i in range(n))

    connections = "".join(f'<ssd:Connection startElement="A" startConnector="x{i}" endElement="B" '
                          f'endConnector="x{i}"/>' for i in range(n))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "SystemStructure.ssd").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
        'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="scale">'
        '<ssd:System name="S"><ssd:Elements>'
        f'<ssd:Component name="A" source="A.fmu"><ssd:Connectors>{connectors("output")}</ssd:Connectors>'
        '</ssd:Component>'
        f'<ssd:Component name="B" source="B.fmu"><ssd:Connectors>{connectors("input")}</ssd:Connectors>'
        '</ssd:Component>'
        f'</ssd:Elements><ssd:Connections>{connections}</ssd:Connections></ssd:System>'
        '<ssd:DefaultExperiment startTime="0" stopTime="1"/></ssd:SystemStructureDescription>\n')
    return folder


def time_validate(folder: Path) -> float:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "orchestration.cli", "validate", "--no-fmus", str(folder)],
                          cwd=ROOT, env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 30_000, 100_000])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folders = {n: write_ssd(Path(tmp) / f"n{n}", n) for n in args.sizes}
        times: dict[int, list[float]] = {n: [] for n in args.sizes}
        for _ in range(args.repeat):
            for n in args.sizes:
                times[n].append(time_validate(folders[n]))
    smallest = min(args.sizes)
    base = min(times[smallest])
    print(f"{'connections':>12} {'best s':>8} {'median s':>9} {'us/conn.':>9} {'ratio':>7} {'linear':>7}")
    for n in args.sizes:
        best = min(times[n])
        print(f"{n:>12} {best:>8.2f} {statistics.median(times[n]):>9.2f} {best / n * 1e6:>9.1f} "
              f"{best / base:>7.2f} {n / smallest:>7.2f}")


if __name__ == "__main__":
    main()
