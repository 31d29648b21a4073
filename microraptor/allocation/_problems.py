"""The two stages' NLPs, built once per aero model from the core's own expressions.

The vehicle data enter as CasADi parameters (in :meth:`VehicleParams.to_flat`
order, after the stage's own parameters), so one compiled solver serves every
parameter set.  Eq. 2 uses :mod:`microraptor.frames` and the aero model; stage 2
uses :func:`microraptor.propulsion.effector_wrench` (Eq. 14) and
:func:`~microraptor.propulsion.effector_wrench_fan_off` (Eq. 15): the very
expressions the plant integrates.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from .. import frames
from ..aero import AeroFactory
from ..ops import casadi_ops
from ..plant import symbolic_params
from ..propulsion import effector_wrench, effector_wrench_fan_off
from .backends import NLPDefinition

# Stage 1 parameters before the vehicle data.
STAGE1_P = ("V", "gamma", "chi", "a_kx", "a_ky", "a_kz", "alpha0", "beta0", "mu0",
            "alpha_balance", "w_alpha1", "w_beta1", "w_mu1", "w_alpha2", "w_beta2", "w_mu2",
            "w_Tx", "w_Ty", "w_Tz", "tan_nozzle", "w_slack", "yaw_balance", "fan_on", "T_engines",
            "fan_floor")
STAGE1_X = ("alpha", "beta", "mu", "Tx", "Ty", "Tz")
STAGE1_NSLACK = 2 * 3

# Stage 2 parameters before the vehicle data (shared by the fan-on and fan-off problems).
STAGE2_P = ("Tx_d", "Ty_d", "Tz_d", "l_c", "n_c", "l_lo", "l_hi", "m_lo", "m_hi",
            "w_TL", "w_TR", "w_TF", "w_dL", "w_dR", "w_dF", "w_slack", "w_slack_moment", "k_pair")
STAGE2_U_ON = ("T_L", "T_R", "T_F", "delta_L", "delta_R", "delta_F")
STAGE2_U_OFF = ("T_L", "T_R", "delta_L", "delta_R")
STAGE2_NSLACK_ON = 2 * 4 + 2
STAGE2_NSLACK_OFF = 2 * 3 + 1

INF = float("inf")


def eq2_residual(x: Any, prm: Any, vp: Any, aero: Any, ops: Any) -> tuple[Any, Any, Any]:
    """Eq. 2 as ``F_thrust + F_aero + m g - m a_k`` in the flight-path frame (N).

    ``prm[:6] = (V, gamma, chi, a_kx, a_ky, a_kz)`` with ``a_k`` the left-hand
    side ``[Vdot, V chidot cos(gamma), -V gammadot]`` (m/s^2), see
    :meth:`TranslationalDemand.a_k`.
    """
    alpha, beta, mu, Tx, Ty, Tz = x
    V, gamma, chi = prm[:3]
    D, C, L = aero.forces(V, alpha, beta, ops)
    FT = frames.matvec(frames.L_kb(alpha, beta, mu, ops), (Tx, Ty, Tz))
    FA = frames.matvec(frames.L_ka(mu, ops), (-D, C, -L))
    G = frames.matvec(frames.L_kg(gamma, chi, ops), (0.0, 0.0, vp.environment.g))
    m = vp.mass.m
    lhs = prm[3:6]
    return tuple(FT[i] + FA[i] + m * G[i] - m * lhs[i] for i in range(3))  # type: ignore[return-value]


def fan_share(geo: Any) -> Any:
    """The fan's share of the body thrust's lift -Tz (1) where the thrust makes no pitching moment.

    The pitch row of Eq. 14, ``d_xt Z_e + d_xf W = 0`` with ``Tz = Z_e - W`` (engines' and fan's
    shares), gives ``W = -d_xt Tz / (d_xt + d_xf)``: in hover, where the elevator has no authority,
    the fan carries this much and the engines the rest (Table 2 at 193.3 s: 24.4 of 48.8 N).
    """
    return geo.d_xt / (geo.d_xt + geo.d_xf)


@lru_cache(maxsize=8)
def eq2_function(aero_factory: AeroFactory) -> Any:
    """:func:`eq2_residual` as one CasADi Function ``(x[6], prm[6], vehicle[...]) -> r[3]`` (N).

    Same expression as the stage-1 constraint rows; the allocator evaluates it at
    its start points and commands through a buffer (a few microseconds a call).
    """
    import casadi as ca

    vp, psyms = symbolic_params(lambda n: ca.SX.sym(n))
    X, P = ca.SX.sym("x", len(STAGE1_X)), ca.SX.sym("prm", 6)
    r = eq2_residual([X[i] for i in range(X.numel())], [P[i] for i in range(6)], vp,
                     aero_factory(vp), casadi_ops())
    return ca.Function("eq2_residual", [X, P, ca.vertcat(*psyms)], [ca.vertcat(*r)])


@lru_cache(maxsize=8)
def stage1_nlp(aero_factory: AeroFactory) -> NLPDefinition:
    """Eq. 7 s.t. Eq. 2 made elastic (exact L1 penalty), x = (alpha, beta, mu, Tx, Ty, Tz, e+[3], e-[3]).

    Each Eq. 2 row gets a pair of non-negative slacks, ``r = e+ - e-`` (N), priced
    ``w_slack`` per N: the problem is feasible for every demand inside the box and
    rate window, its answer is the exact one (zero slack) whenever the demand is
    attainable and ``w_slack`` exceeds the Eq. 2 multipliers, and the attainable
    force with the least L1 miss otherwise.  Hard rows keep the thrust where Eq. 14
    can make it (each ``<= 0``, N):

    * the nozzles up to ``atan(tan_nozzle)``: the engines push down only by tilting their
      forward thrust, less the running fan's least lift ``fan_floor`` (``fan_on`` = 1),
      ``Tz - tan_nozzle Tx + fan_on fan_floor``, ``tan_nozzle`` of the nozzle-up angle they reach
      this cycle (their rate window) where that is the smaller;
    * with ``yaw_balance`` = k >= 1, the vane's side force within 1 / k of what the engines can
      hold in yaw: it acts ``d_xf`` ahead of the centre of mass and only the engines' forward
      components ``X_L, X_R`` (each >= 0 with the nozzles in [-90, +15] deg, and together at most
      ``T_engines``, N: 2 T_max less a reserve), ``d_yt`` out, can oppose it, so
      ``k d_xf |Ty| <= d_yt Tx`` and ``k d_xf |Ty| <= d_yt (T_engines - Tx)``: near full forward
      thrust (the strategy-2 hover) the engines have no differential left.  ``yaw_balance`` = 0
      leaves ``0 <= Tx <= T_engines``.

    The vane's reach, ``|Ty| <= tan(vane) W`` with ``W`` the fan's lift, is not a row: a bound that
    needs lift to exist is not convex, and the SQP stalled on it; stage 1 sets it as Ty's box bound
    from the fan's lift of the previous cycle's Tz (:meth:`Stage1Allocator.vane_reach`).
    """
    import casadi as ca

    ops = casadi_ops()
    vp, psyms = symbolic_params(lambda n: ca.SX.sym(n))
    aero = aero_factory(vp)
    X = ca.SX.sym("x", len(STAGE1_X))
    E = ca.SX.sym("e", STAGE1_NSLACK)
    P = ca.SX.sym("p1", len(STAGE1_P))
    x = [X[i] for i in range(X.numel())]
    pr = [P[i] for i in range(P.numel())]
    alpha, beta, mu, Tx, Ty, Tz = x
    a0, b0, m0, abal = pr[6:10]
    w = pr[10:19]
    tan_n, w_slack, yaw_bal, fan_on, T2, fan_floor = pr[19:25]
    ep, en = [E[i] for i in range(3)], [E[3 + i] for i in range(3)]
    f = (w[0] * (alpha - a0) ** 2 + w[1] * (beta - b0) ** 2 + w[2] * (mu - m0) ** 2
         + w[3] * (alpha - abal) ** 2 + w[4] * beta ** 2 + w[5] * mu ** 2
         + w[6] * Tx ** 2 + w[7] * Ty ** 2 + w[8] * Tz ** 2
         + w_slack * sum(ep[i] + en[i] for i in range(3)))
    geo = vp.geometry
    rows = [Tz - tan_n * Tx + fan_on * fan_floor,
            yaw_bal * geo.d_xf * Ty - geo.d_yt * Tx, -yaw_bal * geo.d_xf * Ty - geo.d_yt * Tx,
            yaw_bal * geo.d_xf * Ty - geo.d_yt * (T2 - Tx), -yaw_bal * geo.d_xf * Ty - geo.d_yt * (T2 - Tx)]
    eq2 = [r - a + b for r, a, b in zip(eq2_residual(x, pr, vp, aero, ops), ep, en, strict=True)]
    g = ca.vertcat(*eq2, *rows)
    return NLPDefinition("stage1", ca.vertcat(X, E), ca.vertcat(P, *psyms), f, g,
                         (0.0,) * 3 + (-INF,) * len(rows), (0.0,) * (3 + len(rows)))


def _stage2_common(ca: Any) -> tuple[Any, list[Any], Any, list[Any]]:
    vp, psyms = symbolic_params(lambda n: ca.SX.sym(n))
    P = ca.SX.sym("p2", len(STAGE2_P))
    return vp, psyms, P, [P[i] for i in range(P.numel())]


def _n_coupling(vp: Any, l_c: Any, l_T: Any) -> Any:
    """Yawing moment of the aileron that absorbs the rolling residual (n_s = Cn_da / Cl_da l_s)."""
    return vp.aero.Cn_da / vp.aero.Cl_da * (l_c - l_T)


def _pairing(pr: list[Any], w: list[Any], dL: Any, dR: Any) -> Any:
    """Nozzle pairing ``k_pair (w_dL + w_dR) / 2 (delta_L - delta_R)^2`` (an addition to Eq. 18).

    Per engine, Eq. 18 prices ``w_T T^2 + w_d delta^2``, which in the force components
    ``(T cos delta, T sin delta)`` is not convex at low thrust (the angle's curvature grows
    as 1 / T^2): there the symmetric split of a force between the two engines is a saddle,
    and the optimum jumps between two mirror-image splits, one engine's nozzle swung further
    than the other's (Example 1 at 145-155 s, 10-14 m/s: T_L and T_R trading 8 N, the nozzles
    35 deg apart, every half second).  The pairing term restores the curvature across the pair;
    the moments may still spread the nozzles (yaw in hover).
    """
    return pr[17] * 0.5 * (w[3] + w[4]) * (dL - dR) ** 2


def _elastic(ca: Any, residuals: list[Any], ranged: list[tuple[Any, Any, Any]], effectors: list[Any],
             cost: Any, w_slack: Any, name: str, psyms: list[Any], P: Any,
             n_force: int = 0, w_moment: Any = None) -> NLPDefinition:
    """Equalities ``r = 0`` and ranges ``lo <= v <= hi`` made elastic with an exact L1 penalty.

    Each equality gets a pair of non-negative slacks (``r = e+ - e-``), each range
    one non-negative slack; all are priced by ``w_slack`` per N or N m.  The
    problem is then feasible for every demand inside the box bounds, and its
    solution has zero slack (the exact demand) whenever the demand is attainable
    and ``w_slack`` exceeds the constraint multipliers.  Slack variables follow
    the effectors in ``x``: ``e+`` (one per equality), ``e-``, then the range slacks.
    The first ``n_force`` equalities are forces (N), priced ``w_slack``; the
    other equalities and the ranges are moments (N m), priced ``w_moment``: when
    not everything is attainable, the moments the attitude needs come first.
    """
    ne, nr = len(residuals), len(ranged)
    E = ca.SX.sym("e", 2 * ne + nr)
    ep, en, sr = [E[i] for i in range(ne)], [E[ne + i] for i in range(ne)], [E[2 * ne + i] for i in range(nr)]
    g, lbg, ubg = [], [], []
    for r, a, b in zip(residuals, ep, en, strict=False):
        g.append(r - a + b)
        lbg.append(0.0)
        ubg.append(0.0)
    for (v, lo, hi), s in zip(ranged, sr, strict=False):
        g += [v + s - lo, v - s - hi]
        lbg += [0.0, -INF]
        ubg += [INF, 0.0]
    X = ca.vertcat(*effectors, E)
    wm = w_slack if w_moment is None else w_moment
    price = [w_slack if i < n_force else wm for i in range(ne)]
    f = (cost + sum(p * (a + b) for p, a, b in zip(price, ep, en, strict=True))
         + wm * sum(sr))
    return NLPDefinition(name, X, ca.vertcat(P, *psyms), f, ca.vertcat(*g), tuple(lbg), tuple(ubg))


@lru_cache(maxsize=2)
def stage2_nlp_fan_on() -> NLPDefinition:
    """Eq. 18 s.t. Eq. 14: Tx, Ty, Tz, n equalities, l_T, m_T in the Eq. 17 range (elastic, L1).

    x = (T_L, T_R, T_F, delta_L, delta_R, delta_F, e+[4], e-[4], s_l, s_m).
    """
    import casadi as ca

    ops = casadi_ops()
    vp, psyms, P, pr = _stage2_common(ca)
    U = ca.SX.sym("u", 6)
    TL, TR, TF, dL, dR, dF = (U[i] for i in range(6))
    Txd, Tyd, Tzd, l_c, n_c, l_lo, l_hi, m_lo, m_hi = pr[:9]
    w = pr[9:17]
    Tx, Ty, Tz, lT, mT, nT = effector_wrench(TL, TR, TF, dL, dR, dF, vp.geometry, ops)
    f = (w[0] * TL ** 2 + w[1] * TR ** 2 + w[2] * TF ** 2 + w[3] * dL ** 2 + w[4] * dR ** 2
         + w[5] * dF ** 2 + _pairing(pr, w, dL, dR))
    res = [Tx - Txd, Ty - Tyd, Tz - Tzd, nT + _n_coupling(vp, l_c, lT) - n_c]
    return _elastic(ca, res, [(lT, l_lo, l_hi), (mT, m_lo, m_hi)], [U[i] for i in range(6)], f, w[6],
                    "stage2_fan_on", psyms, P, n_force=3, w_moment=w[7])


@lru_cache(maxsize=2)
def stage2_nlp_fan_off() -> NLPDefinition:
    """Eq. 18 s.t. Eq. 15 (fan off): Tx, Tz, n equalities, l_T in range (elastic, L1).

    m_T = d_xt Tz is fixed by the Tz equality, so its range cannot be enforced:
    it is left to the elevator (Eq. 20), which is the soft m_T constraint.
    x = (T_L, T_R, delta_L, delta_R, e+[3], e-[3], s_l).
    """
    import casadi as ca

    ops = casadi_ops()
    vp, psyms, P, pr = _stage2_common(ca)
    U = ca.SX.sym("u", 4)
    TL, TR, dL, dR = (U[i] for i in range(4))
    Txd, _, Tzd, l_c, n_c, l_lo, l_hi = pr[:7]
    w = pr[9:17]
    Tx, _, Tz, lT, _, nT = effector_wrench_fan_off(TL, TR, dL, dR, vp.geometry, ops)
    f = w[0] * TL ** 2 + w[1] * TR ** 2 + w[3] * dL ** 2 + w[4] * dR ** 2 + _pairing(pr, w, dL, dR)
    res = [Tx - Txd, Tz - Tzd, nT + _n_coupling(vp, l_c, lT) - n_c]
    return _elastic(ca, res, [(lT, l_lo, l_hi)], [U[i] for i in range(4)], f, w[6],
                    "stage2_fan_off", psyms, P, n_force=2, w_moment=w[7])
