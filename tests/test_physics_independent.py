"""The plant's physics against values worked out by hand from the vehicle data, not from the code.

The closed loop cannot see a wrong sign in the aerodynamic model: the controller inverts the
same model, so the loop cancels the error (a flipped ``Cn_beta`` moved engine commands by 1.8 N
and positions by millimetres).  Here each term is computed from ``data/vehicle.toml`` read as
a plain TOML document and the textbook formulas written out below, and compared with what the
plant's model gives for the same state.

Frames (docs/readings.md, section 2): earth NED; body FRD (x forward, y right, z down); the
wind axes from the body by the angle of attack ``alpha = atan2(w, u)`` and the sideslip
``beta = asin(v / V)``.  The body-from-wind matrix is the standard one (Stevens and Lewis,
*Aircraft Control and Simulation*, section 2.3):

    C_bw = [[ca cb, -ca sb, -sa], [sb, cb, 0], [sa cb, -sa sb, ca]]

and the aerodynamic force in wind axes is ``(-D, Y, -L)``.  Moments are about the body axes:
``l`` roll (right wing down positive), ``m`` pitch (nose up), ``n`` yaw (nose right).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from microraptor import frames
from microraptor.aero import FullEnvelopeAero
from microraptor.params import default_params
from microraptor.plant import NA, Plant, PlantState, body_wrench, rigid_body_derivative
from microraptor.trim import trim

ROOT = Path(__file__).resolve().parents[1]
DATA = tomllib.loads((ROOT / "microraptor" / "data" / "vehicle.toml").read_text(encoding="utf-8"))
VP = default_params()
AERO = FullEnvelopeAero(VP.aero, VP.geometry, VP.environment)


def d(group: str, key: str) -> float:
    """A value of the vehicle data file as written (SI but for angles, which the tests convert)."""
    return float(DATA[group][key]["value"])


RHO, G = d("environment", "rho"), d("environment", "g")
S, B, C = d("geometry", "S"), d("geometry", "b"), d("geometry", "c")
MASS = d("mass", "m")
IXX, IYY, IZZ, IXZ = (d("mass", k) for k in ("Ixx", "Iyy", "Izz", "Ixz"))
ROUND_OFF = 1e-12  # relative: the same formula in another order of operations


def state(V: float, alpha: float, beta: float, rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
          attitude: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> list[float]:
    """A plant state with airspeed V and the wind angles given (body axes = NED at zero attitude)."""
    u, v, w = V * math.cos(alpha) * math.cos(beta), V * math.sin(beta), V * math.sin(alpha) * math.cos(beta)
    L_gb = frames.euler_to_dcm(*attitude)
    vel = frames.matvec(L_gb, (u, v, w))
    return [0.0, 0.0, -50.0, *vel, *frames.euler_to_quat(*attitude), *rates]


def wrench(x: list[float], actuators: list[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    F, M = body_wrench(x, actuators or [0.0] * NA, (0.0, 0.0, 0.0), VP, AERO)
    return np.array(F, dtype=float), np.array(M, dtype=float)


def c_bw(alpha: float, beta: float) -> np.ndarray:
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    return np.array([[ca * cb, -ca * sb, -sa], [sb, cb, 0.0], [sa * cb, -sa * sb, ca]])


def hand_force(V: float, alpha: float, beta: float) -> np.ndarray:
    """Body-axis aerodynamic force of docs/readings.md's coefficient formulas (no rates, no surfaces)."""
    qS = 0.5 * RHO * V * V * S
    ca, sa = math.cos(alpha), math.sin(alpha)
    CL = d("aero", "CL_c0") * ca * abs(ca) + d("aero", "CL_sc") * sa * ca
    CD = d("aero", "CD0") + d("aero", "CD_s2") * sa * sa
    CY = d("aero", "CY_sc") * math.sin(beta) * math.cos(beta)
    return c_bw(alpha, beta) @ np.array([-qS * CD, qS * CY, -qS * CL])


# --------------------------------------------------------------------------- forces
@pytest.mark.parametrize(("V", "alpha_deg"), [(20.0, 0.0), (20.0, 10.0), (12.0, 38.5), (5.0, 84.0), (26.9, -4.0)])
def test_lift_and_drag_at_a_known_angle_of_attack(V: float, alpha_deg: float) -> None:
    alpha = math.radians(alpha_deg)
    F, M = wrench(state(V, alpha, 0.0))
    np.testing.assert_allclose(F, hand_force(V, alpha, 0.0), rtol=ROUND_OFF, atol=1e-12)
    # lift is normal to the airflow and drag along it: the force along the velocity is -D
    D = 0.5 * RHO * V * V * S * (d("aero", "CD0") + d("aero", "CD_s2") * math.sin(alpha) ** 2)
    along = np.array([math.cos(alpha), 0.0, math.sin(alpha)])
    assert F @ along == pytest.approx(-D, rel=ROUND_OFF)
    assert F[1] == 0.0 and M[0] == 0.0 and M[2] == 0.0  # no sideslip, no rates: nothing lateral


def test_a_sideslip_alone_gives_the_data_s_side_force_roll_and_yaw() -> None:
    V, beta = 20.0, math.radians(6.0)
    F, M = wrench(state(V, 0.0, beta))
    qS = 0.5 * RHO * V * V * S
    np.testing.assert_allclose(F, hand_force(V, 0.0, beta), rtol=ROUND_OFF)
    assert M[0] == pytest.approx(qS * B * d("aero", "Cl_beta") * beta, rel=ROUND_OFF)
    assert M[2] == pytest.approx(qS * B * d("aero", "Cn_beta") * beta, rel=ROUND_OFF)
    assert M[1] == pytest.approx(0.0, abs=1e-12)  # Cm of alpha = 0
    # physics: air met from the right (beta > 0) pushes the airframe left, whatever its shape
    assert F[1] < 0.0
    # the data's choices (docs/readings.md, section 3): dihedral effect rolls away from the
    # sideslip; without a fin the airframe yaws away from it too (directionally unstable)
    assert M[0] < 0.0 and M[2] < 0.0


@pytest.mark.parametrize(("axis", "coefficient", "arm"), [(0, "Clp", B), (1, "Cmq", C), (2, "Cnr", B)])
def test_a_rate_alone_is_damped_by_the_data_s_derivative(axis: int, coefficient: str, arm: float) -> None:
    V, rate = 18.0, 0.7
    rates = [0.0, 0.0, 0.0]
    rates[axis] = rate
    _, M = wrench(state(V, 0.0, 0.0, tuple(rates)))  # type: ignore[arg-type]
    # the non-dimensional rate is rate * arm / (2 V): moment = q S arm C_x (rate arm / (2 V))
    expected = 0.5 * RHO * V * V * S * arm * d("aero", coefficient) * rate * arm / (2.0 * V)
    assert M[axis] == pytest.approx(expected, rel=ROUND_OFF)
    assert M[axis] * rate < 0.0  # physics: damping opposes the rate
    others = [M[k] for k in range(3) if k != axis]
    assert others == pytest.approx([0.0, 0.0], abs=1e-12)


def test_pitch_moment_of_alpha_is_the_papers_static_instability() -> None:
    V = 20.0
    moments = [wrench(state(V, math.radians(a), 0.0))[1][1] for a in (-4.0, 0.0, 4.0)]
    qSc = 0.5 * RHO * V * V * S * C
    for a, m in zip((-4.0, 0.0, 4.0), moments, strict=True):
        r = math.radians(a)
        assert m == pytest.approx(qSc * d("aero", "Cm_sc") * math.sin(r) * math.cos(r), rel=ROUND_OFF, abs=1e-12)
    # the data's choice (docs/readings.md, section 3: "statically unstable, as the paper says"):
    # a nose-up alpha makes a nose-up moment; Cmq's damping and the controller hold it
    assert moments[0] < 0.0 < moments[2]


@pytest.mark.parametrize(("fl", "fr", "rl", "rr"), [(0.1, -0.1, 0.1, -0.1), (0.05, 0.05, -0.05, -0.05),
                                                    (0.12, 0.02, -0.04, -0.1)])
def test_the_four_surfaces_moments_by_hand(fl: float, fr: float, rl: float, rr: float) -> None:
    """Front-left de + da, front-right de - da, rear-left -de + da, rear-right -de - da (trailing edge down)."""
    V = 22.0
    a = [0.0] * NA
    a[6:10] = [fl, fr, rl, rr]
    _, M = wrench(state(V, 0.0, 0.0), a)
    da, de = (fl - fr + rl - rr) / 4.0, (fl + fr - rl - rr) / 4.0
    qS = 0.5 * RHO * V * V * S
    assert M[0] == pytest.approx(qS * B * d("aero", "Cl_da") * da, rel=ROUND_OFF)
    assert M[1] == pytest.approx(qS * C * d("aero", "Cm_de") * de, rel=ROUND_OFF, abs=1e-12)
    assert M[2] == pytest.approx(qS * B * d("aero", "Cn_da") * da, rel=ROUND_OFF, abs=1e-12)


# --------------------------------------------------------------------------- trim
@pytest.mark.parametrize(("speed", "fan_on"), [(20.0, False), (26.9, False), (12.0, True), (3.0, True)])
def test_the_trim_is_an_equilibrium_of_the_hand_written_balance(speed: float, fan_on: bool) -> None:
    """The trimmed state and commands balance forces and pitching moment as written out here.

    Level flight at ``speed``: with the body pitched by theta = alpha, thrust components of
    Eq. 14 (engine ``T (cos d, 0, sin d)`` at ``d_xt`` behind, fan ``T_F (0, 0, -1)`` at
    ``d_xf`` ahead, both about the centre of mass), the aerodynamic force above and gravity.
    """
    tr = trim((speed, 0.0, 0.0), fan_on=fan_on)
    T_L, T_R, T_F, d_L, d_R, d_F, _, d_e, _ = tr.commands
    theta = tr.theta
    alpha = theta  # level flight
    g_body = MASS * G * np.array([-math.sin(theta), 0.0, math.cos(theta)])
    thrust = np.array([T_L * math.cos(d_L) + T_R * math.cos(d_R), T_F * math.sin(d_F),
                       T_L * math.sin(d_L) + T_R * math.sin(d_R) - T_F * math.cos(d_F)])
    total = hand_force(speed, alpha, 0.0) + thrust + g_body
    assert total == pytest.approx([0.0, 0.0, 0.0], abs=1e-6 * MASS * G)
    d_xt, d_xf = d("geometry", "d_xt"), d("geometry", "d_xf")
    qS = 0.5 * RHO * speed * speed * S
    m_aero = qS * C * d("aero", "Cm_sc") * math.sin(alpha) * math.cos(alpha) + qS * C * d("aero", "Cm_de") * d_e
    m_thrust = (T_L * math.sin(d_L) + T_R * math.sin(d_R)) * d_xt + T_F * math.cos(d_F) * d_xf
    assert m_aero + m_thrust == pytest.approx(0.0, abs=1e-6)
    # and the plant, stepped from it, stays put (to the trim's tolerance over a tenth of a second)
    plant = Plant(params=VP, h_max=0.002, state=PlantState(list(tr.state.x), list(tr.state.a)))
    v0 = np.array(plant.state.x[3:6])
    for _ in range(10):
        plant.step(list(tr.commands), (0.0, 0.0, 0.0), 0.01)
    assert np.abs(np.array(plant.state.x[3:6]) - v0).max() < 1e-4  # m/s


# --------------------------------------------------------------------------- open loop
def test_the_response_to_a_sideslip_starts_as_the_data_predicts() -> None:
    """From a sideslip at zero rates, the first millisecond's roll and yaw accelerations are the data's.

    With the coupled inertia (``Ixz``): ``pdot = (Izz l - Ixz n) / det``, ``rdot = (Ixx n - Ixz l) / det``,
    ``det = Ixx Izz - Ixz^2`` (Euler's equations at zero rates, the gyroscopic term vanishing).
    """
    V, beta = 20.0, math.radians(5.0)
    x = state(V, 0.0, beta)
    qSb = 0.5 * RHO * V * V * S * B
    l, n = qSb * d("aero", "Cl_beta") * beta, qSb * d("aero", "Cn_beta") * beta
    det = IXX * IZZ - IXZ * IXZ
    pdot, rdot = (IZZ * l - IXZ * n) / det, (IXX * n - IXZ * l) / det
    F, M = body_wrench(x, [0.0] * NA, (0.0, 0.0, 0.0), VP, AERO)
    dx = rigid_body_derivative(x, F, M, VP)
    assert dx[10] == pytest.approx(pdot, rel=1e-9) and dx[12] == pytest.approx(rdot, rel=1e-9)
    # integrated: after h the rates are about the accelerations times h (the rates' own damping
    # is second order in h)
    h = 1e-3
    plant = Plant(params=VP, h_max=h, state=PlantState(list(x), [0.0] * NA))
    plant.step([0.0] * 9, (0.0, 0.0, 0.0), h)
    p, r = plant.state.x[10], plant.state.x[12]
    assert p == pytest.approx(pdot * h, rel=0.02) and r == pytest.approx(rdot * h, rel=0.02)
    # the data's directional instability: the nose turns away from the wind, so beta grows
    assert rdot < 0.0


# --------------------------------------------------------------------------- the plant's assembly
# A general state: every component distinct and non-zero, so that an index or a sign mixed up in
# the plant's bookkeeping changes a number.
X_GENERAL = [3.0, -7.0, -45.0, 9.0, 2.5, -1.5, *frames.euler_to_quat(0.2, 0.15, -0.4), 0.3, -0.2, 0.25]
A_THRUST = [11.0, 7.0, 9.5, math.radians(-30.0), math.radians(5.0), math.radians(7.0), 0.0, 0.0, 0.0, 0.0]


def hand_effector_wrench(T_L: float, T_R: float, T_F: float, d_L: float, d_R: float, d_F: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 14 written out: engines at (+-d_yt, behind by d_xt), the fan at d_xf; nozzle angles
    positive pointing the thrust down (+z body), the vane tilting the fan's thrust to +y."""
    dyt, dxt, dxf = d("geometry", "d_yt"), d("geometry", "d_xt"), d("geometry", "d_xf")
    F = np.array([T_L * math.cos(d_L) + T_R * math.cos(d_R), T_F * math.sin(d_F),
                  T_L * math.sin(d_L) + T_R * math.sin(d_R) - T_F * math.cos(d_F)])
    M = np.array([(T_R * math.sin(d_R) - T_L * math.sin(d_L)) * dyt,
                  (T_L * math.sin(d_L) + T_R * math.sin(d_R)) * dxt + T_F * math.cos(d_F) * dxf,
                  (T_L * math.cos(d_L) - T_R * math.cos(d_R)) * dyt + T_F * math.sin(d_F) * dxf])
    return F, M


def test_the_body_wrench_adds_thrust_and_the_body_axis_disturbance_to_the_aerodynamics() -> None:
    """F = aero + thrust (Eq. 14) + disturbance (Eq. 22, body axes); the disturbance moves no moment."""
    zero = [0.0] * NA
    F0, M0 = body_wrench(X_GENERAL, zero, (0.0, 0.0, 0.0), VP, AERO)
    F1, M1 = body_wrench(X_GENERAL, A_THRUST, (0.0, 0.0, 0.0), VP, AERO)
    Ft, Mt = hand_effector_wrench(*A_THRUST[:6])
    np.testing.assert_allclose(np.subtract(F1, F0), Ft, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.subtract(M1, M0), Mt, rtol=1e-12, atol=1e-12)
    dist = (3.0, -4.0, 5.5)
    F2, M2 = body_wrench(X_GENERAL, A_THRUST, dist, VP, AERO)
    np.testing.assert_allclose(np.subtract(F2, F1), dist, rtol=1e-12, atol=1e-12)
    assert M2 == M1


def test_the_rigid_body_derivative_is_newton_euler() -> None:
    """dx/dt against Newton-Euler with scipy's rotation and numpy's inverse inertia:
    p' = v, v' = C_nb F / m + (0, 0, g), q' = q (x) (0, w) / 2, w' = I^-1 (M - w x I w),
    I = [[Ixx, 0, Ixz], [0, Iyy, 0], [Ixz, 0, Izz]] (the data's Ixz as its product term)."""
    from scipy.spatial.transform import Rotation

    x = X_GENERAL
    F, M = np.array([4.0, -3.0, -60.0]), np.array([0.7, -1.1, 0.4])
    got = np.array(rigid_body_derivative(x, tuple(F), tuple(M), VP), dtype=float)
    q0, q1, q2, q3 = x[6:10]
    C_nb = Rotation.from_quat([q1, q2, q3, q0]).as_matrix()
    w = np.array(x[10:13])
    inertia = np.array([[IXX, 0.0, IXZ], [0.0, IYY, 0.0], [IXZ, 0.0, IZZ]])
    q_dot = 0.5 * np.array([-q1 * w[0] - q2 * w[1] - q3 * w[2], q0 * w[0] + q2 * w[2] - q3 * w[1],
                            q0 * w[1] + q3 * w[0] - q1 * w[2], q0 * w[2] + q1 * w[1] - q2 * w[0]])
    want = np.concatenate([x[3:6], C_nb @ F / MASS + np.array([0.0, 0.0, G]), q_dot,
                           np.linalg.solve(inertia, M - np.cross(w, inertia @ w))])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_each_actuator_follows_its_own_lag_rate_and_limit() -> None:
    """One actuator step of h from a distinct state under distinct commands, each channel written out:
    thrusts an exact first-order lag (engines' and fan's own time constants), nozzles and vane a
    rate-limited move (no lag), the surfaces the mixed channels through their lag and rate limit;
    a fan_on outside [0, 1] counts as the nearest end."""
    from microraptor.aero import mix_surfaces
    from microraptor.plant import actuator_update

    h = 0.004
    a = [10.0, 6.0, 4.0, math.radians(-20.0), math.radians(-40.0), math.radians(2.0), 0.01, -0.02, 0.03, -0.04]
    u = [14.0, 3.0, 12.0, math.radians(-10.0), math.radians(-60.0), math.radians(-8.0), 0.05, -0.03]

    def lag(x: float, target: float, tau: float) -> float:
        return x + (1.0 - math.exp(-h / tau)) * (target - x)

    def toward(x: float, target: float, rate_deg: float) -> float:
        step = math.radians(rate_deg) * h
        return x + max(-step, min(step, target - x))

    for fan_on, on in ((1.0, 1.0), (2.0, 1.0), (0.0, 0.0), (-1.0, 0.0)):
        got = actuator_update(a, [*u, fan_on], h, VP)
        want = [lag(a[0], u[0], d("engines", "tau_T")), lag(a[1], u[1], d("engines", "tau_T")),
                lag(a[2], on * u[2], d("fan", "tau_T")), toward(a[3], u[3], d("engines", "delta_rate")),
                toward(a[4], u[4], d("engines", "delta_rate")), toward(a[5], on * u[5], d("fan", "vane_rate"))]
        for i, cmd in enumerate(mix_surfaces(u[6], u[7])):
            moved = lag(a[6 + i], cmd, d("surfaces", "tau"))
            step = math.radians(d("surfaces", "rate")) * h
            want.append(a[6 + i] + max(-step, min(step, moved - a[6 + i])))
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15), fan_on


def test_the_outputs_are_the_state_read_in_their_frames() -> None:
    """Position, velocity, rates and actuators as they are; V, gamma, chi from the NED velocity;
    alpha, beta from the body velocity; phi, theta, psi by scipy (ZYX); delta_a, delta_e unmixed."""
    from scipy.spatial.transform import Rotation

    from microraptor.plant import OUTPUT_NAMES, outputs

    x = X_GENERAL
    a = [11.0, 7.0, 9.5, -0.5, 0.1, 0.12, 0.04, -0.02, 0.03, -0.05]
    y = dict(zip(OUTPUT_NAMES, outputs(x, a), strict=True))
    q0, q1, q2, q3 = x[6:10]
    rot = Rotation.from_quat([q1, q2, q3, q0])
    u_b, v_b, w_b = rot.inv().apply(x[3:6])
    vn, ve, vd = x[3:6]
    V = math.sqrt(vn * vn + ve * ve + vd * vd)
    psi, theta, phi = rot.as_euler("ZYX")
    want = {"x": x[0], "y": x[1], "z": x[2], "vx": vn, "vy": ve, "vz": vd, "V": V,
            "gamma": math.atan2(-vd, math.hypot(vn, ve)), "chi": math.atan2(ve, vn),
            "alpha": math.atan2(w_b, u_b), "beta": math.asin(v_b / V), "phi": phi, "theta": theta, "psi": psi,
            "p": x[10], "q": x[11], "r": x[12], "T_L": a[0], "T_R": a[1], "T_F": a[2], "delta_L": a[3],
            "delta_R": a[4], "delta_F": a[5], "delta_a": 0.25 * (a[6] - a[7] + a[8] - a[9]),
            "delta_e": 0.25 * (a[6] + a[7] - a[8] - a[9])}
    for name, value in want.items():
        assert y[name] == pytest.approx(value, rel=1e-12, abs=1e-12), name


def test_a_default_plant_starts_level_at_rest_at_the_origin() -> None:
    """No state given: at the origin, at rest, level, heading north; it then falls freely at first."""
    from microraptor.plant import OUTPUT_NAMES

    plant = Plant(params=VP)
    y = dict(zip(OUTPUT_NAMES, plant.outputs(), strict=True))
    assert all(y[k] == 0.0 for k in ("x", "y", "z", "vx", "vy", "vz", "V", "phi", "theta", "psi", "p", "q", "r"))
    assert len(plant.state.x) == 13 and len(plant.state.a) == NA
    h = 0.01
    plant.step([0.0] * 9, (0.0, 0.0, 0.0), h)
    # gravity less the drag of the first 0.1 m/s (a relative 2e-5)
    assert plant.state.x[5] == pytest.approx(G * h, rel=1e-4)
    assert plant.state.x[0:2] == pytest.approx([0.0, 0.0], abs=1e-15)  # straight down


@pytest.mark.parametrize("dt", [0.0, -0.01, math.nan, math.inf])
def test_a_plant_step_must_be_positive_and_finite(dt: float) -> None:
    from microraptor.errors import InputError

    with pytest.raises(InputError, match="must be a positive number"):
        Plant(params=VP).step([0.0] * 9, (0.0, 0.0, 0.0), dt)
