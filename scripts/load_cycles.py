"""Load, run and free the FMUs many times in one process; print memory and mapped libraries as it goes.

    python scripts/load_cycles.py [--cycles 1000] [--every 100] [--stop-time 0.05] [FMU ...]

Each cycle is one ``fmpy.simulate_fmu`` (extract, instantiate, run, free, delete the
extraction) of the next FMU in turn (default: the four of ``build/fmus``).  Every
``--every`` cycles it prints the resident memory, the shared libraries mapped in the
process, the FMU packages still imported and the length of ``sys.path``: a process
that frees what each instance loaded keeps them flat.  Exit status 1 if, after the
first report, the mapped libraries or the imported FMU packages grow.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def mapped_libraries() -> int:
    """Distinct shared objects mapped in this process (a library copy not unmapped counts)."""
    libs = set()
    with open("/proc/self/maps") as f:
        for line in f:
            parts = line.split(maxsplit=5)
            if len(parts) == 6 and ".so" in parts[5]:
                libs.add(parts[5].strip())
    return len(libs)


def fmu_packages() -> int:
    return sum(1 for m in sys.modules if m.startswith("_microraptor_fmu_") and m.count(".") == 0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("fmus", nargs="*", type=Path,
                    default=[ROOT / "build" / "fmus" / f"{n}.fmu" for n in ("Plant", "Scenario", "Controller",
                                                                           "Allocator")])
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--stop-time", type=float, default=0.05)
    a = ap.parse_args(argv)
    from fmpy import simulate_fmu

    print(f"{'cycle':>6s} {'RSS MiB':>9s} {'libraries':>10s} {'FMU packages':>13s} {'sys.path':>9s} {'s/cycle':>8s}")
    first = None
    t0 = time.perf_counter()
    for k in range(1, a.cycles + 1):
        simulate_fmu(str(a.fmus[(k - 1) % len(a.fmus)]), stop_time=a.stop_time, output_interval=0.01)
        if k % a.every == 0 or k == a.cycles:
            gc.collect()
            row = (rss_mib(), mapped_libraries(), fmu_packages(), len(sys.path))
            dt = (time.perf_counter() - t0) / k
            print(f"{k:6d} {row[0]:9.1f} {row[1]:10d} {row[2]:13d} {row[3]:9d} {dt:8.3f}", flush=True)
            first = first or row
    grew = row[1] > first[1] or row[2] > first[2] or row[3] > first[3]
    print(f"RSS {first[0]:.1f} -> {row[0]:.1f} MiB from the first report to the last; "
          f"libraries {first[1]} -> {row[1]}; FMU packages {first[2]} -> {row[2]}")
    return 1 if grew else 0


if __name__ == "__main__":
    raise SystemExit(main())
