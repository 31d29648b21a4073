"""Portable FMUs: any number of loads in one process, beside another build, nothing shared between runs.

Each instance of our FMUs imports its own copy of the wrapper, the core and pythonfmu from
its ``resources`` folder under a package name of its own (``fmus/microraptor_fmu_loader_1.py``)
and maps its own copy of every compiled library; this process has imported the checkout's
core besides.  The references are fresh processes that load one FMU once.
"""

from __future__ import annotations

import gc
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmu_driver import fresh_env, isolated, simulate_for

from orchestration import ssp
from orchestration.run import simulate

ROOT = Path(__file__).resolve().parent.parent
ORDER = ("Plant", "Scenario", "Controller", "Allocator")
STOP, H = 1.0, 0.01  # s: one second of each FMU's default inputs


def wall_clock(name: str) -> bool:
    """The solvers' solve times: wall-clock diagnostics, the one output that is not a result."""
    return name.endswith("_solve_time")


def _assert_same(a: np.ndarray, b: np.ndarray, what: str) -> None:
    assert a.dtype.names == b.dtype.names, what
    for name in a.dtype.names:
        if not wall_clock(name):
            np.testing.assert_array_equal(a[name], b[name], err_msg=f"{what}: {name}")


@pytest.mark.fmu
def test_fmpy_simulates_each_fmu_in_turn_in_one_process(built_fmus):
    """fmpy.simulate_fmu on the four FMUs in turn and again in reverse, in this one process."""
    fresh = {name: isolated(simulate_for, str(built_fmus[name]), STOP, H) for name in ORDER}
    loaded = set(sys.modules)  # wrapper classes of other tests stay loaded in this process
    for order in (ORDER, ORDER[::-1]):
        for name in order:
            _assert_same(simulate_for(built_fmus[name], STOP, H), fresh[name], f"{name} after {order}")
    gc.collect()
    left = [m for m in set(sys.modules) - loaded if m.startswith("_microraptor_fmu_")]
    assert not left, f"freed instances left their modules loaded: {left[:5]}"
    assert not [p for p in sys.path if "resources" in p and not os.path.isdir(p)], "stale folders on sys.path"


def _second_build(tmp: Path) -> Path:
    """Plant.fmu built from a copy of the checkout whose core and compiled libraries differ."""
    copy = tmp / "checkout"
    for part in ("microraptor", "fmus"):
        shutil.copytree(ROOT / part, copy / part, ignore=shutil.ignore_patterns("__pycache__", "_compiled"))
    frames = copy / "microraptor" / "frames.py"
    frames.write_text(frames.read_text() + "\n# a second build: another build id and library keys\n")
    codegen = copy / "microraptor" / "codegen.py"
    text = codegen.read_text()
    assert '"-O2"' in text
    codegen.write_text(text.replace('"-O2"', '"-O1"'))  # other machine code in every library
    env = dict(fresh_env(), PYTHONPATH=str(copy))
    proc = subprocess.run([sys.executable, "-m", "fmus.build", "Plant", "--out", str(tmp / "fmus")], cwd=copy,
                          env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp / "fmus" / "Plant.fmu"


def _libraries(fmu: Path) -> set[str]:
    import zipfile

    with zipfile.ZipFile(fmu) as z:
        return {Path(n).name for n in z.namelist() if "/_compiled/" in n}


@pytest.mark.fmu
@pytest.mark.slow
def test_a_plant_of_another_build_flies_beside_this_builds_fmus(ssp_archives, built_fmus, tmp_path):
    other = _second_build(tmp_path)
    assert not _libraries(other) & _libraries(built_fmus["Plant"]), "the second build's libraries are not its own"
    own = ssp_archives["example1_strategy1"].with_suffix("")
    swapped = tmp_path / "swapped"
    shutil.copytree(own, swapped)
    shutil.copy(other, swapped / "resources" / "Plant.fmu")
    runs = [simulate(ssp.load(d), stop_time=5.0, progress=False).result for d in (own, swapped, own)]
    _assert_same(runs[1], runs[0], "the other build's Plant")
    _assert_same(runs[2], runs[0], "the same archive again after the other build ran")


LIBCOSIM_ALL = """
import sys, numpy as np
from orchestration.libcosim_run import run
dirs, stop, variables, out = sys.argv[1].split(","), float(sys.argv[2]), sys.argv[3].split(","), sys.argv[4]
runs = [(d, run(d, stop, variables)) for d in dirs] + [(dirs[0] + "#2", run(dirs[0], stop, variables))]
np.savez(out, **{f"{d}|{v}": a for d, r in runs for v, a in r.items() if v != "wall"})
"""


@pytest.mark.fmu
@pytest.mark.slow
def test_libcosim_runs_all_five_archives_in_one_process(ssp_archives, tmp_path):
    """libcosim runs the five archives one after another in one process; each agrees with our Jacobi run."""
    stop = 5.0
    dirs = [str(a.with_suffix("")) for a in ssp_archives.values()]
    variables = ["Plant.x", "Plant.y", "Plant.z"]
    out = tmp_path / "libcosim.npz"
    proc = subprocess.Popen([sys.executable, "-c", LIBCOSIM_ALL, ",".join(dirs), str(stop), ",".join(variables),
                             str(out)], cwd=tmp_path, env=fresh_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    ours = {d: simulate(ssp.load(d), stop_time=stop, algorithm="jacobi", progress=False).result for d in dirs}
    _, err = proc.communicate(timeout=1800)
    assert proc.returncode == 0, err[-3000:]
    lc = np.load(out)
    from test_libcosim import AGREE_POSITION

    for d in dirs:
        ours_d = ours[d]
        n = min(lc[f"{d}|time"].size, ours_d.size)
        dist = np.sqrt(sum((lc[f"{d}|{v}"][:n] - ours_d[v][:n]) ** 2 for v in variables))
        assert dist.max() < AGREE_POSITION, f"{Path(d).name}: libcosim and our master differ by {dist.max():.3f} m"
    first = dirs[0]
    for v in variables:  # the archive run again after four others: the same run
        np.testing.assert_array_equal(lc[f"{first}#2|{v}"], lc[f"{first}|{v}"], err_msg=v)


@pytest.mark.fmu
def test_load_run_free_cycles_keep_libraries_and_modules_bounded(built_fmus, tmp_path):
    """24 fmpy load/run/free cycles in one process (the script's 1,000-cycle run is in the README)."""
    fmus = [str(built_fmus[n]) for n in ORDER]
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "load_cycles.py"), "--cycles", "24",
                           "--every", "8", *fmus], cwd=tmp_path, env=fresh_env(), capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    rows = [line.split() for line in proc.stdout.splitlines() if line.split() and line.split()[0].isdigit()]
    rss = [float(r[1]) for r in rows]
    assert len(rows) == 3 and all(r[3] == "0" for r in rows), proc.stdout
    assert rss[-1] - rss[0] < 16.0, f"resident memory grew by {rss[-1] - rss[0]:.1f} MiB in 16 cycles"

