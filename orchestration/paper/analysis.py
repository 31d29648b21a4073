"""What the runs show: tracking, Tables 2-4 read from the runs, force balances, limits, allocation health."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .tables import _DEG_COLS, DEG, MIRROR_PAIRS, PAPER, md_table, paper_rows


# --------------------------------------------------------------------------- analysis
def at(res: np.ndarray, name: str, t: float) -> float:
    """Value of column ``name`` at time t (nearest sample)."""
    i = int(np.argmin(np.abs(res["time"] - t)))
    return float(res[name][i])


def tracking(res: np.ndarray) -> dict[str, float]:
    """3-D position error between plant and reference: RMS and max (m), and when the max occurs."""
    e = np.sqrt(sum((np.asarray(res[f"Plant.{a}"]) - np.asarray(res[f"Scenario.{a}_c"])) ** 2 for a in "xyz"))
    i = int(np.argmax(e))
    return {"rms": float(np.sqrt(np.mean(e ** 2))), "max": float(e[i]), "t_max": float(res["time"][i])}


def table_rows(res: np.ndarray, times: list[float], columns: list[str]) -> list[list[float]]:
    return [[at(res, f"Plant.{c}", t) * (DEG if c in _DEG_COLS else 1.0) for c in columns] for t in times]


def force_balance(res: np.ndarray, t: float) -> dict[str, tuple[float, float, float]]:
    """Newton's second law at time t, NED (N): thrust, aerodynamic force, weight and m a.

    ``thrust`` is Eq. 14 of the recorded effector states, ``aero`` the airframe's lift, drag and
    side force at the recorded V, alpha, beta, ``weight`` m g down, ``inertia`` the mass times
    the central difference of the recorded NED velocity.  Without disturbance
    thrust + aero + weight = inertia, up to the surfaces' forces and the difference quotient.
    """
    from microraptor import frames
    from microraptor.aero import FullEnvelopeAero
    from microraptor.params import default_params
    from microraptor.propulsion import effector_wrench

    vp = default_params()
    g = {n: at(res, f"Plant.{n}", t) for n in ("T_L", "T_R", "T_F", "delta_L", "delta_R", "delta_F", "phi",
                                              "theta", "psi", "V", "alpha", "beta")}
    Tx, Ty, Tz, *_ = effector_wrench(g["T_L"], g["T_R"], g["T_F"], g["delta_L"], g["delta_R"], g["delta_F"],
                                     vp.geometry)
    L_gb = frames.transpose(frames.euler_to_dcm(g["phi"], g["theta"], g["psi"]))
    aero = FullEnvelopeAero(vp.aero, vp.geometry, vp.environment)
    D, C, L = aero.forces(g["V"], g["alpha"], g["beta"])
    Fa_b = frames.matvec(frames.L_ba(g["alpha"], g["beta"]), (-D, C, -L))
    tt = np.asarray(res["time"])
    i = min(max(int(np.argmin(np.abs(tt - t))), 1), tt.size - 2)
    dt = tt[i + 1] - tt[i - 1]
    m = vp.mass.m
    vel = [np.asarray(res[f"Plant.{c}"]) for c in ("vx", "vy", "vz")]
    accel = tuple(float((v[i + 1] - v[i - 1]) / dt) for v in vel)
    return {"thrust": tuple(float(v) for v in frames.matvec(L_gb, (Tx, Ty, Tz))),
            "aero": tuple(float(v) for v in frames.matvec(L_gb, Fa_b)),
            "weight": (0.0, 0.0, m * vp.environment.g),
            "inertia": tuple(m * a for a in accel)}


def vertical_balance(res: np.ndarray, t: float) -> dict[str, float]:
    """docs/readings.md C1: upward thrust of T_L, T_R, T_F and aerodynamic lift (N) at time t, NED."""
    f = force_balance(res, t)
    return {"thrust_up": -f["thrust"][2], "aero_up": -f["aero"][2], "weight": f["weight"][2],
            "inertia_up": -f["inertia"][2]}


@dataclass(frozen=True)
class Limits:
    T_max: float
    T_F_max: float
    d_min: float
    d_max: float
    vane: float
    channel: float


def _limits() -> Limits:
    from microraptor.params import default_params

    vp = default_params()
    return Limits(vp.engines.T_max, vp.fan.T_max, vp.engines.delta_min, vp.engines.delta_max, vp.fan.vane_max,
                  vp.surfaces.channel_max)


def limit_violations(res: np.ndarray, tol: float = 1e-9) -> list[str]:
    """Allocator commands outside their position limits anywhere in the run (empty: none).

    The commands, not the plant's effectors: the plant clamps whatever it is given, so its
    outputs would hide a command beyond a limit (Eq. 19 is the allocator's to keep).
    """
    lim = _limits()
    bad = []
    checks = {"T_L": (0.0, lim.T_max), "T_R": (0.0, lim.T_max), "T_F": (0.0, lim.T_F_max),
              "delta_L": (lim.d_min, lim.d_max), "delta_R": (lim.d_min, lim.d_max),
              "delta_F": (-lim.vane, lim.vane), "delta_a": (-lim.channel, lim.channel),
              "delta_e": (-lim.channel, lim.channel)}
    for n, (lo, hi) in checks.items():
        x = np.asarray(res[f"Allocator.{n}_cmd"])
        if np.any(x < lo - tol) or np.any(x > hi + tol):
            bad.append(f"{n} in [{x.min():.4g}, {x.max():.4g}] outside [{lo:.4g}, {hi:.4g}]")
    return bad


def compare_table(res: np.ndarray, key: str) -> tuple[str, list[dict[str, Any]]]:
    """Markdown of simulated vs paper values of Table ``key`` and the rows as records."""
    cols = PAPER[key]["columns"]
    header = ["t (s)"] + [f"{c} sim / paper / diff" for c in cols]
    rows, recs = [], []
    for prow in PAPER[key]["rows"]:
        t, paper = prow[0], prow[1:]
        sim = table_rows(res, [t], cols)[0]
        rows.append([f"{t:g}"] + [f"{s:.2f} / {p:g} / {s - p:+.2f}" for s, p in zip(sim, paper, strict=True)])
        recs.append({"t": t, "sim": dict(zip(cols, sim, strict=True)), "paper": dict(zip(cols, paper, strict=True))})
    return md_table(header, rows), recs


VANE_STOP_MARGIN = 0.1 / DEG  # rad: the vane is "on its stop" within 0.1 deg of it


MET_TOL = 1e-7  # N, N m: a stage-2 demand met (the allocator's own tolerance of an exact answer)


def allocation_health(res: np.ndarray) -> dict[str, float]:
    """Shares of the run's cycles (%): the vane on its stop; stage 2 missing its demand (the achieved
    wrench off the demanded one by more than ``MET_TOL``); a solver status not OK (a stage that fell
    back to its last feasible command, or a stage-2 solve that stalled short of convergence at a point
    that meets the demand); and stage 1 asking for more side force than the vane makes at the fan's
    measured thrust."""
    n = max(len(res), 1)
    lim = _limits()
    vane = np.abs(np.asarray(res["Plant.delta_F"])) >= lim.vane - VANE_STOP_MARGIN

    def share(mask: Any) -> float:
        return 100.0 * float(np.count_nonzero(mask)) / n

    names = res.dtype.names or ()
    converged = (np.asarray(res["Allocator.stage2_success"], bool) if "Allocator.stage2_success" in names
                 else np.ones(n, bool))
    if "Allocator.stage2_force_miss" in names:
        unmet = ((np.asarray(res["Allocator.stage2_force_miss"]) > MET_TOL)
                 | (np.asarray(res["Allocator.stage2_moment_miss"]) > MET_TOL))
    else:  # results of an allocator without the miss outputs: its success flag says both
        unmet = ~converged
    failed = ~converged & ~unmet
    for col in ("Allocator.stage1_fallback", "Allocator.stage2_fallback"):
        if col in names:
            failed |= np.asarray(res[col], bool)
    reach = np.abs(np.asarray(res["Plant.T_F"])) * math.sin(lim.vane)
    beyond = (np.abs(np.asarray(res["Allocator.Ty_c"])) > reach + 1e-6 if "Allocator.Ty_c" in names
              else np.zeros(n, bool))
    return {"vane_on_stop": share(vane), "stage2_unmet": share(unmet), "solver_failed": share(failed),
            "beyond_vane": share(beyond)}


def table_fit(res: np.ndarray, key: str) -> dict[str, float]:
    """Sum over the table's rows of |simulated - paper| for each quantity (deg or N)."""
    cols = PAPER[key]["columns"]
    out = dict.fromkeys(cols, 0.0)
    for prow in PAPER[key]["rows"]:
        sim = table_rows(res, [prow[0]], cols)[0]
        for c, s_, p_ in zip(cols, sim, prow[1:], strict=True):
            out[c] += abs(s_ - p_)
    return out


def analyse(results: dict[str, np.ndarray]) -> dict[str, Any]:
    """Every figure of merit of the report (also used by the tests)."""
    a: dict[str, Any] = {"tracking": {k: tracking(r) for k, r in results.items()},
                         "limits": {k: limit_violations(r) for k, r in results.items()},
                         "health": {k: allocation_health(r) for k, r in results.items()}}
    for key, base in (("table2", "example1_strategy1"), ("table3", "example1_strategy2"), ("table4", "example2")):
        for k in (base, f"{base}_disturbed"):
            if k in results:
                a.setdefault("fit", {})[(key, k)] = table_fit(results[k], key)
    for k in ("example1_strategy1", "example1_strategy2"):
        if k in results and results[k]["time"][-1] >= 193.3:  # a diverged run may have stopped before
            a[f"C1_{k}"] = vertical_balance(results[k], 193.3)
    return a


def pair_difference_test(clean: np.ndarray, disturbed: np.ndarray, key: str) -> str:
    """C9's test between the two runs: whose mirror-pair differences of T_L + T_R are the paper's."""
    rows = paper_rows(key)
    parts, closer = [], 0
    def engines(res: np.ndarray, t: float) -> float:
        return at(res, "Plant.T_L", t) + at(res, "Plant.T_R", t)

    for t1, t2 in MIRROR_PAIRS:
        paper = (rows[t2]["T_L"] + rows[t2]["T_R"]) - (rows[t1]["T_L"] + rows[t1]["T_R"])
        u, d = engines(clean, t2) - engines(clean, t1), engines(disturbed, t2) - engines(disturbed, t1)
        closer += abs(d - paper) < abs(u - paper)
        parts.append(f"{t2:g} s less {t1:g} s: undisturbed {u:+.2f} N, disturbed {d:+.2f} N, paper {paper:+.2f} N")
    verdict = {0: "the undisturbed run's pairs are the closer at both", 1: "each run is the closer at one pair",
               2: "the disturbed run's pairs are the closer at both"}[closer]
    return f"C9 pair difference of T_L + T_R ({'; '.join(parts)}): {verdict}."


def table4_differences(res: np.ndarray) -> list[str]:
    """Each Table 4 difference, said with the numbers that explain it."""
    from microraptor.params import default_params

    geo = default_params().geometry
    out = []
    for t, row in paper_rows("table4").items():
        sim = dict(zip(PAPER["table4"]["columns"], table_rows(res, [t], PAPER["table4"]["columns"])[0],
                       strict=True))

        def yaw(r: dict[str, float]) -> tuple[float, float]:
            """The vane's yawing moment and the engines' (N m), Eq. 14's n_T split in two."""
            vane = r["T_F"] * math.sin(r["delta_F"] / DEG) * geo.d_xf
            engines = (r["T_L"] * math.cos(r["delta_L"] / DEG) - r["T_R"] * math.cos(r["delta_R"] / DEG)) * geo.d_yt
            return vane, engines

        (v_sim, e_sim), (v_pap, e_pap) = yaw(sim), yaw(row)
        out.append(
            f"At {t:g} s (airspeed {at(res, 'Plant.V', t):.1f} m/s, the path's lateral acceleration "
            f"{at(res, 'Scenario.ay_c', t):+.1f} m/s^2): alpha {sim['alpha']:.1f} against {row['alpha']:g} deg, T_F "
            f"{sim['T_F']:.1f} against {row['T_F']:g} N. The lateral force: bank mu {sim['mu']:+.1f} (paper "
            f"{row['mu']:+g}) and sideslip beta {sim['beta']:+.1f} (paper {row['beta']:+g}) deg, with the vane at "
            f"{sim['delta_F']:+.1f} deg (paper {row['delta_F']:+.2f}). The vane's yawing moment, "
            f"{v_sim:+.2f} N m (paper {v_pap:+.2f}), is held by the engines' {e_sim:+.2f} N m (paper {e_pap:+.2f}): "
            f"hence T_L / T_R {sim['T_L']:.1f} / {sim['T_R']:.1f} N (paper {row['T_L']:g} / {row['T_R']:g}) and "
            f"the nozzles {sim['delta_L']:.1f} / {sim['delta_R']:.1f} deg (paper {row['delta_L']:g} / "
            f"{row['delta_R']:g})"
            + ("; the paper's row makes its side force with sideslip and needs almost no vane."
               if abs(row["beta"]) > abs(sim["beta"]) and abs(row["delta_F"]) < 1.0 else "."))
    return out


def mirror_pair(res: np.ndarray, t1: float, t2: float) -> dict[str, float]:
    """C9 with Newton's second law, ``t2`` less ``t1`` along NED x (N).

    ``thrust``: the thrust difference; ``inertia``: the vehicle's m a difference; ``path``: the
    m a difference of the reference; ``rest``: the thrust difference that m a leaves.
    """
    from microraptor.params import default_params

    f1, f2 = force_balance(res, t1), force_balance(res, t2)
    thrust = f2["thrust"][0] - f1["thrust"][0]
    inertia = f2["inertia"][0] - f1["inertia"][0]
    path = default_params().mass.m * (at(res, "Scenario.ax_c", t2) - at(res, "Scenario.ax_c", t1))
    return {"thrust": thrust, "inertia": inertia, "path": path, "rest": thrust - inertia}
