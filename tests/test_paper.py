"""The paper's examples end to end through the FMUs: what a faithful run must show (docs/readings.md).

One session fixture runs the README's main job (``python -m orchestration.paper``: all five SSP
variants through the four FMUs) into a temporary folder; the tests read its Parquet results.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmu_driver import fresh_env

from orchestration.paper import (
    MIRROR_PAIRS,
    analyse,
    at,
    force_balance,
    load_results,
    mirror_pair,
    paper_rows,
    tracking,
    vertical_balance,
)
from orchestration.variants import VARIANTS

DEG = math.pi / 180
TRACK_RMS, TRACK_MAX = 1.0, 3.0  # m
DISTURBED_FACTOR = 3.0  # disturbed error within 3x the undisturbed one
C1_TOL = 2.0  # N: vertical thrust against m g at 193.3 s (docs/readings.md C1)
C1_ACCOUNTED_TOL = 0.3  # N: thrust + lift - m g against m a_up (the disturbance is off in these runs)
RATE_TOL = 1e-9

@pytest.fixture(scope="session")
def paper_out(ssp_archives: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The README's main job, once: its output folder."""
    ssp = next(iter(ssp_archives.values())).parent
    out = tmp_path_factory.mktemp("results")
    proc = subprocess.run([sys.executable, "-m", "orchestration.paper", "--ssp-dir", str(ssp), "--out", str(out)],
                          capture_output=True, text=True, env=fresh_env(), timeout=3000)
    # A run that leaves the physical envelope is stopped and reported as diverged, with its results
    # up to then kept (the tracking tests judge it); the job fails only for other errors.
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    failures = [ln for ln in proc.stderr.splitlines() if "FAILED:" in ln]
    assert all("diverged" in ln for ln in failures), failures
    for name in ("report.md", "fig08_flight_path.png", "fig12_engine_states_strategy2.png", "fig14_example2.png"):
        assert (out / name).exists(), name
    return out


@pytest.fixture(scope="session")
def paper_out_native(native_archives: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The main job on the native archives (``--native``: the same five systems, the four twins in C)."""
    ssp = next(iter(native_archives.values())).parent
    out = tmp_path_factory.mktemp("results_native")
    proc = subprocess.run([sys.executable, "-m", "orchestration.paper", "--native", "--ssp-dir", str(ssp),
                           "--out", str(out)], capture_output=True, text=True, env=fresh_env(), timeout=3000)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return out


@pytest.fixture(scope="session")
def paper_python(paper_out: Path) -> dict[str, np.ndarray]:
    return load_results(paper_out, list(VARIANTS))


@pytest.fixture(scope="session", params=["python", "native"])
def paper(request: pytest.FixtureRequest) -> dict[str, np.ndarray]:
    """The five runs through the Python FMUs, and through the native archives: the paper's tests hold for both."""
    if request.param == "python":
        return request.getfixturevalue("paper_python")
    return load_results(request.getfixturevalue("paper_out_native"), list(VARIANTS))


@pytest.mark.slow
@pytest.mark.fmu
def test_the_native_archives_fly_as_the_python_ones(paper_python, paper_out_native: Path) -> None:
    """Each ``<variant>_native.ssp`` reproduces its Python archive's flight: every plant output over the whole
    flight within 1e-9 (relative, or absolute near zero), the position within 1e-6 m."""
    native = load_results(paper_out_native, list(VARIANTS))
    for v in VARIANTS:
        a, b = paper_python[v.name], native[v.name]
        assert len(a) == len(b) == round(v.stop_time / v.step_size) + 1, v.name
        plant = [n for n in a.dtype.names if n.startswith("Plant.")]
        assert len(plant) > 20
        for n in plant:
            np.testing.assert_allclose(np.asarray(b[n], float), np.asarray(a[n], float), rtol=1e-9, atol=1e-9,
                                       err_msg=f"{v.name}: {n}")
        for n in ("Plant.x", "Plant.y", "Plant.z"):
            assert np.max(np.abs(np.asarray(a[n], float) - np.asarray(b[n], float))) <= 1e-6, (v.name, n)


@pytest.mark.slow
@pytest.mark.fmu
def test_the_report_says_what_the_runs_say(paper_out: Path, paper_python) -> None:
    """Every number of the run table and of the tracking finding is the runs' own."""
    text = (paper_out / "report.md").read_text()
    a = analyse(paper_python)
    for name, h in a["health"].items():
        row = next(line for line in text.splitlines() if line.startswith(f"| {name} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert [float(c) for c in cells[6:9]] == pytest.approx(
            [h["vane_on_stop"], h["stage2_unmet"], h["solver_failed"]], abs=0.051), (name, cells)
    rms = [tr["rms"] for tr in a["tracking"].values()]
    assert f"position error RMS {min(rms):.2f}-{max(rms):.2f} m over the {len(rms)} runs" in text
    for table in ("Table 2", "Table 3"):  # both runs beside the paper, and which fits better
        assert f"## {table}: strategy" in text and "(simulated undisturbed / disturbed / paper)" in text
    assert text.count("C9 pair difference of T_L + T_R") == 2


@pytest.mark.slow
@pytest.mark.fmu
def test_remaking_one_variant_keeps_the_others_in_the_report(paper_out: Path, tmp_path: Path) -> None:
    out = tmp_path / "results"
    shutil.copytree(paper_out, out)
    before = (out / "report.md").read_text()
    proc = subprocess.run([sys.executable, "-m", "orchestration.paper", "--out", str(out), "--skip-run",
                           "--variants", "example2"], capture_output=True, text=True, env=fresh_env(), timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    after = (out / "report.md").read_text()
    for section in ("## Table 2", "## Table 3", "## Table 4", "C1 (example1_strategy1"):
        assert section in after, section
    for v in VARIANTS:
        assert f"| {v.name} |" in after, v.name
    assert after == before  # the same results give the same report


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize("base", ["example1_strategy1", "example1_strategy2"])
def test_tracking_with_and_without_disturbance(paper, base):
    clean, dist = tracking(paper[base]), tracking(paper[f"{base}_disturbed"])
    assert clean["rms"] < TRACK_RMS and clean["max"] < TRACK_MAX, clean
    assert dist["max"] < DISTURBED_FACTOR * clean["max"], (dist, clean)
    assert dist["rms"] < DISTURBED_FACTOR * clean["rms"], (dist, clean)


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize("base", ["example2"])
def test_example2_tracking(paper, base):
    tr = tracking(paper[base])
    assert tr["rms"] < TRACK_RMS and tr["max"] < TRACK_MAX, tr


ROW_BALANCE_TOL = 2.0  # N: how closely a Table 4 row must balance vertically (C1's tolerance)
TABLE4_ALPHA_TOL, TABLE4_TF_TOL = 6.0, 5.0  # deg, N


def balance_band(row: dict[str, float]) -> tuple[float, float]:
    """Airspeeds (m/s) at which a Table 4 row balances its weight in level flight within ROW_BALANCE_TOL.

    The row's thrusts and deflections through Eq. 14, its alpha, beta, mu through the aero model
    and the wind-to-flight-path rotation of Eq. 2: the vertical force of thrust, aero and weight.
    """
    from microraptor.aero import FullEnvelopeAero
    from microraptor.frames import L_ka, L_kb, matvec
    from microraptor.params import default_params
    from microraptor.propulsion import effector_wrench

    vp = default_params()
    aero = FullEnvelopeAero(vp.aero, vp.geometry, vp.environment)
    a, b, mu = (row[k] * DEG for k in ("alpha", "beta", "mu"))
    Tx, Ty, Tz, *_ = effector_wrench(row["T_L"], row["T_R"], row["T_F"], row["delta_L"] * DEG,
                                     row["delta_R"] * DEG, row["delta_F"] * DEG, vp.geometry)
    thrust_down = matvec(L_kb(a, b, mu), (Tx, Ty, Tz))[2]
    inside = []
    for V in np.arange(0.0, 30.0, 0.01):
        drag, side, lift = aero.forces(V, a, b)
        down = thrust_down + matvec(L_ka(mu), (-drag, side, -lift))[2] + vp.mass.m * vp.environment.g
        if abs(down) <= ROW_BALANCE_TOL:
            inside.append(V)
    assert inside, row
    return min(inside), max(inside)


@pytest.mark.slow
@pytest.mark.fmu
def test_example2_flies_where_table4_balances(paper):
    """Table 4 at 16.03 s and 25.71 s: alpha and the fan thrust as the paper's, at an airspeed where its rows
    balance vertically (the rows pin the airspeed: the fan and nozzles carry most of the weight)."""
    res = paper["example2"]
    for t, row in paper_rows("table4").items():
        low, high = balance_band(row)
        assert low <= at(res, "Plant.V", t) <= high, (t, at(res, "Plant.V", t), low, high)
        assert abs(at(res, "Plant.alpha", t) / DEG - row["alpha"]) <= TABLE4_ALPHA_TOL, t
        assert abs(at(res, "Plant.T_F", t) - row["T_F"]) <= TABLE4_TF_TOL, t


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize("base", ["example1_strategy1", "example1_strategy2"])
def test_C1_hover_weight_is_carried_by_thrust_and_lift(paper, base):
    c1 = vertical_balance(paper[base], 193.3)
    assert abs(c1["thrust_up"] - c1["weight"]) < C1_TOL, c1
    residual = c1["thrust_up"] + c1["aero_up"] - c1["weight"] - c1["inertia_up"]
    assert abs(residual) < C1_ACCOUNTED_TOL, c1


@pytest.mark.slow
@pytest.mark.fmu
def test_every_command_inside_position_and_rate_limits(paper):
    """Eq. 19 on what the allocator commands (the plant's own clamps would hide a command beyond a limit)."""
    from microraptor.params import default_params

    vp = default_params()
    a = analyse(paper)
    assert all(not v for v in a["limits"].values()), a["limits"]
    for name, res in paper.items():
        dt = np.diff(res["time"])
        for eff, rate in (("delta_L", vp.engines.delta_rate), ("delta_R", vp.engines.delta_rate),
                          ("delta_F", vp.fan.vane_rate), ("delta_a", 0.5 * vp.surfaces.rate),
                          ("delta_e", 0.5 * vp.surfaces.rate)):
            cmd = np.asarray(res[f"Allocator.{eff}_cmd"])
            # the first cycle's window starts at the effectors the plant holds at t0 (its trim), every
            # later one at the previous command
            steps = np.abs(np.diff(np.concatenate([[res[f"Plant.{eff}"][0]], cmd[1:]])))
            assert np.max(steps / dt) <= rate * (1 + RATE_TOL), (name, eff)


@pytest.mark.slow
@pytest.mark.fmu
def test_strategy1_keeps_a_small_attitude_and_uses_the_fan_in_hover(paper):
    s1 = paper["example1_strategy1"]
    t1 = np.asarray(s1["time"])
    assert t1[-1] == pytest.approx(280.0)
    assert np.max(np.abs(s1["Plant.theta"])) < 25 * DEG
    assert np.max(np.abs(np.asarray(s1["Plant.alpha"])[t1 > 40.0])) < 25 * DEG
    assert at(s1, "Plant.T_F", 190.0) > 5.0
    assert at(s1, "Plant.delta_L", 190.0) < -60 * DEG and at(s1, "Plant.delta_R", 190.0) < -60 * DEG


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize("base", ["example1_strategy2"])
def test_strategy2_raises_alpha_and_keeps_the_fan_off(paper, base):
    s2 = paper[base]
    t2 = np.asarray(s2["time"])
    assert t2[-1] == pytest.approx(280.0)
    near = (t2 > 185.0) & (t2 < 195.0)
    assert np.max(np.asarray(s2["Plant.alpha"])[near]) > 60 * DEG
    off = (t2 > 61.0) & (t2 < 130.0)  # the fan is off from 60 s; its thrust decays with its lag
    assert np.max(np.asarray(s2["Plant.T_F"])[off]) < 1e-3
    assert np.max(np.abs(np.asarray(s2["Plant.delta_F"])[off])) < 1e-9


FAN_AT_REST = 0.05  # N: the fan at the cruise rows (both tables print 0)


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize(("base", "restart"), [("example1_strategy1", 153.0), ("example1_strategy2", 153.0)])
def test_the_fan_rests_in_cruise_and_restarts_for_the_deceleration(paper, base, restart):
    """Tables 2 and 3 at 117 s and 260.2 s: T_F = 0.  The fan restarts from rest when the engines alone
    miss their demand: at 153 s (10 m/s, decelerating into hover) it carries part of the weight."""
    res = paper[base]
    for t in (117.0, 260.2):
        assert at(res, "Plant.T_F", t) <= FAN_AT_REST, (base, t)
    assert at(res, "Plant.T_F", restart) > 1.0
    t = np.asarray(res["time"])
    cruise = (t > 100.0) & (t < 118.0)
    assert np.max(np.asarray(res["Plant.T_F"])[cruise]) <= FAN_AT_REST


SPLIT_TOL = 1.0  # N: largest |T_L - T_R| where nothing asks for a split (Table 3 at 117 s: 0.04 N)
BETA_STD_DEG = 0.5  # deg


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize(("base", "t0", "t1"), [
    # fan-off cruise, yaw only from differential thrust (with the observer at 0.15 s: the engines
    # took turns at zero thrust, 9.7 N mean split, 2.5 deg of sideslip wobble at 0.8 Hz)
    ("example1_strategy2", 100.0, 118.0),
    # deceleration into hover at 10-15 m/s (Eq. 18 alone: mirror-image splits every half second,
    # up to 9.3 N and 42 deg between the nozzles)
    ("example1_strategy1", 140.0, 160.0),
])
def test_engines_share_the_load(paper, base, t0, t1):
    res = paper[base]
    t = np.asarray(res["time"])
    span = (t > t0) & (t < t1)
    split = np.abs(np.asarray(res["Plant.T_L"]) - np.asarray(res["Plant.T_R"]))[span]
    assert split.max() < SPLIT_TOL, split.max()
    assert np.std(np.asarray(res["Plant.beta"])[span]) < BETA_STD_DEG * DEG


PATH_ACCEL_REL = 0.05  # m a of the vehicle against m a_c of the Eq. 21 reference at the table times


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize(("base", "table"), [("example1_strategy1", "table2"), ("example1_strategy2", "table3")])
def test_C9_mirror_times_differ_by_the_path_acceleration(paper, base, table):
    """C9 with Newton's second law: the table pairs fly the same speed with opposite accelerations.

    At each time thrust + aero + weight = m a closes; the vehicle's m a is the reference's; and
    once the thrust that m a takes is set aside, the pair agrees to within the force differences
    the paper's own pair shows: what differs between the mirror times is the path's acceleration.
    """
    res = paper[base]
    rows = paper_rows(table)
    for t1, t2 in MIRROR_PAIRS:
        for t in (t1, t2):
            f = force_balance(res, t)
            miss = [f["thrust"][j] + f["aero"][j] + f["weight"][j] - f["inertia"][j] for j in range(3)]
            assert max(abs(v) for v in miss) < C1_ACCOUNTED_TOL, (t, miss)
        d = mirror_pair(res, t1, t2)
        assert abs(d["path"]) > 3.0 and d["inertia"] == pytest.approx(d["path"], rel=PATH_ACCEL_REL), (t1, t2, d)
        paper_frc = max(abs(rows[t1][k] - rows[t2][k]) for k in ("T_L", "T_R", "T_F"))
        assert abs(d["rest"]) <= paper_frc, (t1, t2, d, paper_frc)  # the thrust difference m a leaves


