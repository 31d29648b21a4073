"""NDI controller: each loop in isolation, the inversions, the low-speed robustness."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from microraptor import frames
from microraptor.aero import FullEnvelopeAero
from microraptor.errors import InputError, ParameterError
from microraptor.ndi import (
    FlightState,
    NDIController,
    ReferenceState,
    attitude_error,
    moment_demand,
    path_frame,
    path_rates,
    position_loop,
    rate_loop,
    rotation_vector,
    translational_dynamics,
)
from microraptor.ndi_config import default_config
from microraptor.params import default_params
from microraptor.plant import outputs as plant_outputs
from microraptor.plant import rigid_body_derivative

TAU_REL_TOL = 0.10        # issue 3: measured time constant within 10 % of 1/K
INVERSION_TOL = 1e-10     # Eq. 4 inverted then applied: rad/s^2
SEPARATION = (3.0, 5.0)   # docs/readings.md: factor 3-5 between successive loops
ONE_OVER_E = math.exp(-1.0)
RATE_STEP = 0.05          # rad/s, small: the linearised loop

VP = default_params()
AERO = FullEnvelopeAero(VP.aero, VP.geometry, VP.environment)
CFG = default_config()
DT = CFG.timing.dt


def _crossing_time(t: np.ndarray, frac_remaining: np.ndarray) -> float:
    """First time (linear interpolation) at which the remaining error fraction falls to 1/e."""
    i = int(np.argmax(frac_remaining <= ONE_OVER_E))
    assert i > 0, "response never reached 1 - 1/e of the step"
    f0, f1 = frac_remaining[i - 1], frac_remaining[i]
    return float(t[i - 1] + (f0 - ONE_OVER_E) / (f0 - f1) * (t[i] - t[i - 1]))


def _rk4(f, x, h):
    k1 = f(x)
    k2 = f([a + 0.5 * h * b for a, b in zip(x, k1, strict=True)])
    k3 = f([a + 0.5 * h * b for a, b in zip(x, k2, strict=True)])
    k4 = f([a + h * b for a, b in zip(x, k3, strict=True)])
    return [a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]


def _state(x: list[float]) -> FlightState:
    return FlightState(*plant_outputs(x, [0.0] * 10)[:18])


# ----------------------------------------------------------------------------- gains
def test_default_gains_respect_loop_separation():
    tc = CFG.time_constants()
    order = ("rate", "attitude", "velocity", "position")
    for inner, outer in zip(order, order[1:], strict=False):
        for a in range(3):
            ratio = tc[outer][a] / tc[inner][a]
            assert SEPARATION[0] <= ratio <= SEPARATION[1], (inner, outer, ratio)
    # the bands of docs/readings.md (1/s)
    bands = {"rate": (8, 10), "attitude": (2.5, 3), "velocity": (0.6, 1.0), "position": (0.15, 0.25)}
    for loop, (lo, hi) in bands.items():
        for tau in tc[loop]:
            assert lo <= 1 / tau <= hi, loop


def test_config_rejects_bad_values():
    with pytest.raises(ParameterError):
        CFG.replace({"rate.K_x": 1.0})
    with pytest.raises(ParameterError):
        CFG.replace({"rate.K_p": -1.0})
    with pytest.raises(ParameterError):
        CFG.replace({"attitude.K_y": float("nan")})
    assert CFG.replace({"rate.K_q": 9.0}).rate.K_q == 9.0


# ----------------------------------------------------------------------------- loop 1
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_position_loop_time_constant(axis):
    """Loop 1 alone (ideal velocity tracking, p' = v_c): step in the reference position.  A gain of its
    own on each axis, so an axis that used another's gain would show."""
    g = replace(CFG.position, K_x=0.15, K_y=0.2, K_z=0.3)
    K = (g.K_x, g.K_y, g.K_z)[axis]
    step = 2.0
    ref_pos = [10.0, -5.0, -40.0]
    p = list(ref_pos)
    ref_pos[axis] += step
    ref = ReferenceState(tuple(ref_pos), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    n = int(4 / K / DT)
    rem = np.empty(n)
    for k in range(n):
        v_c, _ = position_loop(ref, p, (0, 0, 0), g)
        p = [p[i] + DT * v_c[i] for i in range(3)]
        rem[k] = (ref_pos[axis] - p[axis]) / step
    tau = _crossing_time(DT * np.arange(1, n + 1), rem)
    assert tau == pytest.approx(1 / K, rel=TAU_REL_TOL)


# ----------------------------------------------------------------------------- loop 2
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_velocity_loop_time_constant(axis):
    """Loop 2 alone (ideal force generation, v' = a_des): step in the velocity command along a
    flight-path axis (0 speed, 1 cross track, 2 normal) in a climbing turn; a gain of its own on each."""
    g = replace(CFG.velocity, K_V=0.6, K_chi=0.8, K_gamma=1.0)
    K = (g.K_V, g.K_chi, g.K_gamma)[axis]
    V0, gam0, chi0 = 15.0, 0.2, 0.6
    Lkg = frames.L_kg(gam0, chi0)
    v = list(frames.matvec(frames.transpose(Lkg), (V0, 0.0, 0.0)))
    e_k = [0.0, 0.0, 0.0]
    e_k[axis] = 0.3
    dv = frames.matvec(frames.transpose(Lkg), e_k)
    v_c = [v[i] + dv[i] for i in range(3)]
    n = int(4 / K / DT)
    rem = np.empty(n)
    for k in range(n):
        _, gam, chi = frames.path_angles(*v)
        a = translational_dynamics(v_c, (0.0, 0.0, 0.0), v, gam, chi, g)
        v = [v[i] + DT * a[i] for i in range(3)]
        rem[k] = sum((v_c[i] - v[i]) * dv[i] for i in range(3)) / 0.09
    tau = _crossing_time(DT * np.arange(1, n + 1), rem)
    assert tau == pytest.approx(1 / K, rel=TAU_REL_TOL)


def test_eq2_left_hand_side_matches_acceleration():
    """[Vdot, V chidot cos(gamma), -V gammadot] = L_kg a_des whenever V cos(gamma) >= V_min."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        V = rng.uniform(CFG.low_speed.V_min / 0.8, 40.0)
        gam, chi = rng.uniform(-0.6, 0.6), rng.uniform(-3, 3)
        a = tuple(rng.normal(0, 3, 3))
        Vd, chid, gamd = path_rates(a, V, gam, chi, CFG.low_speed.V_min)
        lhs = (Vd, V * chid * math.cos(gam), -V * gamd)
        np.testing.assert_allclose(lhs, frames.matvec(frames.L_kg(gam, chi), a), atol=1e-12)


# ----------------------------------------------------------------------------- loop 3
def _attitude_step(d_alpha: float, d_beta: float, d_mu: float, cfg=None) -> tuple[float, np.ndarray]:
    """Loop 3 alone (ideal rate tracking, w = w_c): error decay after a wind-angle command step."""
    cfg = cfg if cfg is not None else CFG.replace({"attitude.rate_ff": 0.0})
    ctrl = NDIController(cfg)
    V0, gam0, chi0 = 15.0, 0.1, 0.3
    Lgk = frames.transpose(frames.L_kg(gam0, chi0))
    vel = frames.matvec(Lgk, (V0, 0.0, 0.0))
    q = frames.euler_to_quat(*frames.dcm_to_euler(frames.transpose(frames.L_kg(gam0, chi0))))
    x = [0.0, 0.0, -50.0, *vel, *q, 0.0, 0.0, 0.0]
    n = int(4 / cfg.attitude.K_x / DT)
    err = np.empty(n)
    e0 = None
    for k in range(n):
        s = _state(x)
        inner = ctrl.step_inner(s, d_alpha, d_beta, d_mu)
        e = math.sqrt(sum(c * c for c in inner.att_err))
        e0 = e if e0 is None else e0
        x[10:13] = [inner.p_c, inner.q_c, inner.r_c]

        def f(xs):
            return rigid_body_derivative(xs, (0.0, 0.0, -VP.mass.m * VP.environment.g), (0.0, 0.0, 0.0), VP)

        # hold the rates exactly (ideal inner loop): integrate the kinematics only
        for _ in range(2):
            xn = _rk4(f, x, DT / 2)
            x[6:10] = [c / math.sqrt(sum(d * d for d in xn[6:10])) for c in xn[6:10]]
        err[k] = e / e0
    return _crossing_time(DT * np.arange(n), err), err


@pytest.mark.parametrize("step", [(0.05, 0.0, 0.0), (0.0, 0.05, 0.0), (0.0, 0.0, 0.05)],
                         ids=["alpha", "beta", "mu"])
def test_attitude_loop_time_constant(step):
    tau, err = _attitude_step(*step)
    assert tau == pytest.approx(1 / CFG.attitude.K_x, rel=TAU_REL_TOL)
    assert err[-1] < 0.05  # converges to the commanded attitude


def test_attitude_error_is_rotation_vector():
    """rotation_vector agrees with an independent implementation (scipy) up to large angles."""
    rng = np.random.default_rng(7)
    for _ in range(100):
        rv = rng.normal(size=3)
        rv *= rng.uniform(0.0, 3.0) / np.linalg.norm(rv)
        # passive matrix of the active rotation rv: M = R(rv)^T
        M = tuple(tuple(r) for r in Rotation.from_rotvec(rv).as_matrix().T)
        np.testing.assert_allclose(rotation_vector(M), rv, atol=1e-9)
    L = frames.euler_to_dcm(0.1, 0.2, 0.3)
    assert np.allclose(attitude_error(L, L), 0.0)


def test_rate_feedforward_removes_ramp_lag():
    """With the commanded-attitude feed-forward, a wind-angle ramp is tracked without lag."""
    rate = 0.2  # rad/s of mu_c
    for ff, expect_lag in ((0.0, rate / CFG.attitude.K_x), (1.0, 0.0)):
        cfg = CFG.replace({"attitude.rate_ff": ff})
        ctrl = NDIController(cfg)
        V0 = 15.0
        x = [0.0, 0.0, -50.0, V0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        for k in range(300):
            s = _state(x)
            inner = ctrl.step_inner(s, 0.0, 0.0, rate * k * DT)
            x[10:13] = [inner.p_c, inner.q_c, inner.r_c]
            xn = _rk4(lambda xs: rigid_body_derivative(xs, (0, 0, -VP.mass.m * VP.environment.g),
                                                       (0, 0, 0), VP), x, DT)
            x[6:10] = [c / math.sqrt(sum(d * d for d in xn[6:10])) for c in xn[6:10]]
        assert inner.att_err[0] == pytest.approx(expect_lag, abs=0.1 * rate / CFG.attitude.K_x)


# ----------------------------------------------------------------------------- loop 4
def _rate_state(V=20.0, alpha=0.08, beta=0.03, w=(0.0, 0.0, 0.0)):
    vel = (V * math.cos(alpha) * math.cos(beta), V * math.sin(beta), V * math.sin(alpha) * math.cos(beta))
    return [0.0, 0.0, -50.0, *vel, 1.0, 0.0, 0.0, 0.0, *w]


def test_eq4_inversion_is_exact():
    """The Eq. 4 moment demand plus the airframe moments, applied to the rigid body, gives pdot_des."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        x = _rate_state(rng.uniform(0, 30), rng.uniform(-1.5, 1.5), rng.uniform(-0.5, 0.5),
                        tuple(rng.normal(0, 1, 3)))
        s = _state(x)
        pdot = tuple(rng.normal(0, 2, 3))
        M_c = moment_demand(pdot, (s.p, s.q, s.r), s.V, s.alpha, s.beta, VP, AERO)
        M_A = AERO.airframe_moments(s.V, s.alpha, s.beta, s.p, s.q, s.r)
        dx = rigid_body_derivative(x, (0, 0, 0), [M_c[i] + M_A[i] for i in range(3)], VP)
        np.testing.assert_allclose(dx[10:13], pdot, atol=INVERSION_TOL)


def _rate_step_tau(axis: int, zoh: float, V: float) -> tuple[float, list[float], list[float]]:
    g = CFG.rate
    K = (g.K_p, g.K_q, g.K_r)[axis]
    x = _rate_state(V=V)
    w0 = list(x[10:13])
    w_c = list(w0)
    w_c[axis] += RATE_STEP
    ctrl = NDIController(CFG.replace({"rate.zoh_comp": zoh}))
    n = int(4 / K / DT)
    rem = np.empty(n)
    for k in range(n):
        s = _state(x)
        _, M_c = ctrl.rate_dynamics(s, w_c)

        def f(xs, M_c=M_c):
            ss = _state(xs)
            M_A = AERO.airframe_moments(ss.V, ss.alpha, ss.beta, ss.p, ss.q, ss.r)
            L_gb = frames.quat_to_dcm(xs[6:10])
            F = frames.matvec(frames.transpose(L_gb), (0.0, 0.0, -VP.mass.m * VP.environment.g))
            return rigid_body_derivative(xs, F, [M_c[i] + M_A[i] for i in range(3)], VP)

        for _ in range(4):
            x = _rk4(f, x, DT / 4)
        rem[k] = (w_c[axis] - x[10 + axis]) / RATE_STEP
    return _crossing_time(DT * np.arange(1, n + 1), rem), w0, x[10:13]


@pytest.mark.parametrize("V", [0.0, 20.0, 31.0])
@pytest.mark.parametrize("axis", [0, 1, 2], ids=["p", "q", "r"])
def test_rate_loop_time_constant(axis, V):
    """Loop 4 alone on the full rigid body (aero moments from hover to cruise, linearised about
    straight flight at alpha = 4.6 deg, beta = 1.7 deg): step in one body-rate command at 100 Hz
    with a zero-order hold.  (The gyroscopic term is checked by the exact-inversion test.)"""
    tau, w0, w = _rate_step_tau(axis, 1.0, V)
    K = (CFG.rate.K_p, CFG.rate.K_q, CFG.rate.K_r)[axis]
    assert tau == pytest.approx(1 / K, rel=TAU_REL_TOL)
    for other in {0, 1, 2} - {axis}:  # decoupled: the other rates stay within 10 % of the step
        assert w[other] == pytest.approx(w0[other], abs=0.1 * RATE_STEP)


def test_eq3_uses_each_axis_own_gain() -> None:
    g = replace(CFG.rate, K_p=7.0, K_q=10.0, K_r=13.0)
    assert rate_loop((0.3, -0.2, 0.1), (0.1, 0.1, 0.1), g) == pytest.approx((7.0 * 0.2, 10.0 * -0.3, 0.0))


def test_rate_loop_needs_the_hold_correction_in_roll():
    """Without the sampled-data correction the fast airframe roll damping stretches the roll loop."""
    tau_off, _, _ = _rate_step_tau(0, 0.0, 31.0)
    tau_on, _, _ = _rate_step_tau(0, 1.0, 31.0)
    target = 1 / CFG.rate.K_p
    assert tau_off > target * (1 + 0.5 * TAU_REL_TOL)
    assert abs(tau_on - target) < 0.5 * abs(tau_off - target)


# ----------------------------------------------------------------------------- low speed, inputs
def test_low_speed_outputs_are_finite():
    """V = 0, V below V_min, vertical flight, alpha = 90 deg: every output finite and bounded."""
    ctrl = NDIController()
    ref = ReferenceState((0.0, 0.0, -20.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    cases = [
        dict(V=0.0, gamma=0.0, chi=0.0, alpha=0.0, vel=(0, 0, 0)),
        dict(V=0.3, gamma=-math.pi / 2, chi=0.0, alpha=math.pi / 2, vel=(0, 0, 0.3)),
        dict(V=2.0, gamma=math.pi / 2, chi=1.0, alpha=math.pi / 2, vel=(0, 0, -2.0)),
        dict(V=1e-9, gamma=0.3, chi=-2.0, alpha=-math.pi, vel=(1e-9, 0, 0)),
    ]
    for c in cases:
        s = FlightState(1.0, 2.0, -19.0, *c["vel"], c["V"], c["gamma"], c["chi"], c["alpha"], 0.1, 0.2,
                        0.0, 1.4, 0.3, 0.1, -0.1, 0.2)
        outer, inner = ctrl.step(ref, s, math.pi / 2, 0.0, 0.0)
        vals = [outer.Vdot_des, outer.chidot_des, outer.gammadot_des, *outer.a_des, inner.p_c, inner.q_c,
                inner.r_c, inner.l_c, inner.m_c, inner.n_c]
        assert all(math.isfinite(v) for v in vals), c
        assert abs(outer.chidot_des) < 1e3 and abs(outer.gammadot_des) < 1e3
        assert max(abs(inner.p_c), abs(inner.q_c), abs(inner.r_c)) <= CFG.attitude.omega_max + 1e-12


def test_path_frame_falls_back_to_heading_continuously():
    # gamma blends on the speed V (V_heading band), chi on the horizontal speed V cos(gamma) (V_course band)
    ls = CFG.low_speed
    assert ls.V_course_lo >= ls.V_heading_hi  # the course band is the wider, slower one
    psi, gam, chi = 0.4, 0.3, 1.2
    V_full = ls.V_course_hi / math.cos(gam)
    assert path_frame(V_full, gam, chi, psi, ls) == pytest.approx((gam, chi), abs=1e-12)
    assert path_frame(0.0, gam, chi, psi, ls) == (0.0, psi)
    eps = 1e-9
    assert path_frame(V_full - eps, gam, chi, psi, ls) == pytest.approx((gam, chi), abs=1e-6)
    # halfway through the course band: gamma measured, chi halfway to psi
    V_mid = 0.5 * (ls.V_course_lo + ls.V_course_hi) / math.cos(gam)
    assert path_frame(V_mid, gam, chi, psi, ls) == pytest.approx((gam, 0.5 * (chi + psi)), abs=1e-9)
    # below the course band, above the gamma band: gamma measured, chi = psi
    V_low = 0.5 * (ls.V_heading_hi + ls.V_course_lo / math.cos(gam))
    assert path_frame(V_low, gam, chi, psi, ls) == pytest.approx((gam, psi), abs=1e-12)
    # gamma band: continuous down to its fallback
    assert path_frame(ls.V_heading_hi + eps, gam, chi, psi, ls)[0] == pytest.approx(gam, abs=1e-6)
    assert path_frame(ls.V_heading_lo + eps, gam, chi, psi, ls) == pytest.approx((0.0, psi), abs=1e-6)
    # a vertical climb: gamma is well defined, the course is not
    g, c = path_frame(5.0, math.pi / 2 - 1e-3, chi, psi, ls)
    assert g == pytest.approx(math.pi / 2 - 1e-3) and c == pytest.approx(psi)
    with pytest.raises(ParameterError, match="V_course_lo"):
        CFG.replace({"low_speed.V_course_lo": 6.0})


def test_non_finite_inputs_raise():
    ctrl = NDIController()
    ref = ReferenceState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    good = FlightState(*([0.0] * 18))
    bad = FlightState(*([0.0] * 15), float("nan"), 0.0, 0.0)
    with pytest.raises(InputError, match="'p'"):
        ctrl.step_outer(ref, bad)
    with pytest.raises(InputError, match="alpha_c"):
        ctrl.step_inner(good, float("inf"), 0.0, 0.0)
    with pytest.raises(InputError):
        ctrl.step_outer(ReferenceState((float("nan"), 0.0, 0.0), (0, 0, 0), (0, 0, 0)), good)


# ----------------------------------------------------------------------------- what the mutation run asked for
def _level_state(vel: tuple[float, float, float], pos: tuple[float, float, float] = (0.0, 0.0, -20.0)) -> FlightState:
    return _state([*pos, *vel, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def test_position_loop_feeds_forward_each_axis_velocity_error_with_its_own_gain() -> None:
    from microraptor.ndi_config import PositionGains

    g = PositionGains(K_x=0.5, K_y=0.7, K_z=1.1)
    ref = ReferenceState((10.0, -4.0, -30.0), (3.0, 1.0, -0.5), (0.2, -0.1, 0.05))
    pos, vel = (9.0, -3.0, -29.0), (2.5, 1.5, 0.0)
    v_c, a_ff = position_loop(ref, pos, vel, g)
    K = (0.5, 0.7, 1.1)
    assert v_c == pytest.approx([ref.vel[i] + K[i] * (ref.pos[i] - pos[i]) for i in range(3)], rel=1e-15)
    assert a_ff == pytest.approx([ref.acc[i] + K[i] * (ref.vel[i] - vel[i]) for i in range(3)], rel=1e-15)


def test_velocity_loop_passes_the_feed_forward_through_when_the_velocity_is_met() -> None:
    a_ff = (0.3, -0.7, 1.9)
    vel = (4.0, 2.0, -1.0)
    assert translational_dynamics(vel, a_ff, vel, 0.1, 0.4, CFG.velocity) == pytest.approx(a_ff, abs=1e-15)


def test_the_disturbance_observer_is_a_first_order_filter_of_the_unexplained_acceleration() -> None:
    """d_k = d_(k-1) + (1 - exp(-dt/tau)) ((v_k - v_(k-1)) / dt - a_des,(k-1) - d_(k-1)): a constant
    disturbance acceleration is estimated as d (1 - exp(-n dt / tau)) after n periods; the estimate is
    limited to dob.a_max along its own direction."""
    ref = ReferenceState((0.0, 0.0, -20.0), (5.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for d_true in ((0.4, -0.3, 0.2), (2.4, 0.0, 3.2)):  # |d| = 0.54, and 4 > dob.a_max
        ctrl = NDIController()
        vel = np.array([5.0, 0.0, 0.0])
        k = 1.0 - math.exp(-DT / CFG.dob.tau)
        want = np.zeros(3)
        for n in range(300):  # six time constants
            out = ctrl.step_outer(ref, _level_state(tuple(vel)))
            assert out.d_hat == pytest.approx(want, rel=1e-9, abs=1e-12), n
            if np.linalg.norm(d_true) < CFG.dob.a_max:
                assert want == pytest.approx(np.array(d_true) * (1.0 - (1.0 - k) ** n), rel=1e-9, abs=1e-15)
            vel = vel + (np.array(out.a_des) + np.array(d_true)) * DT
            want = want + k * (np.array(d_true) - want)
            want *= min(1.0, CFG.dob.a_max / np.linalg.norm(want))
    assert np.linalg.norm(out.d_hat) == pytest.approx(CFG.dob.a_max, rel=1e-12)
    assert out.d_hat == pytest.approx(np.array(d_true) * CFG.dob.a_max / 4.0, rel=1e-9)


def test_the_acceleration_demand_is_limited_along_its_own_direction() -> None:
    """With the observer off (d_hat = 0), a far reference asks for more than limits.a_max: the demand
    is loop 2's, scaled down to a_max."""
    from microraptor.ndi_config import ControllerConfig

    flat = {**CFG.to_flat(), "dob.enabled": 0.0}
    cfg = ControllerConfig.from_flat(flat)
    ctrl = NDIController(cfg)
    ref = ReferenceState((400.0, -300.0, -120.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    s = _level_state((2.0, 0.0, 0.0))
    out = ctrl.step_outer(ref, s)
    assert out.d_hat == (0.0, 0.0, 0.0)
    v_c, a_ff = position_loop(ref, (s.x, s.y, s.z), (s.vx, s.vy, s.vz), cfg.position)
    a_nom = np.array(translational_dynamics(v_c, a_ff, (s.vx, s.vy, s.vz), out.gamma_k, out.chi_k, cfg.velocity))
    assert np.linalg.norm(a_nom) > cfg.limits.a_max
    assert out.a_des == pytest.approx(a_nom * cfg.limits.a_max / np.linalg.norm(a_nom), rel=1e-12)


@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1 / 3, 2 / 3, 2 / 3),
                                  (-2 / 3, 1 / 3, 2 / 3), (0.6, -0.8, 0.0)])
def test_the_rotation_vector_of_a_half_turn_rebuilds_its_matrix(axis: tuple[float, float, float]) -> None:
    """At pi the log map's sine vanishes and the axis comes from the symmetric part: the vector
    returned has length pi and rebuilds the (passive) matrix, by scipy."""
    M = Rotation.from_rotvec(math.pi * np.array(axis)).as_matrix().T  # passive: the transpose
    v = np.array(rotation_vector(M.tolist()))
    assert np.linalg.norm(v) == pytest.approx(math.pi, rel=1e-12)
    np.testing.assert_allclose(Rotation.from_rotvec(v).as_matrix().T, M, atol=1e-12)


@pytest.mark.parametrize("dt", [0.0, -0.5, -2.0, math.nan, math.inf])
def test_the_controller_period_must_be_positive_and_finite(dt: float) -> None:
    with pytest.raises(ParameterError, match="controller period"):
        NDIController(dt=dt)


def test_the_course_band_must_start_at_a_non_negative_speed() -> None:
    from microraptor.ndi_config import ControllerConfig

    with pytest.raises(ParameterError, match="V_course_lo"):
        ControllerConfig.from_flat({**CFG.to_flat(), "low_speed.V_course_lo": -0.5})
