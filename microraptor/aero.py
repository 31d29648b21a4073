"""Full-envelope aerodynamics behind a swappable interface.

Forces are returned in the wind frame as the magnitudes (D, C, L) of Eq. 2:
the wind-frame force vector is ``[-D, C, -L]``.  Moments are body-axis (FRD)
``l, m, n`` in N m, split into the airframe part (``l_A, m_A, n_A`` of Eq. 4)
and the control-surface part (``l_s, m_s, n_s``).  Every expression is smooth
over alpha in (-180, 180] deg and defined at V = 0 (the rate damping is written
as rho V S b^2 / 4 so there is no 1/V).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from .ops import MATH
from .params import Aero, Environment, Geometry, VehicleParams


class AeroModel(Protocol):
    """Interface of an aerodynamic model (all inputs SI, body FRD)."""

    def forces(self, V: Any, alpha: Any, beta: Any, ops: Any = MATH) -> tuple[Any, Any, Any]:
        """Drag D, side force C, lift L (N), wind frame."""
        ...

    def airframe_moments(
        self, V: Any, alpha: Any, beta: Any, p: Any, q: Any, r: Any, ops: Any = MATH
    ) -> tuple[Any, Any, Any]:
        """l_A, m_A, n_A (N m), body axes, without control surfaces."""
        ...

    def surface_moments(self, V: Any, delta_a: Any, delta_e: Any, ops: Any = MATH) -> tuple[Any, Any, Any]:
        """l_s, m_s, n_s (N m) of aileron and elevator channels (rad)."""
        ...

    def surface_gains(self, V: Any) -> tuple[float, float, float]:
        """dl_s/ddelta_a, dm_s/ddelta_e, dn_s/ddelta_a (N m / rad) at airspeed V."""
        ...


class FullEnvelopeAero:
    """The closed-form model of docs/readings.md (the default)."""

    def __init__(self, aero: Aero, geometry: Geometry, env: Environment) -> None:
        self.a, self.g, self.rho = aero, geometry, env.rho

    def coefficients(self, alpha: Any, beta: Any, ops: Any = MATH) -> tuple[Any, Any, Any, Any]:
        """CD, CY, CL, Cm (dimensionless, no rate or surface terms)."""
        a = self.a
        ca, sa = ops.cos(alpha), ops.sin(alpha)
        CL = a.CL_c0 * ca * ops.fabs(ca) + a.CL_sc * sa * ca
        CD = a.CD0 + a.CD_s2 * sa * sa
        CY = a.CY_sc * ops.sin(beta) * ops.cos(beta)
        Cm = a.Cm_sc * sa * ca
        return CD, CY, CL, Cm

    def forces(self, V: Any, alpha: Any, beta: Any, ops: Any = MATH) -> tuple[Any, Any, Any]:
        qS = 0.5 * self.rho * V * V * self.g.S
        CD, CY, CL, _ = self.coefficients(alpha, beta, ops)
        return qS * CD, qS * CY, qS * CL

    def airframe_moments(
        self, V: Any, alpha: Any, beta: Any, p: Any, q: Any, r: Any, ops: Any = MATH
    ) -> tuple[Any, Any, Any]:
        a, g = self.a, self.g
        qS = 0.5 * self.rho * V * V * g.S
        damp = 0.25 * self.rho * V * g.S  # q_bar S / (2 V) without the 1/V
        _, _, _, Cm = self.coefficients(alpha, beta, ops)
        l_A = qS * g.b * a.Cl_beta * beta + damp * g.b * g.b * a.Clp * p
        m_A = qS * g.c * Cm + damp * g.c * g.c * a.Cmq * q
        n_A = qS * g.b * a.Cn_beta * beta + damp * g.b * g.b * a.Cnr * r
        return l_A, m_A, n_A

    def surface_gains(self, V: Any) -> tuple[Any, Any, Any]:
        a, g = self.a, self.g
        qS = 0.5 * self.rho * V * V * g.S
        return qS * g.b * a.Cl_da, qS * g.c * a.Cm_de, qS * g.b * a.Cn_da

    def surface_moments(self, V: Any, delta_a: Any, delta_e: Any, ops: Any = MATH) -> tuple[Any, Any, Any]:
        kl, km, kn = self.surface_gains(V)
        return kl * delta_a, km * delta_e, kn * delta_a


AeroFactory = Callable[[VehicleParams], AeroModel]
"""What the plant and the allocation build their aerodynamic model with (swappable)."""


def default_aero(vp: VehicleParams) -> AeroModel:
    """The closed-form full-envelope model of the vehicle data."""
    return FullEnvelopeAero(vp.aero, vp.geometry, vp.environment)


def mix_surfaces(delta_a: Any, delta_e: Any) -> tuple[Any, Any, Any, Any]:
    """Channel commands to the four surfaces (FL, FR, RL, RR), trailing edge down positive."""
    return (delta_e + delta_a, delta_e - delta_a, -delta_e + delta_a, -delta_e - delta_a)


def unmix_surfaces(fl: Any, fr: Any, rl: Any, rr: Any) -> tuple[Any, Any]:
    """Effective (delta_a, delta_e) of four surface deflections (inverse of :func:`mix_surfaces`)."""
    return (0.25 * (fl - fr + rl - rr), 0.25 * (fl + fr - rl - rr))
