"""Reference frames and the angles that relate them.

Frames (paper Fig. 5): earth ``g`` is flat-earth NED (x north, y east, z down);
body ``b`` is FRD; the flight-path (kinematic) frame ``k`` has x along the
inertial velocity; the wind frame ``a`` is ``k`` banked by the kinematic roll
angle mu about the velocity vector.  A matrix ``L_xy`` maps components in frame
``y`` to components in frame ``x`` (a passive rotation)::

    L_kg = Ry(gamma) Rz(chi),   L_ak = Rx(mu),   L_ba = Ry(alpha) Rz(-beta),
    L_bg = Rx(phi) Ry(theta) Rz(psi) = L_ba L_ak L_kg.

Matrices are nested 3-tuples so the same code builds float and CasADi
expressions (see :mod:`microraptor.ops`).  The attitude state is a unit
quaternion (scalar first, body to NED), so nothing is singular at theta = 90 deg.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .ops import MATH

Mat = tuple[tuple[Any, Any, Any], tuple[Any, Any, Any], tuple[Any, Any, Any]]
Vec = tuple[Any, Any, Any]


def rx(a: Any, ops: Any = MATH) -> Mat:
    c, s = ops.cos(a), ops.sin(a)
    return ((1.0, 0.0, 0.0), (0.0, c, s), (0.0, -s, c))


def ry(a: Any, ops: Any = MATH) -> Mat:
    c, s = ops.cos(a), ops.sin(a)
    return ((c, 0.0, -s), (0.0, 1.0, 0.0), (s, 0.0, c))


def rz(a: Any, ops: Any = MATH) -> Mat:
    c, s = ops.cos(a), ops.sin(a)
    return ((c, s, 0.0), (-s, c, 0.0), (0.0, 0.0, 1.0))


def matmul(a: Mat, b: Mat) -> Mat:
    # unrolled (hot path of both back ends); each entry sums in the order k = 0, 1, 2
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = b
    return (
        (a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22),
        (a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22),
        (a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22),
    )


def transpose(a: Mat) -> Mat:
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    return ((a00, a10, a20), (a01, a11, a21), (a02, a12, a22))


def matvec(a: Mat, v: Sequence[Any]) -> Vec:
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    v0, v1, v2 = v
    return (a00 * v0 + a01 * v1 + a02 * v2, a10 * v0 + a11 * v1 + a12 * v2, a20 * v0 + a21 * v1 + a22 * v2)


def cross(a: Sequence[Any], b: Sequence[Any]) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def L_kg(gamma: Any, chi: Any, ops: Any = MATH) -> Mat:
    """Earth (NED) to flight-path frame."""
    return matmul(ry(gamma, ops), rz(chi, ops))


def L_ak(mu: Any, ops: Any = MATH) -> Mat:
    """Flight-path to wind frame (bank mu about the velocity)."""
    return rx(mu, ops)


def L_ba(alpha: Any, beta: Any, ops: Any = MATH) -> Mat:
    """Wind to body frame."""
    return matmul(ry(alpha, ops), rz(-beta, ops))


def L_kb(alpha: Any, beta: Any, mu: Any, ops: Any = MATH) -> Mat:
    """Body to flight-path frame (Eq. 2's L_kb)."""
    return transpose(matmul(L_ba(alpha, beta, ops), L_ak(mu, ops)))


def L_ka(mu: Any, ops: Any = MATH) -> Mat:
    """Wind to flight-path frame (Eq. 2's L_ka)."""
    return transpose(L_ak(mu, ops))


def euler_to_dcm(phi: Any, theta: Any, psi: Any, ops: Any = MATH) -> Mat:
    """L_bg from 3-2-1 Euler angles (earth to body)."""
    return matmul(rx(phi, ops), matmul(ry(theta, ops), rz(psi, ops)))


def quat_to_dcm(q: Sequence[Any]) -> Mat:
    """Body-to-NED rotation matrix L_gb of the unit quaternion ``q = (q0, q1, q2, q3)``."""
    q0, q1, q2, q3 = q
    return (
        (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)),
        (2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 - q0 * q1)),
        (2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3),
    )


def euler_to_quat(phi: float, theta: float, psi: float, ops: Any = MATH) -> tuple[Any, ...]:
    """Unit quaternion (body to NED) of 3-2-1 Euler angles."""
    cph, sph = ops.cos(phi / 2), ops.sin(phi / 2)
    cth, sth = ops.cos(theta / 2), ops.sin(theta / 2)
    cps, sps = ops.cos(psi / 2), ops.sin(psi / 2)
    return (
        cph * cth * cps + sph * sth * sps,
        sph * cth * cps - cph * sth * sps,
        cph * sth * cps + sph * cth * sps,
        cph * cth * sps - sph * sth * cps,
    )


def dcm_to_euler(L_gb: Mat, ops: Any = MATH) -> Vec:
    """3-2-1 Euler angles (phi, theta, psi) of the body-to-NED matrix, rad."""
    s = ops.clip(-L_gb[2][0], -1.0, 1.0)
    theta = ops.asin(s)
    phi = ops.atan2(L_gb[2][1], L_gb[2][2])
    psi = ops.atan2(L_gb[1][0], L_gb[0][0])
    return (phi, theta, psi)


def wind_angles(u: Any, v: Any, w: Any, ops: Any = MATH) -> Vec:
    """Airspeed V (m/s), alpha and beta (rad) from body-axis air velocity.

    alpha = atan2(w, u) in (-180, 180] deg and beta = atan2(v, sqrt(u^2 + w^2))
    in [-90, 90] deg cover the whole sphere and are defined (zero) at V = 0.
    """
    V = ops.sqrt(u * u + v * v + w * w)
    alpha = ops.atan2(w, u)
    beta = ops.atan2(v, ops.sqrt(u * u + w * w))
    return (V, alpha, beta)


def path_angles(vn: Any, ve: Any, vd: Any, ops: Any = MATH) -> Vec:
    """Ground speed V (m/s), flight-path angle gamma and course chi (rad) from NED velocity."""
    vh = ops.sqrt(vn * vn + ve * ve)
    V = ops.sqrt(vn * vn + ve * ve + vd * vd)
    return (V, ops.atan2(-vd, vh), ops.atan2(ve, vn))


def bank_angle(L_gb: Mat, alpha: Any, beta: Any, gamma: Any, chi: Any, ops: Any = MATH) -> Any:
    """Kinematic roll angle mu (rad) consistent with L_bg = L_ba L_ak L_kg."""
    m = matmul(transpose(L_ba(alpha, beta, ops)), matmul(transpose(L_gb), transpose(L_kg(gamma, chi, ops))))
    return ops.atan2(m[1][2], m[1][1])
