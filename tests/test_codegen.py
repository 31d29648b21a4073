"""The compiled (CasADi-generated C) solver is the interpreted sqpmethod, run faster.

Both run the same algorithm with the same options, so along a trajectory they must
give the same commands, statuses and iteration counts; where no library can be
made, "auto" falls back to the interpreted solver and "always" refuses, naming why.
"""

from __future__ import annotations

import logging
import math
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from microraptor.aero import default_aero
from microraptor.allocation import (
    EffectorState,
    FlightState,
    MomentDemand,
    TranslationalDemand,
    TwoStageAllocator,
)
from microraptor.allocation._problems import stage1_nlp, stage2_nlp_fan_on
from microraptor.allocation.backends import make_backend
from microraptor.allocation.backends.casadi_codegen import CasadiCodegenBackend, library_for
from microraptor.allocation.backends.casadi_sqp import CasadiSQPBackend, solver_options
from microraptor.allocation.config import default_config
from microraptor.errors import ParameterError

CFG = default_config()


def _config(mode: str, **extra: object):  # noqa: ANN202 - AllocationConfig
    return replace(CFG, casadi_options={**CFG.casadi_options, "codegen": mode, **extra})


def _trajectory(alloc: TwoStageAllocator, n: int = 120) -> list[tuple]:
    """Eq. 21-like speeds, fan on then off, with a roll/yaw wobble: (commands, stage infos) per cycle."""
    eff = EffectorState(6.0, 6.0, 20.0, -1.2, -1.2, 0.0, 0.0, 0.0)
    out = []
    for k in range(n):
        t = 2.0 * k
        V = 15.0 * math.sin(t / 30.0 - 0.5 * math.pi) + 16.0
        prev = alloc.s1.previous
        a, b, m = (prev.alpha_c, prev.beta_c, prev.mu_c) if prev else (0.0, 0.0, 0.0)
        state = FlightState(V, 0.02 * math.sin(0.1 * t), 0.0, a, b, m)
        demand = TranslationalDemand(0.5 * math.cos(t / 30.0 - 0.5 * math.pi), 0.05 * math.sin(0.2 * t), 0.0)
        r = alloc.step(demand, MomentDemand(0.05 * math.sin(0.7 * t), 0.2, 0.02 * math.cos(0.5 * t)),
                       state, k < 80, eff, 0.02)
        eff = r.commands
        out.append((r.commands.as_tuple(), r.stage1.info, r.stage2.info, r.stage1.alpha_c))
    return out


def test_compiled_solver_is_used_by_default() -> None:
    be = make_backend("casadi", stage1_nlp(default_aero), CFG.casadi_options)
    assert isinstance(be, CasadiCodegenBackend)
    assert be.library.is_file()


def test_compiled_and_interpreted_solvers_agree_along_a_trajectory() -> None:
    comp = _trajectory(TwoStageAllocator(config=_config("always")))
    interp = _trajectory(TwoStageAllocator(config=_config("never")))
    statuses = set()
    for k, (c, i) in enumerate(zip(comp, interp, strict=True)):
        assert np.allclose(c[0], i[0], rtol=0.0, atol=1e-9), k
        for a, b in ((c[1], i[1]), (c[2], i[2])):
            assert (a.status, a.iterations, a.success, a.fallback) == (b.status, b.iterations, b.success,
                                                                       b.fallback), k
            statuses.add(a.status)
    assert "Solve_Succeeded" in statuses
    # the fan-off segment ran (Eq. 15 problem): T_F commanded to zero
    assert comp[-1][0][2] == 0.0


def test_iteration_limit_reported_like_sqpmethod() -> None:
    nlp = stage2_nlp_fan_on()
    opts = dict(CFG.casadi_options, max_iter=1)
    comp, interp = CasadiCodegenBackend(nlp, solver_options(opts)), CasadiSQPBackend(nlp, opts)
    p = np.zeros(nlp.np)
    p[:3] = (12.0, 0.5, -30.0)  # Tx, Ty, Tz demand far from the start
    p[5:9] = (-1.0, 1.0, -1.0, 1.0)
    p[9:18] = (1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 100.0, 500.0, 1.0)  # weights, prices, pairing
    from microraptor.params import default_params

    p[18:] = list(default_params().to_flat().values())
    lbx = np.array([0.0, 0.0, 0.0, -1.6, -1.6, -0.5] + [0.0] * (nlp.nx - 6))
    ubx = np.array([25.0, 25.0, 40.0, 0.3, 0.3, 0.5] + [math.inf] * (nlp.nx - 6))
    x0 = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0] + [0.0] * (nlp.nx - 6))
    a, b = comp.solve(x0, p, lbx, ubx), interp.solve(x0, p, lbx, ubx)
    assert (a.status, a.iterations) == (b.status, b.iterations) == ("Maximum_Iterations_Exceeded", 1)
    assert np.allclose(a.x, b.x, atol=1e-12)


def test_failed_evaluation_is_a_failed_solve_not_a_crash() -> None:
    nlp = stage1_nlp(default_aero)
    be = CasadiCodegenBackend(nlp, solver_options(CFG.casadi_options))
    p = np.full(nlp.np, math.nan)
    sol = be.solve(np.zeros(nlp.nx), p, np.full(nlp.nx, -1.0), np.full(nlp.nx, 1.0))
    assert not sol.success


def test_library_is_cached_by_content(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MICRORAPTOR_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("MICRORAPTOR_SOLVER_PATH", "")
    nlp = stage2_nlp_fan_on()
    name, lib = library_for(nlp, solver_options(CFG.casadi_options), compile_into=tmp_path)
    assert lib.parent == tmp_path and lib.name.startswith(name)
    assert sorted(p.name for p in tmp_path.iterdir()) == [lib.name]  # no temporary left behind
    stamp = lib.stat().st_mtime_ns
    assert library_for(nlp, solver_options(CFG.casadi_options), compile_into=tmp_path)[1] == lib
    assert lib.stat().st_mtime_ns == stamp  # found, not rebuilt
    other = library_for(nlp, solver_options(dict(CFG.casadi_options, tol_pr=1e-8)), compile_into=tmp_path)[1]
    assert other != lib  # other options, other library


def test_no_compiler(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    monkeypatch.setenv("MICRORAPTOR_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("MICRORAPTOR_SOLVER_PATH", "")
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    import microraptor.codegen as cg

    monkeypatch.setattr(cg, "bundled_dir", lambda: tmp_path / "none")
    nlp = stage2_nlp_fan_on()
    with caplog.at_level(logging.WARNING):
        be = make_backend("casadi", nlp, dict(CFG.casadi_options, codegen="auto"))
    assert isinstance(be, CasadiSQPBackend)
    assert "stage2_fan_on" in caplog.text and "no-such-cc" in caplog.text
    with pytest.raises(ParameterError, match=r"stage2_fan_on.*no-such-cc"):
        make_backend("casadi", nlp, dict(CFG.casadi_options, codegen="always"))
    with pytest.raises(ParameterError, match="codegen"):
        make_backend("casadi", nlp, dict(CFG.casadi_options, codegen="sometimes"))
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("*.so"))


@pytest.mark.parametrize("fmu", ["Plant", "Scenario", "Controller", "Allocator"])
def test_every_fmu_bundles_the_compiled_libraries(built_fmus: dict[str, Path], fmu: str) -> None:
    # whichever FMU's copy of the core a process imports first serves every FMU of the process
    with zipfile.ZipFile(built_fmus[fmu]) as z:
        libs = [n for n in z.namelist() if n.startswith("resources/microraptor/_compiled/") and n.endswith(".so")]
    names = sorted(Path(n).name.rsplit("_", 1)[0] for n in libs)
    assert names == ["allocation_stage1", "allocation_stage2", "controller_cycle", "plant_step_5", "stage1_sqp_c",
                     "stage2_fan_off_sqp_c", "stage2_fan_on_sqp_c"]
    # the allocation libraries are the ones this environment would compile (same source hash)
    expected = {library_for(nlp, solver_options(CFG.casadi_options), compile_into=None)[1].name
                for nlp in (stage1_nlp(default_aero), stage2_nlp_fan_on())}
    assert expected <= {Path(n).name for n in libs}


def test_compiled_plant_step_is_bit_identical_to_the_interpreted_one() -> None:
    from microraptor.plant import Plant
    from microraptor.trim import trim

    t = trim((20.0, 0.0, 0.0), fan_on=False)
    comp, interp = Plant(codegen="always"), Plant(codegen="never")
    assert (comp._compiled(5).fn.class_name(), interp._compiled(5).fn.class_name()) == ("External", "SXFunction")
    rng = np.random.default_rng(3)
    for p in (comp, interp):
        p.state = t.state.copy()
    for _ in range(300):  # random commands inside and beyond the actuator limits, disturbance on
        u = list(np.asarray(t.commands) + rng.normal(0.0, [3, 3, 5, 0.5, 0.5, 0.3, 0.2, 0.2, 0.0]))
        d = list(rng.normal(0.0, 3.0, 3))
        comp.step(u, d, 0.01)
        interp.step(u, d, 0.01)
        assert comp.state.x == interp.state.x and comp.state.a == interp.state.a
        assert comp.outputs() == interp.outputs()


def test_plant_codegen_mode_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    from microraptor.plant import Plant

    with pytest.raises(ParameterError, match="codegen"):
        Plant(codegen="maybe")
    monkeypatch.setenv("MICRORAPTOR_CODEGEN", "never")
    assert Plant().codegen == "never"


def test_unloadable_library_is_passed_over(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                           caplog: pytest.LogCaptureFixture) -> None:
    """A library of the right name that does not load here (another platform's, damaged) is not used."""
    import microraptor.codegen as cg

    nlp = stage2_nlp_fan_on()
    opts = solver_options(dict(CFG.casadi_options, tol_du=2e-9))  # a library no other test made
    good = library_for(nlp, opts, compile_into=tmp_path / "ref")[1]
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / good.name).write_bytes(b"\x7fELF not really a library")
    monkeypatch.setenv("MICRORAPTOR_SOLVER_PATH", str(bad))
    monkeypatch.setenv("MICRORAPTOR_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(cg, "bundled_dir", lambda: tmp_path / "none")
    with caplog.at_level(logging.WARNING):
        be = CasadiCodegenBackend(nlp, opts)
    assert be.library == tmp_path / "cache" / good.name
    assert "cannot load" in caplog.text and str(bad) in caplog.text


def test_reused_factorizations_change_no_bit(tmp_path: Path) -> None:
    """qrqp keeps the factors of an unchanged active set (the patch of ``patched_solvers``): along a
    warm-started chain of stage-2 problems its answers, multipliers and iteration counts are the
    unpatched solver's, bit for bit."""
    import casadi as ca

    from microraptor.allocation.backends import casadi_codegen
    from microraptor.codegen import compile_c, generate_c, load
    from microraptor.params import default_params

    nlp = stage2_nlp_fan_on()
    solver = ca.nlpsol("reuse_check", "sqpmethod", {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g},
                       solver_options(CFG.casadi_options))
    plain = generate_c(solver)
    reused = casadi_codegen._reuse_factorizations(plain)
    assert reused.count("fact_valid") > plain.count("fact_valid")
    fns = []
    for name, src in (("plain", plain), ("reused", reused)):
        compile_c(src, tmp_path / f"{name}.so")
        fns.append(load("reuse_check", tmp_path / f"{name}.so"))
    p = np.zeros(nlp.np)
    p[5:9] = (-1.0, 1.0, -1.0, 1.0)
    p[9:18] = (1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 100.0, 500.0, 1.0)
    p[18:] = list(default_params().to_flat().values())
    lbx = np.array([0.0, 0.0, 0.0, -1.6, -1.6, -0.5] + [0.0] * (nlp.nx - 6))
    ubx = np.array([25.0, 25.0, 40.0, 0.3, 0.3, 0.5] + [math.inf] * (nlp.nx - 6))
    warm = [{"x0": np.array([5.0, 5.0, 10.0, -0.5, -0.5, 0.0] + [0.0] * (nlp.nx - 6))} for _ in fns]
    for k in range(40):  # a demand that sweeps into and out of the box: the active set changes
        p[:5] = (6.0 + 8.0 * math.sin(0.2 * k), 0.8 * math.cos(0.3 * k), -30.0 - 12.0 * math.sin(0.15 * k),
                 0.1 * math.sin(0.5 * k), 0.05)
        outs = [{n: np.asarray(v).ravel() for n, v in fn(p=p, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg,
                                                          **w).items()} for fn, w in zip(fns, warm, strict=True)]
        for n in outs[0]:
            assert np.array_equal(outs[0][n], outs[1][n]), (k, n)
        warm = [{"x0": o["x"], "lam_x0": o["lam_x"], "lam_g0": o["lam_g"]} for o in outs]
