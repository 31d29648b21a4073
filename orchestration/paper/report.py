"""The Markdown report: the tables beside the paper's, the cross-checks, the conclusions, computed from the runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..variants import VARIANTS
from .analysis import (
    _limits,
    analyse,
    at,
    compare_table,
    mirror_pair,
    pair_difference_test,
    table4_differences,
    table_rows,
)
from .tables import DEG, MIRROR_PAIRS, PAPER, md_table, paper_rows


# --------------------------------------------------------------------------- report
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
    lines += [md_table(["variant", "what", "position error RMS (m)", "max (m)", "at t (s)",
                         "commands beyond a limit", "vane on its stop (%)", "stage 2 unmet (%)",
                         "solver status not OK (%)", "wall time", "run"], rows), ""]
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
    out = [f"## {title} (simulated {' / '.join(lab for _, lab in runs)} / paper)", "", md_table(header, body), ""]
    fits = {lab: a["fit"][(key, k)] for k, lab in runs}
    out.append("Sum over the rows of |simulated - paper|: " + "; ".join(
        f"{lab}: " + ", ".join(f"{c} {v:.2f}" for c, v in fit.items()) for lab, fit in fits.items()) + ".")
    if len(runs) == 2:
        better = [c for c in cols if fits["disturbed"][c] < fits["undisturbed"][c]]
        out.append(f"The disturbed run is the closer in {len(better)} of {len(cols)} quantities"
                   + (f" ({', '.join(better)})" if better else "") + ".")
        out.append(pair_difference_test(results[base], results[f"{base}_disturbed"], key))
    return [*out, ""]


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
