"""Run the in-process reference loop of a variant and save its columns (``python reference_run.py V T OUT``).

Run as a fresh process by the tests, so that it sees the same environment (thread counts of the
numerical libraries and the like) as the FMU co-simulation it is compared with.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    from microraptor.closed_loop import ReferenceLoop
    from orchestration.ssp import load_ssv
    from orchestration.variants import variant

    name, stop, out = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    v = variant(name)
    pars = {c: {p.name: p.value for p in load_ssv(ROOT / "ssp" / f)} for c, f in v.parameter_sets.items()}
    r = ReferenceLoop(pars).run(stop)
    np.savez(out, time=r.time, **{k.replace(".", "__"): a for k, a in r.columns.items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
