"""Pure-core plant tests: physics balances, invariants, limits and convergence."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from microraptor import frames
from microraptor.aero import FullEnvelopeAero, mix_surfaces, unmix_surfaces
from microraptor.ops import MATH
from microraptor.params import default_params
from microraptor.plant import (
    NA,
    OUTPUT_NAMES,
    Plant,
    PlantState,
    actuator_update,
    body_wrench,
    outputs,
)
from microraptor.propulsion import effector_wrench, effector_wrench_fan_off
from microraptor.trim import trim

VP = default_params()
G = VP.environment.g
MG = VP.mass.m * G
DEG = math.pi / 180

FREE_FALL_TOL = 1e-9  # m; RK4 integrates a quadratic exactly
SPIN_REL_TOL = 1e-9  # relative drift of |H| and T over 10 s
LIMIT_TOL = 1e-12  # rad, N: limits hold by construction


class NoAero:
    """Aerodynamics switched off (the model is swappable)."""

    def forces(self, V, alpha, beta, ops=None):
        return 0.0, 0.0, 0.0

    def airframe_moments(self, V, alpha, beta, p, q, r, ops=None):
        return 0.0, 0.0, 0.0

    def surface_moments(self, V, da, de, ops=None):
        return 0.0, 0.0, 0.0

    def surface_gains(self, V):
        return 0.0, 0.0, 0.0


def _state(v=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0), a=None) -> PlantState:
    return PlantState([0.0, 0.0, 0.0, *v, *frames.euler_to_quat(*euler), *w], list(a or [0.0] * NA))


ZERO_CMD = [0.0] * 8 + [0.0]


@pytest.mark.parametrize("backend", ["casadi", "math"])
def test_free_fall_matches_half_g_t_squared(backend):
    plant = Plant(backend=backend, aero_factory=lambda vp: NoAero(), state=_state())
    t = 0.0
    for _ in range(300):
        plant.step(ZERO_CMD, (0, 0, 0), 0.01)
        t += 0.01
    z, vz = plant.state.x[2], plant.state.x[5]
    assert z == pytest.approx(0.5 * G * t * t, abs=FREE_FALL_TOL)
    assert vz == pytest.approx(G * t, abs=FREE_FALL_TOL)
    assert plant.state.x[0] == plant.state.x[1] == 0.0


def _momentum_energy(plant: Plant) -> tuple[np.ndarray, float]:
    x = plant.state.x
    w = np.array(x[10:13])
    inertia = np.array(VP.inertia)
    L_gb = np.array(frames.quat_to_dcm(x[6:10]))
    return L_gb @ inertia @ w, 0.5 * float(w @ inertia @ w)


@pytest.mark.parametrize("backend", ["casadi", "math"])
def test_torque_free_spin_conserves_momentum_and_energy(backend):
    # A tumbling body (all three axes, with the Ixz product) far from any symmetry.
    plant = Plant(backend=backend, aero_factory=lambda vp: NoAero(),
                  state=_state(euler=(0.3, -0.2, 1.0), w=(1.2, -0.4, 0.7)), h_max=0.001)
    H0, T0 = _momentum_energy(plant)
    for _ in range(1000):
        plant.step(ZERO_CMD, (0, 0, 0), 0.01)
    H1, T1 = _momentum_energy(plant)
    assert np.linalg.norm(H1 - H0) / np.linalg.norm(H0) < SPIN_REL_TOL
    assert abs(T1 - T0) / T0 < SPIN_REL_TOL
    q = plant.state.x[6:10]
    assert math.fsum(v * v for v in q) == pytest.approx(1.0, abs=1e-12)


def test_hover_table_state_balances_weight_and_pitch():
    # Strategy-1 table row at t = 193.3 s (paper Table 2), docs/readings.md C1/C2.
    Tx, Ty, Tz, l_T, m_T, n_T = effector_wrench(12.31, 12.22, 24.39, -81.75 * DEG, -89.31 * DEG,
                                                0.28 * DEG, VP.geometry)
    assert -Tz == pytest.approx(MG, abs=1.5)
    fan_moment = 24.39 * VP.geometry.d_xf
    assert abs(m_T) < 0.01 * fan_moment  # pitch balance within 1 % of either arm's moment
    assert abs(Ty) < 0.2 and abs(l_T) < 0.05


def test_level_cruise_lift_and_drag():
    # docs/readings.md C4/C5: 26.9 m/s, alpha about 0: lift about m g, drag 10.5-12.5 N.
    tr = trim((26.9, 0.0, 0.0), fan_on=False)
    out = dict(zip(OUTPUT_NAMES, __import__("microraptor.plant", fromlist=["outputs"]).outputs(
        tr.state.x, tr.state.a), strict=False))
    assert abs(out["alpha"]) < 0.5 * DEG
    aero = FullEnvelopeAero(VP.aero, VP.geometry, VP.environment)
    D, C, L = aero.forces(26.9, out["alpha"], 0.0)
    assert L == pytest.approx(49.0, rel=0.03)
    assert 10.5 <= D <= 12.5
    assert 4.0 <= L / D <= 4.7
    # ... and the trim is a real equilibrium of the full model.
    F, M = body_wrench(tr.state.x, tr.state.a, (0, 0, 0), VP, aero)
    Fn = frames.matvec(frames.quat_to_dcm(tr.state.x[6:10]), F)
    assert np.allclose([Fn[0], Fn[1], Fn[2] + MG, *M], 0.0, atol=1e-6)


def test_eq14_hand_computed_case():
    # Nozzles straight down, no fan: pure lift at the rear, nose-down moment.
    geo = VP.geometry
    Tx, Ty, Tz, l_T, m_T, n_T = effector_wrench(10.0, 6.0, 0.0, -90 * DEG, -90 * DEG, 0.0, geo)
    assert (Tx, Ty) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert Tz == pytest.approx(-16.0)
    assert l_T == pytest.approx((10.0 - 6.0) * geo.d_yt)  # stronger left engine rolls right
    assert m_T == pytest.approx(-16.0 * geo.d_xt)  # rear lift pitches the nose down
    assert n_T == pytest.approx(0.0, abs=1e-12)
    # Fan alone with vane at +90 deg would push +y at the nose: yaw right.
    _, Ty, _, _, _, n_T = effector_wrench(0.0, 0.0, 4.0, 0.0, 0.0, 90 * DEG, geo)
    assert Ty == pytest.approx(4.0) and n_T == pytest.approx(4.0 * geo.d_xf)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-100.0, 100.0), min_size=6, max_size=6))
def test_eq14_is_r_cross_f_and_eq15_is_eq14_with_fan_off(v):
    geo = VP.geometry
    T_L, T_R, T_F = abs(v[0]), abs(v[1]), abs(v[2])
    dL, dR, dF = v[3] / 50, v[4] / 50, v[5] / 50
    w = np.array(effector_wrench(T_L, T_R, T_F, dL, dR, dF, geo))
    # Second implementation: forces at their positions, moments as r x F.
    pos = [np.array([-geo.d_xt, -geo.d_yt, 0.0]), np.array([-geo.d_xt, geo.d_yt, 0.0]),
           np.array([geo.d_xf, 0.0, 0.0])]
    F = [T_L * np.array([math.cos(dL), 0, math.sin(dL)]), T_R * np.array([math.cos(dR), 0, math.sin(dR)]),
         T_F * np.array([0, math.sin(dF), -math.cos(dF)])]
    force = sum(F)
    moment = sum(np.cross(r, f) for r, f in zip(pos, F, strict=False))
    np.testing.assert_allclose(w, np.concatenate([force, moment]), atol=1e-9)
    off = np.array(effector_wrench_fan_off(T_L, T_R, dL, dR, geo))
    np.testing.assert_allclose(off, effector_wrench(T_L, T_R, 0.0, dL, dR, dF, geo), atol=1e-9)


def test_surface_mixing_round_trip():
    for da, de in [(0.1, -0.05), (-0.2, 0.2), (0.0, 0.0)]:
        assert unmix_surfaces(*mix_surfaces(da, de)) == pytest.approx((da, de))


_cmd = st.tuples(
    st.floats(-50, 80), st.floats(-50, 80), st.floats(-50, 80),
    st.floats(-4, 4), st.floats(-4, 4), st.floats(-4, 4), st.floats(-2, 2), st.floats(-2, 2),
    st.sampled_from([0.0, 1.0]),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(_cmd, min_size=1, max_size=40), st.sampled_from([0.001, 0.002, 0.01]))
def test_actuator_rate_and_position_limits_hold(cmds, h):
    e, f, s = VP.engines, VP.fan, VP.surfaces
    a = [0.0] * NA
    for u in cmds:
        b = actuator_update(a, list(u), h, VP)
        assert all(math.isfinite(v) for v in b)
        assert e.T_min - LIMIT_TOL <= b[0] <= e.T_max + LIMIT_TOL
        assert e.T_min - LIMIT_TOL <= b[1] <= e.T_max + LIMIT_TOL
        assert -LIMIT_TOL <= b[2] <= f.T_max + LIMIT_TOL
        for i in (3, 4):
            assert e.delta_min - LIMIT_TOL <= b[i] <= e.delta_max + LIMIT_TOL
            assert abs(b[i] - a[i]) <= e.delta_rate * h + LIMIT_TOL
        assert abs(b[5]) <= f.vane_max + LIMIT_TOL
        assert abs(b[5] - a[5]) <= f.vane_rate * h + LIMIT_TOL
        for i in range(6, 10):
            assert abs(b[i]) <= s.delta_max + LIMIT_TOL
            assert abs(b[i] - a[i]) <= s.rate * h + LIMIT_TOL
        a = b


def test_casadi_step_honours_limits_like_the_reference():
    # The compiled path clamps exactly as the float reference does.
    rng = np.random.default_rng(7)
    fast, ref = Plant(), Plant(backend="math")
    for p in (fast, ref):
        p.state = _state(v=(15.0, 0.0, 0.0))
    for _ in range(50):
        u = list(rng.uniform([-10, -10, -10, -3, -3, -3, -1, -1, 0], [40, 40, 50, 3, 3, 3, 1, 1, 1]))
        u[8] = float(round(u[8]))
        fast.step(u, (0, 0, 0), 0.01)
        ref.step(u, (0, 0, 0), 0.01)
    np.testing.assert_allclose(fast.state.a, ref.state.a, atol=1e-12)
    np.testing.assert_allclose(fast.state.x, ref.state.x, rtol=1e-9, atol=1e-9)


def _manoeuvre(h_max: float) -> np.ndarray:
    """10 s open loop from the 20 m/s trim with stepped nozzle, thrust and surface inputs."""
    tr = trim((20.0, 0.0, 0.0), fan_on=False)
    plant = Plant(h_max=h_max, state=tr.state.copy())
    base = list(tr.commands)
    for k in range(1000):
        u = list(base)
        if 100 <= k < 300:
            u[0] += 1.0
            u[3] -= 0.1
            u[6] += 0.004
        if 500 <= k < 600:
            u[7] -= 0.005
        plant.step(u, (1.0, -0.5, 0.3), 0.01)
    return np.array(plant.state.x)


SUBSTEP_POS_TOL = 2e-4  # m, after 10 s of an open-loop (unstable, tumbling) flight
SUBSTEP_VEL_TOL = 1e-4  # m/s
SUBSTEP_ANG_TOL = 1e-5  # quaternion components and rad/s
MIN_CONVERGENCE_RATIO = 4.0  # halving h must shrink the change at least 4x (second order or better)


def test_halving_the_substep_changes_a_10s_run_by_less_than_tolerance():
    coarse, a, b = _manoeuvre(0.004), _manoeuvre(0.002), _manoeuvre(0.001)
    assert np.max(np.abs(a[0:3] - b[0:3])) < SUBSTEP_POS_TOL
    assert np.max(np.abs(a[3:6] - b[3:6])) < SUBSTEP_VEL_TOL
    assert np.max(np.abs(a[6:13] - b[6:13])) < SUBSTEP_ANG_TOL
    assert np.max(np.abs(coarse - a)) > MIN_CONVERGENCE_RATIO * np.max(np.abs(a - b))
    # ... and the run did manoeuvre (the comparison is not between two resting states).
    assert np.linalg.norm(a[3:6] - [20.0, 0.0, 0.0]) > 1.0


def test_plant_rejects_bad_step_and_parameters():
    from microraptor.errors import InputError, ParameterError

    with pytest.raises(InputError, match="dt"):
        Plant().step(ZERO_CMD, (0, 0, 0), float("nan"))
    with pytest.raises(ParameterError, match="mass.m"):
        VP.replace({"mass.m": -1.0})
    with pytest.raises(ParameterError, match="unknown vehicle parameter 'mass.q'"):
        VP.replace({"mass.q": 1.0})
    with pytest.raises(ParameterError, match="h_max"):
        Plant(h_max=0.0)


def test_wind_angles_cover_the_sphere_and_hover():
    assert frames.wind_angles(0.0, 0.0, 0.0) == (0.0, 0.0, 0.0)
    V, a, b = frames.wind_angles(-1.0, 0.0, -1e-9)  # flying backwards
    assert abs(abs(a) - math.pi) < 1e-6 and b == 0.0
    V, a, b = frames.wind_angles(0.0, 0.0, 5.0)  # falling flat: alpha = 90 deg
    assert a == pytest.approx(math.pi / 2) and V == pytest.approx(5.0)


def test_bank_angle_consistent_with_frames():
    rng = np.random.default_rng(3)
    for _ in range(50):
        alpha, beta, mu = rng.uniform(-1.2, 1.2), rng.uniform(-0.6, 0.6), rng.uniform(-1.5, 1.5)
        gamma, chi = rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
        L_bg = frames.matmul(frames.L_ba(alpha, beta), frames.matmul(frames.L_ak(mu), frames.L_kg(gamma, chi)))
        L_gb = frames.transpose(L_bg)
        v_ned = frames.matvec(frames.transpose(frames.L_kg(gamma, chi)), (10.0, 0.0, 0.0))
        u, v, w = frames.matvec(L_bg, v_ned)
        V, a2, b2 = frames.wind_angles(u, v, w)
        _, g2, c2 = frames.path_angles(*v_ned)
        assert (a2, b2, g2) == pytest.approx((alpha, beta, gamma), abs=1e-9)
        assert frames.bank_angle(L_gb, a2, b2, g2, c2) == pytest.approx(mu, abs=1e-9)


def test_substeps_are_the_fewest_within_h_max() -> None:
    """``nsub(dt)`` substeps of ``dt / nsub <= h_max``: a period that is a whole number of h_max takes
    exactly that many (its quotient a little off an integer in floating point makes no extra one)."""
    p = Plant(h_max=0.002)
    assert [p.nsub(dt) for dt in (0.01, 0.002, 0.0021, 1e-4, 0.006)] == [5, 1, 2, 1, 3]
    for dt in np.linspace(1e-4, 0.05, 97):
        n = p.nsub(float(dt))
        assert dt / n <= 0.002 * (1 + 1e-9) and (n == 1 or dt / (n - 1) > 0.002)


def outputs_of(x: list[float], a: list[float]) -> list[float]:
    return [float(v) for v in outputs(x, a, MATH)]


@pytest.mark.parametrize("backend", ["casadi", "math"])
def test_outputs_follow_a_state_set_from_outside(backend: str) -> None:
    """A host may set the state between steps (an FMU's start values, fmi2SetFMUstate): the outputs are
    those of the state now held, not of the last step's."""
    tr = trim((20.0, 0.0, 0.0), fan_on=False)
    plant = Plant(backend=backend, state=tr.state.copy())
    plant.step(list(tr.commands), (0.0, 0.0, 0.0), 0.01)
    names = list(OUTPUT_NAMES)
    before = plant.output_dict()
    x = list(plant.state.x)
    x[0] += 5.0  # 5 m further north: a state that sorts after the last one
    plant.state.x = x
    moved = plant.output_dict()
    changed = [n for n in names if moved[n] != before[n]]
    assert changed and all(moved[n] == pytest.approx(v) for n, v in zip(names, outputs_of(x, plant.state.a),
                                                                            strict=True))
    plant.step(list(tr.commands), (0.0, 0.0, 0.0), 0.01)
    stepped = plant.output_dict()
    a = list(plant.state.a)
    a[0] -= 1.0  # the left engine 1 N weaker: an actuator state that sorts before the last one
    plant.state.a = a
    assert plant.output_dict() != stepped
    assert list(plant.output_dict().values()) == pytest.approx(outputs_of(plant.state.x, a))


@pytest.mark.parametrize("backend", ["casadi", "math"])
def test_the_attitude_quaternion_stays_unit_in_a_fast_tumble(backend: str) -> None:
    """Each substep renormalises all four quaternion components: RK4 alone lets |q| drift by about
    (omega h)^5 a step, some 1e-9 at 10 rad/s; renormalised, |q| = 1 to round-off."""
    plant = Plant(backend=backend, aero_factory=lambda vp: NoAero(), state=_state(w=(10.0, -7.0, 5.0)))
    for _ in range(100):
        plant.step(ZERO_CMD, (0.0, 0.0, 0.0), 0.01)
    q = plant.state.x[6:10]
    assert abs(math.sqrt(sum(v * v for v in q)) - 1.0) < 1e-14


def test_a_custom_aerodynamic_model_is_never_run_from_the_compiled_default(monkeypatch: pytest.MonkeyPatch) -> None:
    """The generated C of the plant step holds the default aerodynamics: a plant with another model
    evaluates its own expressions (codegen "never"), whatever codegen mode it was given."""
    import microraptor.plant as plant_module

    asked: list[str] = []

    def record(mode, what, build):  # noqa: ANN001, ANN202
        asked.append(mode)
        return None  # as if no compiler: the interpreted step is built

    monkeypatch.setattr(plant_module._codegen, "compiled_or_none", record)
    monkeypatch.setattr(plant_module, "_STEP_CACHE", {})
    Plant(codegen="auto", aero_factory=lambda vp: NoAero()).step(ZERO_CMD, (0.0, 0.0, 0.0), 0.01)
    Plant(codegen="auto").step(ZERO_CMD, (0.0, 0.0, 0.0), 0.01)
    assert asked == ["never", "auto"]


@pytest.mark.parametrize("fan_on", [False, True])
def test_every_trim_lies_within_the_limits_of_attitude_and_effectors(fan_on):
    """The polish solves for theta, T and delta_e without their bounds: what it returns must keep them."""
    vp = default_params()
    e, f, s = vp.engines, vp.fan, vp.surfaces
    for speed in (0.0, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0):
        tr = trim((speed, 0.0, 0.0), params=vp, fan_on=fan_on)
        T, _, T_F, delta, _, _, _, de, _ = tr.commands
        assert abs(tr.theta) <= math.pi / 2 and e.T_min <= T <= e.T_max, speed
        assert e.delta_min <= delta <= e.delta_max and abs(de) <= s.channel_max, speed
        assert (f.T_idle <= T_F <= f.T_max) if fan_on else T_F == 0.0, speed


def test_a_trim_beyond_the_engines_limit_is_refused():
    # 0.5 N of engine thrust cannot hold 20 m/s against drag: Newton's answer is -28 N, refused
    from microraptor.errors import MicroraptorError

    vp = default_params().replace({"engines.T_max": 0.5, "engines.T_min": 0.0})
    with pytest.raises(MicroraptorError, match=r"no trim found at v_ned = \(20, 0, 0\) m/s within the limits"):
        trim((20.0, 0.0, 0.0), params=vp, fan_on=False)
