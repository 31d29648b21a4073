"""Ctrl-C on the paper runner (``python -m orchestration.paper``): the running co-simulation keeps
what it recorded, the ones not started are not started, and ``--resume`` knows which to run."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from fmu_driver import fresh_env

from orchestration.paper import finished
from orchestration.results import read_parquet, write_parquet


@pytest.mark.fmu
def test_ctrl_c_stops_the_running_co_simulation_and_starts_no_other(ssp_archives: dict[str, Path],
                                                                    tmp_path: Path) -> None:
    ssp = ssp_archives["example2"].parent
    out = tmp_path / "results"
    proc = subprocess.Popen([sys.executable, "-m", "orchestration.paper", "--ssp-dir", str(ssp), "--out", str(out),
                             "--variants", "example2", "example1_strategy1", "--workers", "1"],
                            cwd=tmp_path, env=fresh_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    time.sleep(3.0)  # the first co-simulation has started (loading or stepping: either is held)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 130, err[-3000:]
    assert re.search(r"paper: interrupted: 0 of 2 co-simulations finished, results in \S+; --resume runs the "
                     r"others", err), err[-3000:]
    first = out / "example2.parquet"
    meta = {k.decode(): v.decode() for k, v in pq.read_schema(first).metadata.items()}
    assert meta["interrupted"] == "True" and meta["complete"] == "False", meta
    t = read_parquet(first)["time"]
    assert len(t) >= 1 and t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert not (out / "example1_strategy1.parquet").exists()
    assert not finished(first)


def test_resume_reruns_an_interrupted_or_missing_result_only(tmp_path: Path) -> None:
    rows = np.zeros(2, dtype=[("time", float)])
    rows["time"] = [0.0, 0.01]
    write_parquet(tmp_path / "done.parquet", rows, {"complete": "True", "interrupted": "False"})
    write_parquet(tmp_path / "diverged.parquet", rows, {"complete": "False", "interrupted": "False"})
    write_parquet(tmp_path / "stopped.parquet", rows, {"complete": "False", "interrupted": "True"})
    assert finished(tmp_path / "done.parquet") and finished(tmp_path / "diverged.parquet")
    assert not finished(tmp_path / "stopped.parquet") and not finished(tmp_path / "missing.parquet")
