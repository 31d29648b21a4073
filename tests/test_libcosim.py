"""A second engine: libcosim (libcosimpy) runs our Example 1 SSD, and agrees with our Jacobi master."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from fmu_driver import fresh_env

STOP = 280.0  # s: the whole of Example 1
# Both engines step all four FMUs in parallel (Jacobi) at 100 Hz, but they start differently:
# libcosim applies start values and enters the first step without our repeated initial
# propagation, so the allocator's and controller's first outputs differ; the loop is stable, so
# the two trajectories converge, and what is left is the feedback's sensitivity to that start.
AGREE_POSITION = 0.5  # m, largest difference of the NED position over the run
TRACK_RMS, TRACK_MAX = 1.0, 3.0  # m, the closed-loop tracking requirement
VARS = ["Plant.x", "Plant.y", "Plant.z", "Scenario.x_c", "Scenario.y_c", "Scenario.z_c"]


@pytest.fixture(scope="module")
def both_engines(ssp_archives, tmp_path_factory):
    """libcosim and our master (Jacobi) on Example 1, strategy 1, 280 s; ``(libcosim, ours)`` results."""
    tmp_path = tmp_path_factory.mktemp("engines")
    archive = ssp_archives["example1_strategy1"]
    lc_out, our_out = tmp_path / "libcosim.npz", tmp_path / "jacobi.csv"
    lc = subprocess.Popen([sys.executable, "-m", "orchestration.libcosim_run", str(archive.with_suffix("")),
                           str(STOP), str(lc_out), *VARS], cwd=tmp_path, env=fresh_env(),
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ours = subprocess.run([sys.executable, "-m", "orchestration.cli", "run", str(archive),
                           "--algorithm", "jacobi", "--output-file", str(our_out)], cwd=tmp_path, env=fresh_env(),
                          capture_output=True, text=True, timeout=1800)
    _, lc_err = lc.communicate(timeout=1800)
    assert lc.returncode == 0, lc_err[-3000:]
    assert ours.returncode == 0, ours.stderr
    from orchestration.results import read_csv

    return np.load(lc_out), read_csv(our_out)


@pytest.mark.slow
@pytest.mark.fmu
def test_libcosim_runs_our_example1_ssd_to_the_end(both_engines):
    a, b = both_engines
    assert a["time"][-1] >= STOP - 0.02 and np.asarray(b["time"])[-1] == pytest.approx(STOP)
    n = min(a["time"].size, b["time"].size)
    np.testing.assert_allclose(a["time"][:n], np.asarray(b["time"])[:n], atol=1e-9)
    for c in "xyz":
        assert np.all(np.isfinite(a[f"Plant.{c}"]))


@pytest.mark.slow
@pytest.mark.fmu
def test_libcosim_tracks_and_agrees_with_our_jacobi(both_engines):
    a, b = both_engines
    n = min(a["time"].size, b["time"].size)
    for res in (a, b):
        e = np.sqrt(sum((np.asarray(res[f"Plant.{c}"])[:n] - np.asarray(res[f"Scenario.{c}_c"])[:n]) ** 2
                        for c in "xyz"))
        assert np.sqrt(np.mean(e ** 2)) < TRACK_RMS and e.max() < TRACK_MAX
    d = np.sqrt(sum((a[f"Plant.{c}"][:n] - np.asarray(b[f"Plant.{c}"])[:n]) ** 2 for c in "xyz"))
    assert d.max() < AGREE_POSITION, f"engines differ by up to {d.max():.3f} m at t = {a['time'][int(d.argmax())]}"
