"""Reproduce the paper's simulation examples through the FMU co-simulation: runs, figures, tables, report.

``python -m orchestration.paper`` runs the SSP archives of ``build/ssp/``
(Example 1 with strategy 1 and strategy 2, each with and without the Eq. 22
disturbance, and Example 2) through our master, each in a process of its own
(the FMUs are Python code: one interpreter per co-simulation), writes one
Parquet file per run, then the paper's figures (PNG), Tables 2-4 beside the
paper's values, the cross-checks of docs/readings.md and a Markdown report under
``results/``.

The analysis (this process) uses the pure core for physics (Eq. 14 thrust
vector, aerodynamic lift); it never loads an FMU, so it may import the core.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from .variants import VARIANTS, Variant

ROOT = Path(__file__).resolve().parent.parent
PAPER = tomllib.loads((Path(__file__).with_name("paper_data.toml")).read_text())
TABLE_TIMES_1 = [row[0] for row in PAPER["table2"]["rows"]]
TABLE_TIMES_2 = [row[0] for row in PAPER["table4"]["rows"]]
DEG = 180.0 / math.pi
_DEG_COLS = {"alpha", "beta", "mu", "delta_L", "delta_R", "delta_F"}


# --------------------------------------------------------------------------- running
def _run_one(archive: str, out: str) -> dict[str, Any]:
    """One co-simulation (in a process of its own); returns its summary as a dict."""
    from .run import RunFailed, simulate
    from .ssp import load

    t0 = time.perf_counter()
    try:
        r = simulate(load(archive), output_file=out, progress=False)
        s = r.summary
        return {"archive": archive, "ok": True, "wall": s.wall_time, "rtf": s.real_time_factor,
                "share": s.component_share, "error": None}
    except RunFailed as exc:
        return {"archive": archive, "ok": False, "wall": time.perf_counter() - t0, "rtf": 0.0, "share": {},
                "error": str(exc)}


def run_variants(variants: list[Variant], ssp_dir: Path, out_dir: Path, workers: int = 2,
                 resume: bool = False) -> tuple[dict[str, dict[str, Any]], int | None]:
    """Run each variant's archive into ``out_dir/<variant>.parquet``; return the summaries and the signal.

    Each co-simulation is a process of its own (``--run-one``), ``workers`` at a time, in a
    session of its own.  SIGINT or SIGTERM here cancels the ones not started and is passed
    to the running ones, which stop at their next communication point and keep what they
    recorded; the signal is returned (else None).  ``resume`` skips the variants whose
    file is already there and was not interrupted.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    missing = [v.name for v in variants if not (ssp_dir / f"{v.name}.ssp").exists()]
    if missing:
        raise SystemExit(f"paper: {ssp_dir} lacks {', '.join(missing)}.ssp: run microraptor build first")
    from tqdm import tqdm

    from .interrupts import held

    queue = [v for v in variants if not (resume and finished(out_dir / f"{v.name}.parquet"))]
    done: dict[str, dict[str, Any]] = {}
    running: dict[str, tuple[subprocess.Popen[bytes], Path]] = {}
    bar = tqdm(total=len(queue), desc="co-simulations", unit="run", disable=None)
    passed_on = False
    with held() as signals:
        while queue or running:
            if signals.received is not None:
                queue.clear()
                if not passed_on:
                    for proc, _ in running.values():
                        proc.send_signal(signals.received)
                    passed_on = True
            while queue and len(running) < max(1, workers):
                v = queue.pop(0)
                summary = out_dir / f".{v.name}.summary.json"
                summary.unlink(missing_ok=True)
                proc = subprocess.Popen([sys.executable, "-m", "orchestration.paper", "--run-one",
                                         str(ssp_dir / f"{v.name}.ssp"), str(out_dir / f"{v.name}.parquet"),
                                         str(summary)], start_new_session=True)
                running[v.name] = (proc, summary)
            for name, (proc, summary) in list(running.items()):
                if proc.poll() is None:
                    continue
                del running[name]
                s = (json.loads(summary.read_text()) if summary.exists() else
                     {"ok": False, "wall": 0.0, "rtf": 0.0, "share": {},
                      "error": f"the co-simulation process ended with status {proc.returncode}"})
                summary.unlink(missing_ok=True)
                done[name] = s
                bar.update(1)
                bar.write(f"  {name}: {'ok' if s['ok'] else 'FAILED'} in {s['wall']:.1f} s"
                          + (f" ({s['rtf']:.1f}x real time)" if s["ok"] else f": {s['error']}"))
            time.sleep(0.2)
    bar.close()
    return done, signals.received


def finished(parquet: Path) -> bool:
    """A result file of a run that ended (completed, ended early or stopped), not interrupted."""
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(parquet).metadata or {}
    except (OSError, ValueError):
        return False
    return meta.get(b"interrupted", b"False") != b"True"


def load_results(out_dir: Path, variants: list[Variant]) -> dict[str, np.ndarray]:
    """The recorded runs that have at least one row (a run that failed at start has none)."""
    from .results import read_parquet

    out = {}
    for v in variants:
        p = out_dir / f"{v.name}.parquet"
        if p.exists():
            r = read_parquet(p)
            if len(r):
                out[v.name] = r
    return out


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
    surface: float


def _limits() -> Limits:
    from microraptor.params import default_params

    vp = default_params()
    return Limits(vp.engines.T_max, vp.fan.T_max, vp.engines.delta_min, vp.engines.delta_max, vp.fan.vane_max,
                  vp.surfaces.delta_max)


def limit_violations(res: np.ndarray, tol: float = 1e-9) -> list[str]:
    """Effectors outside their position limits anywhere in the run (empty: none)."""
    lim = _limits()
    bad = []
    checks = {"T_L": (0.0, lim.T_max), "T_R": (0.0, lim.T_max), "T_F": (0.0, lim.T_F_max),
              "delta_L": (lim.d_min, lim.d_max), "delta_R": (lim.d_min, lim.d_max),
              "delta_F": (-lim.vane, lim.vane), "delta_a": (-lim.surface, lim.surface),
              "delta_e": (-lim.surface, lim.surface)}
    for n, (lo, hi) in checks.items():
        x = np.asarray(res[f"Plant.{n}"])
        if np.any(x < lo - tol) or np.any(x > hi + tol):
            bad.append(f"{n} in [{x.min():.4g}, {x.max():.4g}] outside [{lo:.4g}, {hi:.4g}]")
    return bad


# --------------------------------------------------------------------------- figures
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _pair(results: dict[str, np.ndarray], base: str) -> tuple[np.ndarray | None, np.ndarray | None]:
    return results.get(base), results.get(f"{base}_disturbed")


FIG8_MIN_Y_SPAN = 40.0  # m: the least lateral extent Fig. 8 shows


def figures(results: dict[str, np.ndarray], out: Path) -> list[Path]:
    """The paper's figures (one PNG each) from whatever runs are present."""
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []

    def save(fig: Any, name: str) -> None:
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    s1, s1d = _pair(results, "example1_strategy1")
    s2, s2d = _pair(results, "example1_strategy2")
    main = s1 if s1 is not None else s1d
    if main is not None:
        # Fig. 8: flight path
        fig = plt.figure(figsize=(9, 6))
        ax = fig.add_subplot(projection="3d")
        for res, lab, st in ((s1, "strategy 1", "-"), (s2, "strategy 2", "-"), (main, "reference", "--")):
            if res is None:
                continue
            pre = "Scenario." if lab == "reference" else "Plant."
            suf = "_c" if lab == "reference" else ""
            ax.plot(res[f"{pre}x{suf}"], res[f"{pre}y{suf}"], -np.asarray(res[f"{pre}z{suf}"]), st, label=lab)
        ax.set_xlabel("x north (m)")
        ax.set_ylabel("y east (m)")
        ax.set_zlabel("altitude -z (m)")
        lo, hi = ax.get_ylim()  # a drift of centimetres autoscaled to the full height reads as a swerve
        if hi - lo < FIG8_MIN_Y_SPAN:
            mid = 0.5 * (lo + hi)
            ax.set_ylim(mid - 0.5 * FIG8_MIN_Y_SPAN, mid + 0.5 * FIG8_MIN_Y_SPAN)
        ax.set_title("Fig. 8: flight path, Example 1")
        ax.legend()
        save(fig, "fig08_flight_path.png")
        # Fig. 9: three-axis velocity with reference
        fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        for k, a in enumerate("xyz"):
            axs[k].plot(main["time"], main[f"Scenario.v{a}_c"], "k--", label="reference")
            for res, lab in ((s1, "strategy 1"), (s2, "strategy 2")):
                if res is not None:
                    axs[k].plot(res["time"], res[f"Plant.v{a}"], label=lab)
            axs[k].set_ylabel(f"v{a} (m/s, NED)")
            axs[k].grid(True, alpha=0.3)
        axs[0].legend()
        axs[-1].set_xlabel("time (s)")
        axs[0].set_title("Fig. 9: three-axis velocity, Example 1")
        save(fig, "fig09_velocity.png")
        # Fig. 10: flight path angles
        fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for res, lab in ((s1, "strategy 1"), (s2, "strategy 2")):
            if res is not None:
                axs[0].plot(res["time"], np.asarray(res["Plant.gamma"]) * DEG, label=lab)
                axs[1].plot(res["time"], np.asarray(res["Plant.chi"]) * DEG, label=lab)
        axs[0].set_ylabel("gamma (deg)")
        axs[1].set_ylabel("chi (deg)")
        axs[1].set_xlabel("time (s)")
        axs[0].legend()
        axs[0].set_title("Fig. 10: flight-path angles, Example 1")
        for a in axs:
            a.grid(True, alpha=0.3)
        save(fig, "fig10_flight_path_angles.png")
    # Fig. 11: wind angles, both strategies, dotted undisturbed / solid disturbed
    for tag, (u, d) in (("strategy1", (s1, s1d)), ("strategy2", (s2, s2d))):
        if u is None and d is None:
            continue
        fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        for k, n in enumerate(("alpha", "beta", "mu")):
            if d is not None:
                axs[k].plot(d["time"], np.asarray(d[f"Plant.{n}"]) * DEG, "-", lw=0.8, color="tab:orange",
                            label="with disturbance")
            if u is not None:
                axs[k].plot(u["time"], np.asarray(u[f"Plant.{n}"]) * DEG, "--", lw=1.2, color="tab:blue",
                            label="no disturbance")
            axs[k].set_ylabel(f"{n} (deg)")
            axs[k].grid(True, alpha=0.3)
        axs[0].legend()
        axs[-1].set_xlabel("time (s)")
        axs[0].set_title(f"Fig. 11: wind angles, Example 1, {tag.replace('strategy', 'strategy ')}")
        save(fig, f"fig11_wind_angles_{tag}.png")
    # Fig. 12: engine system states
    for tag, (u, d) in (("strategy1", (s1, s1d)), ("strategy2", (s2, s2d))):
        if u is None and d is None:
            continue
        fig, axs = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
        for k, (n, unit, scale) in enumerate((("T_L", "N", 1.0), ("T_R", "N", 1.0), ("T_F", "N", 1.0),
                                             ("delta_L", "deg", DEG), ("delta_R", "deg", DEG),
                                             ("delta_F", "deg", DEG))):
            a = axs[k % 3][k // 3]
            if d is not None:
                a.plot(d["time"], np.asarray(d[f"Plant.{n}"]) * scale, "-", lw=0.8, color="tab:orange",
                       label="with disturbance")
            if u is not None:
                a.plot(u["time"], np.asarray(u[f"Plant.{n}"]) * scale, "--", lw=1.2, color="tab:blue",
                       label="no disturbance")
            a.set_ylabel(f"{n} ({unit})")
            a.grid(True, alpha=0.3)
        axs[0][0].legend()
        axs[2][0].set_xlabel("time (s)")
        axs[2][1].set_xlabel("time (s)")
        fig.suptitle(f"Fig. 12: engine system states, Example 1, {tag.replace('strategy', 'strategy ')}")
        save(fig, f"fig12_engine_states_{tag}.png")
    # Fig. 13 / 15: attitude at the table times (side view, body axis and thrust vectors)
    for tag, res, times in (("example1", s1, TABLE_TIMES_1), ("example1_strategy2", s2, TABLE_TIMES_1),
                            ("example2", results.get("example2"), TABLE_TIMES_2)):
        if res is not None:
            number = 13 if "example1" in tag else 15
            save(attitude_figure(plt, res, times, tag, number), f"fig{number}_attitude_{tag}.png")
    # Fig. 14: Example 2 histories
    e2 = results.get("example2")
    if e2 is not None:
        fig, axs = plt.subplots(3, 2, figsize=(14, 10))
        t = e2["time"]
        axs[0][0].plot(e2["Scenario.y_c"], e2["Scenario.x_c"], "k--", label="reference")
        axs[0][0].plot(e2["Plant.y"], e2["Plant.x"], label="flight")
        axs[0][0].set_xlabel("y east (m)")
        axs[0][0].set_ylabel("x north (m)")
        axs[0][0].set_title("(a) path, top view")
        for a_ in "xyz":
            axs[0][1].plot(t, e2[f"Plant.v{a_}"], label=f"v{a_}")
            axs[0][1].plot(t, e2[f"Scenario.v{a_}_c"], "k--", lw=0.8)
        axs[0][1].set_ylabel("velocity (m/s, NED)")
        axs[0][1].set_title("(b, c) velocities (dashed: reference)")
        for n in ("phi", "theta", "psi", "chi"):
            axs[1][0].plot(t, np.asarray(e2[f"Plant.{n}"]) * DEG, label=n)
        axs[1][0].set_ylabel("angle (deg)")
        axs[1][0].set_title("(d) attitude and course")
        for n in ("alpha", "beta", "mu"):
            axs[1][1].plot(t, np.asarray(e2[f"Plant.{n}"]) * DEG, label=n)
        axs[1][1].set_ylabel("angle (deg)")
        axs[1][1].set_title("wind angles")
        for n in ("T_L", "T_R", "T_F"):
            axs[2][0].plot(t, e2[f"Plant.{n}"], label=n)
        axs[2][0].set_ylabel("thrust (N)")
        axs[2][0].set_title("(e) thrusts")
        for n in ("delta_L", "delta_R", "delta_F"):
            axs[2][1].plot(t, np.asarray(e2[f"Plant.{n}"]) * DEG, label=n)
        axs[2][1].set_ylabel("deflection (deg)")
        axs[2][1].set_title("(f) nozzles and vane")
        for row in axs[1:]:
            for a in row:
                a.set_xlabel("time (s)")
                a.grid(True, alpha=0.3)
        axs[0][1].set_xlabel("time (s)")
        for row in axs:  # legends beside their panels: inside they cover the curves
            for a in row:
                a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
        fig.suptitle("Fig. 14: Example 2, lateral manoeuvre in transition flight")
        save(fig, "fig14_example2.png")
    return paths


def attitude_figure(plt: Any, res: np.ndarray, times: list[float], tag: str, number: int) -> Any:
    """Fig. ``number``: side and top views of the body x axis and the three thrust vectors at the given times."""
    from microraptor import frames

    fig, axs = plt.subplots(2, len(times), figsize=(3.0 * len(times), 6.0))
    axs = np.atleast_2d(axs)
    for k, t in enumerate(times):
        g = {n: at(res, f"Plant.{n}", t) for n in ("phi", "theta", "psi", "T_L", "T_R", "T_F", "delta_L",
                                                  "delta_R", "delta_F", "V", "alpha")}
        L_gb = frames.transpose(frames.euler_to_dcm(g["phi"], g["theta"], g["psi"]))
        nose = frames.matvec(L_gb, (0.5, 0.0, 0.0))
        tail = frames.matvec(L_gb, (-0.5, 0.0, 0.0))
        wing = frames.matvec(L_gb, (0.0, 0.78, 0.0))
        jets = [(frames.matvec(L_gb, (-0.4, -0.1, 0.0)), frames.matvec(L_gb, (g["T_L"] * math.cos(g["delta_L"]),
                                                                             0.0, g["T_L"] * math.sin(g["delta_L"])))),
                (frames.matvec(L_gb, (-0.4, 0.1, 0.0)), frames.matvec(L_gb, (g["T_R"] * math.cos(g["delta_R"]),
                                                                            0.0, g["T_R"] * math.sin(g["delta_R"])))),
                (frames.matvec(L_gb, (0.4, 0.0, 0.0)), frames.matvec(L_gb, (0.0, g["T_F"] * math.sin(g["delta_F"]),
                                                                           -g["T_F"] * math.cos(g["delta_F"]))))]
        views = ((0, 2, "x north (m)", "altitude (m)"), (1, 0, "y east (m)", "x north (m)"))
        for row, (i, j, xl, yl) in enumerate(views):
            a = axs[row][k]
            sgn_j = -1.0 if j == 2 else 1.0
            # the body drawn light and under the arrows: in a side view the engines' jets lie along it
            a.plot([tail[i], nose[i]], [sgn_j * tail[j], sgn_j * nose[j]], "-", color="0.6", lw=4, zorder=1)
            a.plot([-wing[i], wing[i]], [-sgn_j * wing[j], sgn_j * wing[j]], "-", color="0.6", lw=1.5, zorder=1)
            # T_L drawn wide under T_R: in a side view the two engines' jets lie on one line
            for (p, f), col, width, z in zip(jets, ("tab:blue", "tab:orange", "tab:green"), (0.03, 0.012, 0.012),
                                             (3, 4, 4), strict=True):
                s = 0.02  # m per N
                a.arrow(p[i], sgn_j * p[j], s * f[i], sgn_j * s * f[j], color=col, width=width,
                        length_includes_head=True, zorder=z)
            a.set_xlim(-1, 1)
            a.set_ylim(-1, 1)
            a.set_aspect("equal")
            a.set_xlabel(xl, fontsize=8)
            a.set_ylabel(yl, fontsize=8)
            a.tick_params(labelsize=7)
        axs[0][k].set_title(f"t = {t:g} s\nV = {g['V']:.1f} m/s, alpha = {g['alpha'] * DEG:.1f} deg", fontsize=8)
    fig.suptitle(f"Fig. {number}: attitude and thrust vectors at the table times, {tag} (blue T_L, orange T_R, "
                 "green T_F; 0.02 m/N)", fontsize=10)
    return fig


# --------------------------------------------------------------------------- report
def _md_table(header: list[str], rows: list[list[Any]]) -> str:
    def fmt(v: Any) -> str:
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(out)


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
    return _md_table(header, rows), recs


VANE_STOP_MARGIN = 0.1 / DEG  # rad: the vane is "on its stop" within 0.1 deg of it


def allocation_health(res: np.ndarray) -> dict[str, float]:
    """Shares of the run's cycles (%): the vane on its stop, stage 2 missing its demand, a solver
    that failed (a stage that fell back to its last feasible command), and stage 1 asking for more
    side force than the vane makes at the fan's measured thrust."""
    n = max(len(res), 1)
    lim = _limits()
    vane = np.abs(np.asarray(res["Plant.delta_F"])) >= lim.vane - VANE_STOP_MARGIN

    def share(mask: Any) -> float:
        return 100.0 * float(np.count_nonzero(mask)) / n

    names = res.dtype.names or ()
    unmet = (~np.asarray(res["Allocator.stage2_success"], bool) if "Allocator.stage2_success" in names
             else np.zeros(n, bool))
    failed = np.zeros(n, bool)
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


def report(results: dict[str, np.ndarray], summaries: dict[str, dict[str, Any]], figs: list[Path],
           out: Path) -> Path:
    """``out/report.md`` from every run whose results are in ``out``: each section from its runs."""
    a = analyse(results)
    lines = ["# Microraptor: the paper's simulation examples, reproduced through the FMU co-simulation", "",
             "Each run: the four FMUs (scenario, NDI controller, two-stage allocator, plant) of "
             "`build/ssp/<variant>.ssp`, our fixed-step Gauss-Seidel master at 100 Hz. Angles in deg, "
             "forces in N, positions in m. Every number below is computed from the runs' result files.",
             "", "## Runs and tracking", ""]
    rows = []
    for v in VARIANTS:
        if v.name not in results:
            continue
        tr, h = a["tracking"][v.name], a["health"][v.name]
        s = summaries.get(v.name, {})
        status = "completed" if not s or s.get("ok") else f"stopped: {s.get('error')}"
        rows.append([v.name, v.title, tr["rms"], tr["max"], tr["t_max"],
                     "none" if not a["limits"][v.name] else "; ".join(a["limits"][v.name]),
                     f"{h['vane_on_stop']:.1f}", f"{h['stage2_unmet']:.1f}", f"{h['solver_failed']:.1f}",
                     f"{s.get('wall', float('nan')):.1f} s" if s else "-", status])
    lines += [_md_table(["variant", "what", "position error RMS (m)", "max (m)", "at t (s)",
                         "effector limit violations", "vane on its stop (%)", "stage 2 unmet (%)",
                         "solver failed (%)", "wall time", "run"], rows), ""]
    for key, base, title in (("table2", "example1_strategy1", "Table 2: strategy 1"),
                             ("table3", "example1_strategy2", "Table 3: strategy 2")):
        lines += _example1_table_section(results, a, key, base, title)
    if "example2" in results:
        md, _ = compare_table(results["example2"], "table4")
        lines += ["## Table 4: Example 2 (simulated / paper / difference)", "", md, "",
                  *table4_differences(results["example2"]), ""]
    for k in ("example1_strategy1", "example1_strategy2"):
        c1 = a.get(f"C1_{k}")
        if c1:
            lines += [f"C1 ({k}, t = 193.3 s): thrust up {c1['thrust_up']:.2f} N + aerodynamic up "
                      f"{c1['aero_up']:.2f} N against m g = {c1['weight']:.2f} N (paper: thrust 48.8 N).", ""]
    for k, table in (("example1_strategy1", "table2"), ("example1_strategy2", "table3")):
        if k in results:
            lines += [f"C9 ({k}): {mirror_text(results[k], table)}", ""]
    lines += ["## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figs]
    lines += ["", "## What matches the paper and what does not", "", *conclusions(results, a)]
    p = out / "report.md"
    p.write_text("\n".join(lines) + "\n")
    return p


def _example1_table_section(results: dict[str, np.ndarray], a: dict[str, Any], key: str, base: str,
                            title: str) -> list[str]:
    """Table 2 or 3: the undisturbed and the disturbed run beside the paper, and which fits better."""
    runs = [(k, lab) for k, lab in ((base, "undisturbed"), (f"{base}_disturbed", "disturbed")) if k in results]
    if not runs:
        return []
    cols = PAPER[key]["columns"]
    header = ["t (s)"] + [f"{c} {' / '.join(lab for _, lab in runs)} / paper" for c in cols]
    body = []
    for prow in PAPER[key]["rows"]:
        sims = [table_rows(results[k], [prow[0]], cols)[0] for k, _ in runs]
        body.append([f"{prow[0]:g}"] + [" / ".join([*(f"{sim[j]:.2f}" for sim in sims), f"{prow[1 + j]:g}"])
                                         for j in range(len(cols))])
    out = [f"## {title} (simulated {' / '.join(lab for _, lab in runs)} / paper)", "", _md_table(header, body), ""]
    fits = {lab: a["fit"][(key, k)] for k, lab in runs}
    out.append("Sum over the rows of |simulated - paper|: " + "; ".join(
        f"{lab}: " + ", ".join(f"{c} {v:.2f}" for c, v in fit.items()) for lab, fit in fits.items()) + ".")
    if len(runs) == 2:
        better = [c for c in cols if fits["disturbed"][c] < fits["undisturbed"][c]]
        out.append(f"The disturbed run is the closer in {len(better)} of {len(cols)} quantities"
                   + (f" ({', '.join(better)})" if better else "") + ".")
        out.append(pair_difference_test(results[base], results[f"{base}_disturbed"], key))
    return [*out, ""]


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


def conclusions(results: dict[str, np.ndarray], a: dict[str, Any]) -> list[str]:
    """The report's closing findings, each sentence from the runs' numbers."""
    out = []
    tr = a["tracking"]
    if tr:
        worst = max(tr, key=lambda k: tr[k]["max"])
        out.append(f"- Tracking: position error RMS {min(v['rms'] for v in tr.values()):.2f}-"
                   f"{max(v['rms'] for v in tr.values()):.2f} m over the {len(tr)} runs, the largest error "
                   f"{tr[worst]['max']:.2f} m ({worst} at {tr[worst]['t_max']:.1f} s).")
    for base in ("example1_strategy1", "example1_strategy2"):
        d = f"{base}_disturbed"
        if base in tr and d in tr:
            out.append(f"- {base}: the Eq. 22 disturbance takes the error from {tr[base]['rms']:.2f} to "
                       f"{tr[d]['rms']:.2f} m RMS ({tr[d]['rms'] / tr[base]['rms']:.1f}x) and from "
                       f"{tr[base]['max']:.2f} to {tr[d]['max']:.2f} m at most.")
    for k in ("example1_strategy1", "example1_strategy2"):
        c1 = a.get(f"C1_{k}")
        if c1:
            out.append(f"- C1 ({k}, 193.3 s): the thrust holds {c1['thrust_up']:.1f} N of the {c1['weight']:.2f} N "
                       f"weight (paper 48.8 N), lift {c1['aero_up']:.1f} N.")
    if "example1_strategy2" in results:
        s2 = results["example1_strategy2"]
        lim = _limits()
        share = 100.0 * max(at(s2, "Plant.T_L", 193.3), at(s2, "Plant.T_R", 193.3)) / lim.T_max
        out.append(f"- Strategy 2 hovers at alpha {at(s2, 'Plant.alpha', 193.3) * DEG:.1f} deg (paper 84.15) with "
                   f"an engine at {share:.0f} % of {lim.T_max:g} N (paper 95-96 %) and the fan at "
                   f"{at(s2, 'Plant.T_F', 193.3):.2f} N (paper 1.73 N).")
    for (key, run), fit in a.get("fit", {}).items():
        if key == "table4":
            continue
        forces = sorted((c for c in fit if c.startswith("T_")), key=lambda c: -fit[c])
        angles = sorted((c for c in fit if not c.startswith("T_")), key=lambda c: -fit[c])
        out.append(f"- {key} against {run}: summed over the rows, the forces differ by "
                   + ", ".join(f"{c} {fit[c]:.1f}" for c in forces) + " N and the angles by "
                   + ", ".join(f"{c} {fit[c]:.1f}" for c in angles) + " deg.")
    for k, h in a["health"].items():
        if h["vane_on_stop"] > 2.0 or h["stage2_unmet"] > 2.0:
            out.append(f"- {k}: the vane sits on its stop {h['vane_on_stop']:.1f} % of the run and stage 2 misses "
                       f"its demand in {h['stage2_unmet']:.1f} % of the cycles; in {h['beyond_vane']:.1f} % of the "
                       "cycles stage 1 asked for more side force than the vane makes at the fan's thrust "
                       "(|Ty_c| > T_F sin 12 deg).")
    out += ["", "Why. The paper gives no aerodynamic data, inertia, geometry beyond Table 1, gains, actuator rates "
            "or sampling time; the vehicle data here are the derived and estimated set of docs/readings.md, and "
            "Example 2's path is a reading of the paper's words and Table 4 (docs/readings.md, section 6). The "
            "disturbance is random (seeded here), so the disturbed runs differ from the paper's in their details "
            "by construction."]
    return out


MIRROR_PAIRS = ((117.0, 260.2), (153.0, 224.0))
"""docs/readings.md C9: table times of the same reference speed (s)."""


def paper_rows(table: str) -> dict[float, dict[str, float]]:
    """The paper's Table ``table`` as ``{t: {column: value}}``."""
    cols = PAPER[table]["columns"]
    return {r[0]: dict(zip(cols, r[1:], strict=True)) for r in PAPER[table]["rows"]}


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


def mirror_text(res: np.ndarray, table: str) -> str:
    """C9 in numbers: at each mirror pair, the thrust difference along x (NED), m times the
    acceleration difference, and the engines' thrust difference in the paper's row pair."""
    rows = paper_rows(table)
    parts = []
    for t1, t2 in MIRROR_PAIRS:
        d = mirror_pair(res, t1, t2)
        paper = (rows[t2]["T_L"] + rows[t2]["T_R"]) - (rows[t1]["T_L"] + rows[t1]["T_R"])
        parts.append(f"{t2:g} s less {t1:g} s: thrust along x {d['thrust']:+.2f} N, m a {d['inertia']:+.2f} N "
                     f"(the path's {d['path']:+.2f} N), the rest {d['rest']:+.2f} N; the paper's T_L + T_R "
                     f"{paper:+.2f} N")
    return "; ".join(parts) + "."


def _kept_summaries(out: Path, new: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The run summaries on record in ``out/runs.json`` with ``new`` over them (written back)."""
    path = out / "runs.json"
    try:
        kept = json.loads(path.read_text()) if path.exists() else {}
    except (OSError, ValueError):
        kept = {}
    kept.update(new)
    if new:
        out.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".partial")
        tmp.write_text(json.dumps(kept, indent=1))
        tmp.replace(path)
    return kept


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orchestration.paper", description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", nargs="*", default=[v.name for v in VARIANTS],
                    help="variants to run (default: all)")
    ap.add_argument("--ssp-dir", type=Path, default=ROOT / "build" / "ssp")
    ap.add_argument("--out", type=Path, default=ROOT / "results")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-run", action="store_true", help="re-make figures and report from existing results")
    ap.add_argument("--resume", action="store_true",
                    help="run only the variants whose results are missing or were interrupted")
    ap.add_argument("--run-one", nargs=3, metavar=("ARCHIVE", "OUT", "SUMMARY"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.run_one:  # one co-simulation, for run_variants; a signal from the start stops it at a step
        from .interrupts import held

        archive, out, summary = a.run_one
        with held():
            Path(summary).write_text(json.dumps(_run_one(archive, out)))
        return 0
    known = {v.name: v for v in VARIANTS}
    bad = [n for n in a.variants if n not in known]
    if bad:
        print(f"paper: unknown variant(s) {', '.join(bad)}; known: {', '.join(known)}", file=sys.stderr)
        return 2
    chosen = [known[n] for n in a.variants]
    summaries: dict[str, dict[str, Any]] = {}
    if not a.skip_run:
        summaries, interrupted = run_variants(chosen, a.ssp_dir, a.out, a.workers, resume=a.resume)
        if interrupted is not None:
            kept = sum(1 for v in chosen if finished(a.out / f"{v.name}.parquet"))
            print(f"paper: interrupted: {kept} of {len(chosen)} co-simulations finished, results in {a.out}; "
                  "--resume runs the others", file=sys.stderr)
            return 128 + interrupted
    on_record = _kept_summaries(a.out, summaries)
    results = load_results(a.out, list(VARIANTS))  # every run on record: --variants re-runs only its own
    figs = figures(results, a.out)
    rep = report(results, on_record, figs, a.out)
    an = analyse(results)
    print(f"results in {a.out}: {len(results)} runs (Parquet), {len(figs)} figures, report {rep}")
    for k, tr in an["tracking"].items():
        print(f"  {k:32s} position error RMS {tr['rms']:7.3f} m, max {tr['max']:7.3f} m at {tr['t_max']:.1f} s")
    failed = [k for k, s in summaries.items() if not s["ok"]]
    for k in failed:
        print(f"  {k}: FAILED: {summaries[k]['error']}", file=sys.stderr)
    # A run stopped for leaving the physical envelope is a result (its rows up to then are in the
    # figures and the report); any other failure makes the job fail.
    errors = [k for k in failed if "diverged" not in str(summaries[k]["error"])]
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
