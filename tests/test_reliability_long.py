"""Determinism across processes and resident memory over a 1-hour simulated flight, on the built FMUs.

Both run the project's master on the built FMUs in fresh interpreters (a built
FMU refuses a process that has imported the checkout's core, as pytest has).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from reliability_driver import in_fresh_process, long_run

from orchestration import ssd_writer as w
from orchestration.results import read_csv

ROOT = Path(__file__).resolve().parent.parent

ENVELOPE = {("Plant", "V"): (0.0, 80.0), ("Plant", "p"): (-6.3, 6.3), ("Plant", "q"): (-6.3, 6.3),
            ("Plant", "r"): (-6.3, 6.3), ("Plant", "z"): (-1.0e4, 1.0e4)}
"""Physical bounds of a healthy Microraptor flight: airspeed under 80 m/s (2.5 times the fastest
reference, 31 m/s), body rates under one turn per second (6.3 rad/s), within 10 km of the start
altitude.  A run that leaves them has diverged and is stopped."""

WALL_CLOCK_SUFFIX = "_solve_time"
"""Outputs that measure wall time (the allocator's solver diagnostics): the only ones allowed to differ."""

ALTITUDE_TOL_M = 5.0
"""Largest altitude error in the last 10 minutes of the hour: the loop still tracks."""

RSS_GROWTH_MAX = 0.10
"""Allowed relative growth of resident memory between minute 10 and minute 60 of simulated time."""


def envelope() -> tuple[w.BoundSpec, ...]:
    return tuple(w.BoundSpec(e, v, lo, hi) for (e, v), (lo, hi) in ENVELOPE.items())


def closed_loop(folder: Path, built_fmus: dict[str, Path], stop: float) -> Path:
    for name in w.CLOSED_LOOP_ORDER:
        (folder / f"{name}.fmu").write_bytes(built_fmus[name].read_bytes())
    spec = w.closed_loop_ssd("loop", {n: f"{n}.fmu" for n in w.CLOSED_LOOP_ORDER}, stop_time=stop)
    return w.write_ssd(dataclasses.replace(spec, envelope=envelope()), folder / "loop.ssd")


def run_cli(folder: Path, args: list[str], hash_seed: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONHASHSEED=hash_seed)
    cmd = [sys.executable, "-m", "orchestration.cli", "run", *args, "--no-progress", "--quiet"]
    return subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.fmu
def test_identical_inputs_and_seed_give_identical_results_across_processes(
        tmp_path: Path, built_fmus: dict[str, Path]) -> None:
    """The full closed loop, Example 1 with the seeded Eq. 22 disturbance, in processes with other hash seeds.

    The plant starts on the reference (V0 = (1, 0, -2) m/s, docs/readings.md); the envelope is on.
    """
    closed_loop(tmp_path, built_fmus, stop=2.0)
    common = ["loop.ssd", "--start", "Scenario.disturbance_on=true", "--start", "Plant.vx0=1", "--start",
              "Plant.vz0=-2"]
    runs = []
    for k, (seed, hash_seed) in enumerate([("7", "1"), ("7", "2"), ("8", "3")]):
        proc = run_cli(tmp_path, [*common, "--start", f"Scenario.seed={seed}", "--output-file", f"r{k}.csv"],
                       hash_seed)
        assert proc.returncode == 0, proc.stderr
        runs.append(read_csv(tmp_path / f"r{k}.csv"))
    a, b, other = runs
    assert a.dtype.names == b.dtype.names and len(a) == len(b) == 201
    compared = [n for n in a.dtype.names if not n.endswith(WALL_CLOCK_SUFFIX)]
    assert len(compared) > 60
    for n in compared:
        np.testing.assert_array_equal(a[n], b[n], err_msg=f"{n} differs between two processes")
    assert not np.array_equal(a["Scenario.F_xd"], other["Scenario.F_xd"]), "the seed changes nothing"
    assert not np.array_equal(a["Plant.x"], other["Plant.x"])


@pytest.mark.slow
@pytest.mark.fmu
def test_one_hour_flight_keeps_resident_memory_flat(tmp_path: Path, built_fmus: dict[str, Path]) -> None:
    """The full closed loop flies Example 1 for 3600 s: RSS at minute 60 within 10 % of minute 10.

    Example 1's reference is periodic (V_cx = 15 sin(t/30 - pi/2) + 16, altitude held after 40 s),
    so past its 280 s it loops through the transitions again.  To stay within about three minutes
    of wall time the loop runs at 50 Hz (180,000 steps) with one RK4 step of the plant per
    communication step (``h_max`` = 0.02 s), against 100 Hz in the paper; the envelope is on.
    """
    ssd = closed_loop(tmp_path, built_fmus, stop=3600.0)
    starts = {"Plant.vx0": "1", "Plant.vz0": "-2", "Plant.h_max": "0.02", "Scenario.scenario": "1"}
    r, code, err = in_fresh_process(long_run, str(ROOT), str(ssd), 3600.0, 0.02, 60.0, 10.0, starts,
                                    timeout=900)
    assert code == 0 and r is not None, err
    assert r["error"] is None, r["error"]
    rss = dict(r["samples"])
    at10, at60 = rss[600.0], rss[3600.0]
    growth = (at60 - at10) / at10
    assert growth < RSS_GROWTH_MAX, f"RSS grew {100 * growth:.1f} % from minute 10 to 60 ({at10} -> {at60} B)"
    res = r["result"]
    assert res["time"][-1] == pytest.approx(3600.0)
    # it flew the loop the whole hour: altitude held at 80 m, the speed swinging between 1 and 31 m/s
    late = res["time"] > 3000.0
    assert np.max(np.abs(res["Plant.z"][late] - res["Scenario.z_c"][late])) < ALTITUDE_TOL_M
    assert np.max(res["Plant.V"][late]) > 25.0 and np.min(res["Plant.V"][late]) < 5.0
    print(f"1-hour run: wall {r['wall']:.0f} s, RSS minute 10 {at10 / 2**20:.1f} MiB, "
          f"minute 60 {at60 / 2**20:.1f} MiB ({100 * growth:+.2f} %)")
