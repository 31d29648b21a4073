"""SIGINT and SIGTERM during ``microraptor run``: the run stops at the next communication point.

Every FMU is terminated and freed, the rows recorded so far are in the output file (CSV or
Parquet, renamed from the run's own ``<output>.<unique>.partial``), one line says when, and the exit status is the
shell's for the signal (130, 143).
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from fmu_driver import fresh_env

from orchestration.results import read_csv, read_parquet

INITIALISED = "components initialised at t = 0 s"
STEPS = 0.5  # s of wall time the run steps before the signal


def _run_until_stepping(archive: Path, out: Path, tmp_path: Path) -> tuple[subprocess.Popen[str], Path]:
    log = tmp_path / "stderr.txt"
    proc = subprocess.Popen([sys.executable, "-m", "orchestration.cli", "-v", "run", str(archive),
                             "--output-file", str(out), "--no-progress", "--quiet"],
                            cwd=tmp_path, env=fresh_env(), stdout=subprocess.DEVNULL, stderr=log.open("w"), text=True)
    deadline = time.monotonic() + 300
    while INITIALISED not in log.read_text() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    assert INITIALISED in log.read_text(), log.read_text()[-3000:]
    time.sleep(STEPS)
    return proc, log


@pytest.mark.fmu
@pytest.mark.parametrize(("signum", "suffix"), [(signal.SIGINT, "csv"), (signal.SIGTERM, "csv"),
                                                 (signal.SIGINT, "parquet"), (signal.SIGTERM, "parquet")])
def test_a_signal_stops_the_run_and_keeps_what_it_recorded(ssp_archives: dict[str, Path], tmp_path: Path,
                                                           signum: int, suffix: str) -> None:
    out = tmp_path / f"r.{suffix}"
    proc, log = _run_until_stepping(ssp_archives["example1_strategy1"], out, tmp_path)
    sent = time.monotonic()
    proc.send_signal(signum)
    code = proc.wait(timeout=120)
    stopped = time.monotonic() - sent
    text = log.read_text()
    assert code == 128 + signum, text[-3000:]
    last = text.strip().splitlines()[-1]
    m = re.fullmatch(r"microraptor: interrupted at t = ([0-9.]+) s; results up to t = ([0-9.]+) s kept in (\S+)", last)
    assert m, text[-3000:]
    assert m.group(3) == str(out) and stopped < 60  # the next communication point, then the FMUs' teardown
    result = read_csv(out) if suffix == "csv" else read_parquet(out)
    assert not list(out.parent.glob(f"{out.name}*.partial"))  # the run's partial file became the output
    t = np.asarray(result["time"])
    assert len(t) > 1 and t[0] == 0.0 and t[-1] == pytest.approx(float(m.group(1))) == pytest.approx(float(m.group(2)))
    assert np.all(np.diff(t) > 0) and np.all(np.isfinite(np.asarray(result["Plant.x"])))
    if suffix == "parquet":
        import pyarrow.parquet as pq

        meta = {k.decode(): v.decode() for k, v in pq.read_schema(out).metadata.items()}
        assert meta["complete"] == "False" and meta["interrupted"] == "True"
        assert float(meta["end_time"]) == t[-1] and signal.Signals(signum).name in meta["end_reason"]
