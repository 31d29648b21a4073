"""Mutation testing (cosmic-ray) of the modules where a silent error would mislead a user.

Each module is mutated in a copy of this checkout of its own (cosmic-ray edits the file on disk),
against the fast tests that cover it, with the interpreted back end (``MICRORAPTOR_CODEGEN=never``,
so no mutant recompiles C).  Modules run side by side, ``--jobs`` at a time; a module's session
(``build/mutation/<module>.sqlite``) is kept, so a second run resumes where the first stopped
(a module edited since is drawn afresh).

    python scripts/mutation.py                    # every module of MODULES
    python scripts/mutation.py --modules aero ahp # some
    python scripts/mutation.py --report           # the table of the sessions there are
    python scripts/mutation.py --rerun-survivors  # run the survivors again (after new tests)
    python scripts/mutation.py --sample 120       # at most 120 mutants a module, a seeded draw

Prints, per module: mutants, killed, equivalent, survived, timeouts and the kill rate;
``--survivors`` lists each surviving mutant (file, line, operator, ``--diffs`` its diff) to kill
with a test or to show equivalent.  A mutant shown equivalent (its outputs identical on the tests'
inputs, or the change unobservable by construction) is listed with the reason in
``scripts/mutation_equivalents.toml`` and counted apart: the rate is killed over killed plus
survived.  It takes long (hours for all modules on two cores): it is a script, not part of the
test suite.  ``--sample N`` runs at most N mutants a module: the mutants already run and a seeded
uniform draw of the pending ones; the others are marked not sampled (``--sample 0`` drops the
marks, so that a later run takes every mutant).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "build" / "mutation"
EQUIVALENTS = ROOT / "scripts" / "mutation_equivalents.toml"

# module -> (file, the fast tests that cover it)
MODULES: dict[str, tuple[str, tuple[str, ...]]] = {
    "aero": ("microraptor/aero.py", ("test_physics_independent", "test_plant_core")),
    "propulsion": ("microraptor/propulsion.py", ("test_plant_core", "test_physics_independent", "test_stage2")),
    "plant": ("microraptor/plant.py", ("test_plant_core", "test_physics_independent")),
    "frames": ("microraptor/frames.py", ("test_plant_core", "test_physics_independent", "test_ndi")),
    "stage1": ("microraptor/allocation/stage1.py", ("test_stage1", "test_allocation_optimality")),
    "stage2": ("microraptor/allocation/stage2.py", ("test_stage2", "test_allocation_optimality")),
    "ahp": ("microraptor/allocation/ahp.py", ("test_ahp",)),
    "limits": ("microraptor/allocation/limits.py", ("test_limits", "test_stage2", "test_allocation_optimality")),
    "ndi": ("microraptor/ndi.py", ("test_ndi",)),
    "ssp_bindings": ("orchestration/ssp/bindings.py", ("test_ssp_loader", "test_conformance_ssp")),
    "ssp_units_transformations": ("orchestration/ssp/records.py", ("test_ssp_loader", "test_conformance_ssp")),
    "ssp_connections": ("orchestration/ssp/connections.py", ("test_ssp_loader", "test_conformance_ssp")),
    "master_transfer": ("orchestration/algorithm.py", ("test_master",)),
}
# Replacing an arithmetic operator by a bitwise, shift, floor-division, modulo or matrix one makes
# float code raise at once: such mutants are killed by any test and only inflate the score, so they
# are filtered out (marked skipped) and the rate is over the arithmetic, comparison, boolean,
# constant and statement mutants that can leave a plausible wrong number.
TRIVIAL_OPERATORS = (r"core/ReplaceBinaryOperator_\w+_(BitAnd|BitOr|BitXor|LShift|RShift|FloorDiv|Mod|MatMult)$",
                     r"core/ReplaceBinaryOperator_(BitAnd|BitOr|BitXor|LShift|RShift|FloorDiv|Mod|MatMult)_\w+$")
NOT_SAMPLED = "not sampled"
SAMPLE_SEED = 0
COPY_IGNORE = shutil.ignore_patterns(".git", ".venv", "build", "results", "__pycache__", "*.pyc", "mutants")


def _config(module_file: str, tests: tuple[str, ...]) -> str:
    files = " ".join(f"tests/{t}.py" for t in tests)
    return (f'[cosmic-ray]\nmodule-path = "{module_file}"\ntimeout = 120.0\nexcluded-modules = []\n'
            f'test-command = "{sys.executable} -m pytest -x -q -p no:cacheprovider {files}"\n\n'
            '[cosmic-ray.distributor]\nname = "local"\n\n'
            '[cosmic-ray.filters.operators-filter]\nexclude-operators = [' + ", ".join(
                json.dumps(r) for r in TRIVIAL_OPERATORS) + ']\n')


def _fresh_if_changed(name: str) -> None:
    """Drop a session made on another version of its module: cosmic-ray finds a mutant as the n-th place
    its operator applies, so an edited module would get mutants meant for the old text."""
    module_file, _ = MODULES[name]
    session, stamp = OUT / f"{name}.sqlite", OUT / f"{name}.sha256"
    digest = hashlib.sha256((ROOT / module_file).read_bytes()).hexdigest()
    if session.exists() and stamp.exists() and stamp.read_text().strip() != digest:
        print(f"{name}: {module_file} changed since its session was made; drawing it afresh", flush=True)
        session.unlink()
    stamp.write_text(digest + "\n")


def _run(name: str, sample: int | None = None) -> str:
    module_file, tests = MODULES[name]
    session = OUT / f"{name}.sqlite"
    env = {**os.environ, "MICRORAPTOR_CODEGEN": "never", "HYPOTHESIS_PROFILE": "ci"}
    with tempfile.TemporaryDirectory(prefix=f"mutation_{name}_") as tmp:
        copy = Path(tmp) / "checkout"
        shutil.copytree(ROOT, copy, ignore=COPY_IGNORE)
        cfg = copy / "mutation.toml"
        cfg.write_text(_config(module_file, tests), encoding="utf-8")
        cr = [sys.executable, "-m", "cosmic_ray.cli"]
        if not session.exists():
            subprocess.run([*cr, "init", str(cfg), str(session)], cwd=copy, env=env, check=True)
            subprocess.run([sys.executable, "-m", "cosmic_ray.tools.filters.operators_filter", str(session),
                            str(cfg)], cwd=copy, env=env, check=True)
            base = subprocess.run([*cr, "baseline", str(cfg)], cwd=copy, env=env, capture_output=True, text=True)
            if base.returncode != 0:
                session.unlink()
                return f"{name}: the tests fail unmutated: {base.stdout[-500:]} {base.stderr[-500:]}"
        if sample is not None:
            _sample(name, sample)
        subprocess.run([*cr, "exec", str(cfg), str(session)], cwd=copy, env=env, check=True)
    return f"{name}: done"


def _rerun_survivors(name: str) -> None:
    """Make a session's survivors pending again, so that the next run tries them with today's tests."""
    session = OUT / f"{name}.sqlite"
    if session.exists():
        with sqlite3.connect(session) as db:
            db.execute("DELETE FROM work_results WHERE test_outcome = 'SURVIVED'")


def _sample(name: str, n: int) -> None:
    """Leave at most ``n`` mutants of a session to run: those run already, then a seeded draw of the rest."""
    session = OUT / f"{name}.sqlite"
    if not session.exists():
        return
    with sqlite3.connect(session) as db:
        db.execute("DELETE FROM work_results WHERE output = ?", (NOT_SAMPLED,))
        if n <= 0:
            return
        ran = db.execute("SELECT COUNT(*) FROM work_results WHERE worker_outcome != 'SKIPPED'").fetchone()[0]
        pending = [j for (j,) in db.execute(
            "SELECT s.job_id FROM mutation_specs s LEFT JOIN work_results r ON r.job_id = s.job_id "
            "WHERE r.job_id IS NULL ORDER BY s.module_path, s.start_pos_row, s.operator_name, s.occurrence")]
        keep = set(random.Random(SAMPLE_SEED).sample(pending, max(0, min(len(pending), n - ran))))
        db.executemany("INSERT INTO work_results (worker_outcome, output, test_outcome, diff, job_id) "
                       "VALUES ('SKIPPED', ?, NULL, NULL, ?)", [(NOT_SAMPLED, j) for j in pending if j not in keep])


def _mutated_line(diff: str) -> str:
    """The mutant's new line, as its diff shows it (what an equivalence entry names)."""
    return next((ln[1:].strip() for ln in diff.splitlines() if ln.startswith("+") and not ln.startswith("+++")), "")


def _equivalents() -> dict[tuple[str, str, int], dict]:
    if not EQUIVALENTS.exists():
        return {}
    entries = tomllib.loads(EQUIVALENTS.read_text(encoding="utf-8")).get("equivalent", [])
    return {(e["module"], e["operator"], int(e["occurrence"])): e for e in entries}


def _outcomes(session: Path) -> list[dict]:
    dump = subprocess.run([sys.executable, "-m", "cosmic_ray.cli", "dump", str(session)], capture_output=True,
                          text=True, check=True).stdout
    out = []
    for line in dump.splitlines():
        job, result = json.loads(line)
        mutation, result = job["mutations"][0], result or {}
        out.append({"module": mutation["module_path"], "line": mutation["start_pos"][0],
                    "operator": mutation["operator_name"], "occurrence": mutation["occurrence"],
                    "outcome": result.get("test_outcome"), "worker": result.get("worker_outcome"),
                    "diff": result.get("diff") or "", "sampled_out": result.get("output") == NOT_SAMPLED})
    return out


def report(names: list[str], survivors: bool, diffs: bool) -> None:
    equivalents = _equivalents()
    print(f"{'module':28s} {'mutants':>8s} {'sampled':>8s} {'killed':>7s} {'equiv':>6s} {'survived':>9s} "
          f"{'timeout':>8s} {'pending':>8s} {'kill %':>7s}")
    for name in names:
        session = OUT / f"{name}.sqlite"
        if not session.exists():
            continue
        every = [r for r in _outcomes(session) if r["worker"] != "skipped" or r["sampled_out"]]
        rows = [r for r in every if not r["sampled_out"]]
        killed = sum(r["outcome"] == "killed" for r in rows)
        timeout = sum(r["worker"] == "timeout" for r in rows)
        pending = sum(r["outcome"] is None and r["worker"] != "timeout" for r in rows)
        survived, equivalent, stale = [], [], []
        for r in (r for r in rows if r["outcome"] == "survived"):
            entry = equivalents.get((r["module"], r["operator"], r["occurrence"]))
            if entry is None:
                survived.append(r)
            elif entry["mutated"] != _mutated_line(r["diff"]):  # the module changed since the entry
                stale.append(r)
            else:
                equivalent.append(r)
        survived += stale
        caught = killed + timeout
        rate = 100.0 * caught / (caught + len(survived)) if caught + len(survived) else float("nan")
        print(f"{name:28s} {len(every):8d} {len(rows):8d} {killed:7d} {len(equivalent):6d} {len(survived):9d} "
              f"{timeout:8d} {pending:8d} {rate:7.1f}")
        if survivors:
            for r in survived:
                tag = " (its equivalence entry names another line: check it again)" if r in stale else ""
                print(f"    survived: {r['module']}:{r['line']} {r['operator']} #{r['occurrence']}{tag}")
                if diffs:
                    print("      " + r["diff"].replace("\n", "\n      "))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", nargs="*", choices=list(MODULES), default=list(MODULES))
    ap.add_argument("--jobs", type=int, default=2, help="modules mutated side by side")
    ap.add_argument("--report", action="store_true", help="only print the table of the sessions there are")
    ap.add_argument("--survivors", action="store_true", help="list every surviving mutant")
    ap.add_argument("--diffs", action="store_true", help="with --survivors: each survivor's diff")
    ap.add_argument("--rerun-survivors", action="store_true", help="run the survivors again with today's tests")
    ap.add_argument("--sample", type=int, default=None, metavar="N",
                    help="run at most N mutants a module (a seeded draw); 0: every mutant")
    a = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    for name in a.modules:
        if not a.report:
            _fresh_if_changed(name)
        if a.sample is not None:  # before the rerun, so that known survivors count as run and stay in
            _sample(name, a.sample)
        if a.rerun_survivors:
            _rerun_survivors(name)
    if not a.report:
        with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as pool:
            for line in pool.map(lambda name: _run(name, a.sample), a.modules):
                print(line, flush=True)
    report(a.modules, a.survivors, a.diffs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
