"""The test review's deliberate faults stay caught: each one, made in a copy, fails the test named for it.

The faults (a flipped Cn_beta, a flipped unit offset, a halved drag term, a mispriced stage-1
thrust, changed AHP judgements, a master dropping Boolean connections) once passed the whole
suite; ``scripts/faults.py`` makes each and runs its test.  A test weakened later shows here.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_review_fault_fails_its_named_test() -> None:
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "faults.py")], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.count("caught") >= 9, run.stdout
