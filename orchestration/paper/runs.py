"""The paper's runs: each variant's SSP archive through our master in a process of its own, one Parquet file each."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..variants import Variant


# --------------------------------------------------------------------------- running
def _run_one(archive: str, out: str) -> dict[str, Any]:
    """One co-simulation (in a process of its own); returns its summary as a dict."""
    from ..run import RunFailed, simulate
    from ..ssp import load

    t0 = time.perf_counter()
    try:
        r = simulate(load(archive), output_file=out, progress=False)
        s = r.summary
        return {"archive": archive, "ok": True, "wall": s.wall_time, "rtf": s.real_time_factor,
                "share": s.component_share, "error": None}
    except RunFailed as exc:
        return {"archive": archive, "ok": False, "wall": time.perf_counter() - t0, "rtf": 0.0, "share": {},
                "error": str(exc)}


def run_variants(variants: list[Variant], ssp_dir: Path, out_dir: Path, workers: int = 2,
                 resume: bool = False, suffix: str = "") -> tuple[dict[str, dict[str, Any]], int | None]:
    """Run each variant's archive ``<variant><suffix>.ssp`` into ``out_dir/<variant>.parquet``; return the
    summaries and the signal.

    Each co-simulation is a process of its own (``--run-one``), ``workers`` at a time, in a
    session of its own.  SIGINT or SIGTERM here cancels the ones not started and is passed
    to the running ones, which stop at their next communication point and keep what they
    recorded; the signal is returned (else None).  ``resume`` skips the variants whose
    file is already there and was not interrupted.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    missing = [v.name for v in variants if not (ssp_dir / f"{v.name}{suffix}.ssp").exists()]
    if missing:
        raise SystemExit(f"paper: {ssp_dir} lacks {', '.join(f'{m}{suffix}' for m in missing)}.ssp: "
                         "run microraptor build first")
    from tqdm import tqdm

    from ..interrupts import held

    queue = [v for v in variants if not (resume and finished(out_dir / f"{v.name}.parquet"))]
    done: dict[str, dict[str, Any]] = {}
    running: dict[str, tuple[subprocess.Popen[bytes], Path]] = {}
    bar = tqdm(total=len(queue), desc="co-simulations", unit="run", disable=None)
    passed_on = False
    with held() as signals:
        while queue or running:
            if signals.received is not None:
                queue.clear()
                if not passed_on:
                    for proc, _ in running.values():
                        proc.send_signal(signals.received)
                    passed_on = True
            while queue and len(running) < max(1, workers):
                v = queue.pop(0)
                summary = out_dir / f".{v.name}.summary.json"
                summary.unlink(missing_ok=True)
                proc = subprocess.Popen([sys.executable, "-m", "orchestration.paper", "--run-one",
                                         str(ssp_dir / f"{v.name}{suffix}.ssp"), str(out_dir / f"{v.name}.parquet"),
                                         str(summary)], start_new_session=True)
                running[v.name] = (proc, summary)
            for name, (proc, summary) in list(running.items()):
                if proc.poll() is None:
                    continue
                del running[name]
                s = (json.loads(summary.read_text()) if summary.exists() else
                     {"ok": False, "wall": 0.0, "rtf": 0.0, "share": {},
                      "error": f"the co-simulation process ended with status {proc.returncode}"})
                summary.unlink(missing_ok=True)
                done[name] = s
                bar.update(1)
                bar.write(f"  {name}: {'ok' if s['ok'] else 'FAILED'} in {s['wall']:.1f} s"
                          + (f" ({s['rtf']:.1f}x real time)" if s["ok"] else f": {s['error']}"))
            time.sleep(0.2)
    bar.close()
    return done, signals.received


def finished(parquet: Path) -> bool:
    """A result file of a run that ended (completed, ended early or stopped), not interrupted."""
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(parquet).metadata or {}
    except (OSError, ValueError):
        return False
    return meta.get(b"interrupted", b"False") != b"True"


def load_results(out_dir: Path, variants: list[Variant]) -> dict[str, np.ndarray]:
    """The recorded runs that have at least one row (a run that failed at start has none)."""
    from ..results import read_parquet

    out = {}
    for v in variants:
        p = out_dir / f"{v.name}.parquet"
        if p.exists():
            r = read_parquet(p)
            if len(r):
                out[v.name] = r
    return out
