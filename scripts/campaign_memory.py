"""Memory of a long campaign: each worker's resident memory from its 10th run to its last, and temp files.

    python scripts/campaign_memory.py                  # 200 runs of 5 s on 2 workers
    python scripts/campaign_memory.py --runs 40 --stop-time 2

Runs ``campaigns/example1_seeds.toml`` (both strategies, ``--runs`` in all) on a local
cluster of ``--workers`` processes.  Every row records its worker's resident memory
after the run (``worker_rss_mib``); per worker, the growth from its ``--from``-th run to
its last is printed, and the entries of the temporary folder before and after.  The exit
status is 1 when a worker grew by ``--limit`` % or more, or the temporary folder holds more.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from orchestration import campaign as cp  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=200, help="runs in all (half per strategy)")
    ap.add_argument("--stop-time", type=float, default=5.0, help="s simulated per run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--from", dest="start", type=int, default=10, help="a worker's run its growth is counted from")
    ap.add_argument("--limit", type=float, default=10.0, help="%% growth that fails")
    a = ap.parse_args(argv)
    camp = cp.load_campaign(ROOT / "campaigns" / "example1_seeds.toml")
    camp = dataclasses.replace(camp, stop_time=a.stop_time)
    # a temporary folder of the campaign's own (the workers inherit TMPDIR): what other
    # processes of the machine leave in theirs does not count
    tmp = Path(tempfile.mkdtemp(prefix="campaign_memory_tmp_"))
    os.environ["TMPDIR"] = str(tmp)
    tempfile.tempdir = None
    before = set(tmp.iterdir())
    with tempfile.TemporaryDirectory(prefix="campaign_memory_") as out:
        res = cp.run_campaign(camp, output=out, workers=a.workers, runs=max(1, a.runs // len(camp.variants)),
                              progress=None, report=False)
    after = set(tmp.iterdir()) - {Path(out)}
    by_worker: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for r in res.rows:
        if r.get("worker_rss_mib") is not None:
            by_worker[r["worker"]].append((r["run_id"], r["worker_rss_mib"]))
    print(f"{len(res.rows)} runs of {a.stop_time:g} s on {res.workers} workers in {res.wall_time:.0f} s "
          f"({len(res.failed)} failed)")
    grown = False
    for worker, seq in sorted(by_worker.items()):
        seq.sort()  # run ids grow with submission; a worker takes its runs in that order
        if len(seq) <= a.start:
            print(f"  {worker}: {len(seq)} runs, too few to count from run {a.start}")
            continue
        first, last = seq[a.start - 1][1], seq[-1][1]
        growth = 100.0 * (last - first) / first
        grown |= growth >= a.limit
        print(f"  {worker}: {len(seq)} runs, resident {first:.1f} MiB at its run {a.start}, {last:.1f} MiB at its "
              f"last ({growth:+.1f} %), peak {max(m for _, m in seq):.1f} MiB")
    new = sorted(str(p) for p in after - before)
    print(f"temporary folder {tmp}: {len(before)} entries before, {len(after)} after"
          + (f"; new: {', '.join(new[:10])}" if new else ""))
    if not new:
        shutil.rmtree(tmp, ignore_errors=True)
    return 1 if grown or new or res.failed else 0


if __name__ == "__main__":
    sys.exit(main())
