"""The paper's figures (Fig. 8-15) drawn from the runs, each beside what the paper shows."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .analysis import at
from .tables import DEG, TABLE_TIMES_1, TABLE_TIMES_2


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
