"""Thrust-vector effector model (paper Eq. 14 and Eq. 15).

One pure function used by the plant and by the allocator alike.  Geometry
(docs/readings.md): engines at (-d_xt, -/+d_yt, 0), lift fan at (+d_xf, 0, 0), body
FRD.  Engine thrust acts along (cos delta, 0, sin delta) (delta < 0 swings the
nozzle down, i.e. thrust up); fan thrust along (0, sin delta_F, -cos delta_F).
Every moment term is r x F with those positions.  The paper's Eq. 14 pitch
term repeats T_L; the reading used here is (T_L sin d_L + T_R sin d_R) d_xt.

Returns ``(Tx, Ty, Tz, l_T, m_T, n_T)``: body-axis force (N) and moment (N m).
"""

from __future__ import annotations

from typing import Any

from .ops import MATH
from .params import Geometry

Wrench = tuple[Any, Any, Any, Any, Any, Any]


def effector_wrench(
    T_L: Any, T_R: Any, T_F: Any, d_L: Any, d_R: Any, d_F: Any, geo: Geometry, ops: Any = MATH
) -> Wrench:
    """Eq. 14: forces and moments of the two engines and the lift fan."""
    sL, cL = ops.sin(d_L), ops.cos(d_L)
    sR, cR = ops.sin(d_R), ops.cos(d_R)
    sF, cF = ops.sin(d_F), ops.cos(d_F)
    Tx = T_L * cL + T_R * cR
    Ty = T_F * sF
    Tz = T_L * sL + T_R * sR - T_F * cF
    l_T = (-T_L * sL + T_R * sR) * geo.d_yt
    m_T = (T_L * sL + T_R * sR) * geo.d_xt + T_F * cF * geo.d_xf
    n_T = (T_L * cL - T_R * cR) * geo.d_yt + T_F * sF * geo.d_xf
    return Tx, Ty, Tz, l_T, m_T, n_T


def effector_wrench_fan_off(T_L: Any, T_R: Any, d_L: Any, d_R: Any, geo: Geometry, ops: Any = MATH) -> Wrench:
    """Eq. 15: the engines alone (lift fan off); Ty is identically zero."""
    vL = (T_L * ops.cos(d_L), T_L * ops.sin(d_L))
    vR = (T_R * ops.cos(d_R), T_R * ops.sin(d_R))
    Tx = vL[0] + vR[0]
    Tz = vL[1] + vR[1]
    l_T = geo.d_yt * (vR[1] - vL[1])
    m_T = geo.d_xt * Tz
    n_T = geo.d_yt * (vL[0] - vR[0])
    return Tx, 0.0, Tz, l_T, m_T, n_T
