"""The four-FMU closed loop against the in-process reference loop, and the SSP sources."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmu_driver import fresh_env

from orchestration.results import read_csv

ROOT = Path(__file__).resolve().parent.parent
ROUND_OFF = 1e-9  # relative to each column's largest magnitude
COMPARE_TIME = 30.0  # s


def _run_cli(archive: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    # A fresh process: the FMUs refuse to share an interpreter with the checkout's core.
    return subprocess.run([sys.executable, "-m", "orchestration.cli", "run", str(archive), "--output-file",
                           str(out), *extra], capture_output=True, text=True, env=fresh_env(), cwd=out.parent,
                          timeout=900)


@pytest.mark.fmu
@pytest.mark.parametrize("algorithm", ["gauss-seidel"])
def test_fmu_loop_reproduces_reference_loop(ssp_archives, tmp_path, algorithm):
    out = tmp_path / "fmu.csv"
    proc = _run_cli(ssp_archives["example1_strategy1_disturbed"], out, "--stop-time", str(COMPARE_TIME),
                    "--algorithm", algorithm)
    assert proc.returncode == 0, proc.stderr
    fmu = read_csv(out)
    # The reference loop runs in a fresh process too: both then see one environment (the thread
    # counts of the numerical libraries, which other tests' clusters may have set, change the
    # last bits of some results, and the closed loop amplifies them).
    ref_out = tmp_path / "ref.npz"
    proc = subprocess.run([sys.executable, str(Path(__file__).with_name("reference_run.py")),
                           "example1_strategy1_disturbed", str(COMPARE_TIME), str(ref_out)],
                          capture_output=True, text=True, env=fresh_env(), timeout=900)
    assert proc.returncode == 0, proc.stderr
    data = np.load(ref_out)
    columns = {k.replace("__", "."): data[k] for k in data.files if k != "time"}
    np.testing.assert_array_equal(np.asarray(fmu["time"]), data["time"])
    for name, col in columns.items():
        got = np.asarray(fmu[name], dtype=float)
        scale = max(float(np.max(np.abs(col))), 1e-12)
        assert np.max(np.abs(got - col)) <= ROUND_OFF * scale, name
    # The comparison is not between two resting states: the vehicle climbed and sped up.
    assert columns["Plant.z"][-1] < -50.0 and columns["Plant.V"][-1] > 7.0


@pytest.mark.fmu
def test_every_variant_validates_against_its_fmus(ssp_archives):
    env = fresh_env()
    for name, path in ssp_archives.items():
        proc = subprocess.run([sys.executable, "-m", "orchestration.cli", "validate", str(path)],
                              capture_output=True, text=True, env=env, timeout=300)
        assert proc.returncode == 0, (name, proc.stderr)
        assert "4 components" in proc.stdout


def test_ssp_sources_are_current(tmp_path):
    from orchestration.variants import write_sources

    for p in write_sources(tmp_path):
        rel = p.relative_to(tmp_path)
        stale = f"ssp/{rel} is stale: run python -m orchestration.variants"
        assert (ROOT / "ssp" / rel).read_bytes() == p.read_bytes(), stale
