"""The deliberate faults of the test review, each made in a copy of this checkout, and the test named to catch it.

Each fault once passed the whole suite (the loop cancels a wrong sign in the aerodynamic model,
the controller inverting the same model) or was caught only by accident.  Here each is written
into a scratch copy and the one test named for it is run: it must fail.

    python scripts/faults.py            # every fault
    python scripts/faults.py Cn_beta    # those whose name contains a word

Exit status 1 when a fault passes its test.  Interpreted back end, no FMU built: seconds.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# name, file, the text replaced, its faulty replacement, the test that must catch it
FAULTS = [
    ("Cn_beta sign", "microraptor/aero.py", "a.Cn_beta * beta", "-a.Cn_beta * beta",
     "tests/test_physics_independent.py::test_a_sideslip_alone_gives_the_data_s_side_force_roll_and_yaw"),
    ("degC->K offset sign", "orchestration/ssp/records.py",
     "self.source.factor * value + self.source.offset", "self.source.factor * value - self.source.offset",
     "tests/test_conformance_ssp.py::test_units_with_an_offset_convert_as_temperatures_do"),
    ("drag alpha term halved", "microraptor/aero.py", "a.CD_s2 * sa * sa", "0.5 * a.CD_s2 * sa * sa",
     "tests/test_physics_independent.py::test_lift_and_drag_at_a_known_angle_of_attack"),
    ("stage 1 Tz priced with Tx's weight", "microraptor/allocation/_problems.py", "w[8] * Tz ** 2", "w[6] * Tz ** 2",
     "tests/test_allocation_optimality.py::test_stage1_answer_meets_the_first_order_conditions_of_eq7"),
    ("strategy 1 judgement 5 -> 4 (Eq. 9)", "microraptor/data/allocation.toml",
     "group = [[1.0, 5.0, 2.5], [0.2, 1.0, 0.5], [0.4, 2.0, 1.0]]",
     "group = [[1.0, 4.0, 2.5], [0.25, 1.0, 0.5], [0.4, 2.0, 1.0]]",
     "tests/test_ahp.py::test_eq13_weights_of_strategy1"),
    ("strategy 2 judgement of S3 over S1 changed", "microraptor/data/allocation.toml",
     "group = [[1.0, 5.0, 0.0375], [0.2, 1.0, 0.0075], [26.666666666666668, 133.33333333333334, 1.0]]",
     "group = [[1.0, 5.0, 0.05], [0.2, 1.0, 0.01], [20.0, 100.0, 1.0]]",
     "tests/test_ahp.py::test_strategy2_weight_ratios"),
    ("lateral manoeuvre judgement 3 -> 2", "microraptor/data/allocation.toml",
     "S2 = [[1.0, 3.0, 3.0], [0.3333333333333333, 1.0, 1.0], [0.3333333333333333, 1.0, 1.0]]\n\n# Strategy 2",
     "S2 = [[1.0, 2.0, 2.0], [0.5, 1.0, 1.0], [0.5, 1.0, 1.0]]\n\n# Strategy 2",
     "tests/test_ahp.py::test_the_lateral_manoeuvre_prices_beta_and_mu_a_third_of_alpha"),
    ("geometric mean -> arithmetic mean", "microraptor/allocation/ahp.py",
     "return np.exp(np.log(a).mean(axis=1))", "return a.mean(axis=1)",
     "tests/test_ahp.py::test_priorities_are_normalised_row_geometric_means_for_an_inconsistent_matrix"),
    ("master drops Boolean connections", "orchestration/algorithm.py",
     "        for lk in links:\n", "        for lk in [lk for lk in links if lk.dst_var.type != 'Boolean']:\n",
     "tests/test_master.py::test_boolean_and_integer_connections_carry_their_values"),
]


def main(words: list[str]) -> int:
    missed = 0
    with tempfile.TemporaryDirectory(prefix="faults_") as tmp:
        copy = Path(tmp) / "checkout"
        shutil.copytree(ROOT, copy,
                        ignore=shutil.ignore_patterns(".git", ".venv", "build", "results", "__pycache__"))
        env = {**os.environ, "MICRORAPTOR_CODEGEN": "never"}
        for name, file, old, new, test in FAULTS:
            if words and not any(w in name for w in words):
                continue
            path = copy / file
            original = path.read_text(encoding="utf-8")
            if original.count(old) != 1:
                print(f"STALE   {name}: the text to replace is not once in {file}")
                missed += 1
                continue
            path.write_text(original.replace(old, new), encoding="utf-8")
            run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", test],
                                 cwd=copy, env=env, capture_output=True, text=True)
            path.write_text(original, encoding="utf-8")
            caught = run.returncode != 0
            missed += not caught
            print(f"{'caught' if caught else 'MISSED'}  {name}  by {test}")
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
