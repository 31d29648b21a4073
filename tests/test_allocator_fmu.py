"""Allocator FMU: the wrapper in-process (no build), the strategy SSV files, the built FMU through fmpy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from fmu_driver import SlaveRunner, isolated, run_sequence, simulate_default
from wrappers import wrapper_class

from microraptor import frames
from microraptor.allocation import (
    EffectorState,
    FlightState,
    MomentDemand,
    TranslationalDemand,
    TwoStageAllocator,
)
from microraptor.signals import ALLOCATOR_COMMANDS, ALLOCATOR_DIAGNOSTICS, ALLOCATOR_INPUTS, STAGE1_OUTPUTS

REAL_OUT = [s.name for s in STAGE1_OUTPUTS + ALLOCATOR_COMMANDS]
DIAG_OUT = [s.name for s in ALLOCATOR_DIAGNOSTICS if s.type != "Real" or not s.name.endswith("solve_time")]
OUT = REAL_OUT + DIAG_OUT
ROUND_OFF = 1e-9  # same solver, same warm starts: agreement to solver round-off
H = 0.01
N = 120
STATE = ("V", "gamma", "chi", "alpha", "beta", "mu", "p", "q", "r")
EFFECTORS = ("T_L", "T_R", "T_F", "delta_L", "delta_R", "delta_F", "delta_a", "delta_e")


def _inputs(k: int) -> dict[str, float]:
    """A transition-like cycle sequence: slowing down, turning, moments wobbling, fan cut at k = 80."""
    t = H * k
    V = 12.0 - 10.0 * t / (H * N)
    d = {"Vdot_des": -0.5 + 0.2 * math.sin(t), "chidot_des": 0.05 * math.sin(0.5 * t),
         "gammadot_des": 0.01, "l_c": 0.1 * math.sin(2 * t), "m_c": 0.2, "n_c": 0.02,
         "V": V, "gamma": 0.02, "chi": 0.1, "alpha": 0.1, "beta": 0.0, "mu": 0.02,
         "p": 0.0, "q": 0.01, "r": 0.0, "T_L": 6.0, "T_R": 6.0, "T_F": 8.0 if k < 80 else 0.0,
         "delta_L": -0.3, "delta_R": -0.3, "delta_F": 0.0, "delta_a": 0.0, "delta_e": 0.0,
         "fan_on": k < 80}
    # the same demand as NED acceleration in the measured frame (the controller publishes both)
    a_k = (d["Vdot_des"], V * d["chidot_des"] * math.cos(d["gamma"]), -V * d["gammadot_des"])
    a_ned = frames.matvec(frames.transpose(frames.L_kg(d["gamma"], d["chi"])), a_k)
    d.update(ax_des=a_ned[0], ay_des=a_ned[1], az_des=a_ned[2], gamma_k=d["gamma"], chi_k=d["chi"])
    return d


def _run(runner, n: int = N) -> np.ndarray:
    rows = []
    for k in range(n):
        runner.set(_inputs(k))
        runner.step(H)
        rows.append(runner.get(OUT))
    return np.array(rows, dtype=float)


def _core(n: int = N) -> np.ndarray:
    alloc = TwoStageAllocator()
    rows = []
    for k in range(n):
        u = _inputs(k)
        r = alloc.step(TranslationalDemand(u["Vdot_des"], u["chidot_des"], u["gammadot_des"],
                                           (u["ax_des"], u["ay_des"], u["az_des"]), u["gamma_k"], u["chi_k"]),
                       MomentDemand(u["l_c"], u["m_c"], u["n_c"]),
                       FlightState(*(u[s] for s in STATE)), u["fan_on"],
                       EffectorState(*(u[s] for s in EFFECTORS)), H)
        r1, r2 = r.stage1, r.stage2
        c = r2.commands.as_tuple()
        mask = sum(1 << i for i, s in enumerate(r2.saturated) if s)
        diag = [r1.info.success, r1.info.fallback, r1.info.iterations, r2.info.success, r2.info.fallback,
                r2.info.iterations, r2.fan_active, mask, *r2.achieved.as_tuple(), r2.miss(forces=True),
                r2.miss(forces=False)]
        rows.append([r1.alpha_c, r1.beta_c, r1.mu_c, r1.Tx_c, r1.Ty_c, r1.Tz_c, *c, *diag])
    return np.array(rows, dtype=float)


def test_inputs_cover_the_interface():
    assert set(_inputs(0)) == {s.name for s in ALLOCATOR_INPUTS} - {"phi", "theta", "psi"}


def test_in_process_wrapper_matches_core():
    Allocator = wrapper_class("Allocator")

    got = _run(SlaveRunner(Allocator))
    want = _core()
    np.testing.assert_allclose(got, want, rtol=ROUND_OFF, atol=ROUND_OFF)
    fan = OUT.index("fan_model_on")
    assert got[:70, fan].all() and not got[85:, fan].any()  # Eq. 14 -> Eq. 15 when the fan is cut


def test_strategy_ssv_files_are_current(tmp_path):
    from orchestration.variants import ALLOCATOR_STRATEGIES, SSP, write_allocator_strategies

    for p in write_allocator_strategies(tmp_path):
        assert p.read_bytes() == (SSP / p.name).read_bytes(), f"regenerate ssp/{p.name}"
    assert set(ALLOCATOR_STRATEGIES) == {"strategy1", "strategy2"}


def test_strategy2_ssv_reaches_the_core():
    Allocator = wrapper_class("Allocator")
    from orchestration.ssp import load_ssv
    from orchestration.variants import ALLOCATOR_STRATEGIES, SSP

    values = {pv.name: pv.value for pv in load_ssv(SSP / ALLOCATOR_STRATEGIES["strategy2"])}
    a, b = SlaveRunner(Allocator), SlaveRunner(Allocator, start=values)
    for r in (a, b):
        for k in range(30):
            r.set(_inputs(k))
            r.step(H)
    # strategy 2 trades the fan for angle of attack: a larger alpha_c and less fan thrust
    (aa, fa), (ab, fb) = a.get(["alpha_c", "T_F_cmd"]), b.get(["alpha_c", "T_F_cmd"])
    assert ab > aa and fb < fa


@pytest.mark.fmu
def test_built_fmu_validates_clean(built_fmus):
    assert validate_fmu(str(built_fmus["Allocator"])) == []


@pytest.mark.fmu
def test_built_fmu_matches_in_process_wrapper(built_fmus):
    Allocator = wrapper_class("Allocator")

    res = isolated(run_sequence, str(built_fmus["Allocator"]), [_inputs(k) for k in range(N)], OUT, h=H)
    assert res["error"] is None, res["error"]
    b = _run(SlaveRunner(Allocator))
    np.testing.assert_allclose(res["outputs"][1:], b, rtol=ROUND_OFF, atol=ROUND_OFF)


@pytest.mark.fmu
def test_built_fmu_rejects_nan_input_naming_it(built_fmus):
    res = isolated(run_sequence, str(built_fmus["Allocator"]), [{}, {"m_c": float("nan")}], OUT, h=H)
    assert res["error"] is not None and res["failed_at"] == 1
    assert any(status >= 3 and "m_c" in msg for status, msg in res["log"])
    assert np.all(np.isfinite(res["outputs"]))


@pytest.mark.fmu
def test_default_experiment_answers_default_inputs(built_fmus):
    res = isolated(simulate_default, str(built_fmus["Allocator"]))
    assert res["time"][-1] == pytest.approx(2.0)
    for name in REAL_OUT:
        assert np.all(np.isfinite(res[name])), name
    assert np.all(res["stage1_success"]) and not np.any(res["stage2_fallback"])
    # upward thrust first; then alpha_c rises at the pace of the wind-angle change term, lift takes over
    assert res["Tz_c"][0] < -5.0 and res["T_F_cmd"][0] > 1.0
    assert np.all(np.diff(res["alpha_c"]) >= -1e-12) and res["alpha_c"][-1] > res["alpha_c"][0]
    assert res["Tz_c"][-1] > res["Tz_c"][0]
