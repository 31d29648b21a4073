"""Run an SSP system with libcosim (the Open Simulation Platform engine, ``libcosimpy``).

A second, independent co-simulation engine for the same SSD: it reads the
libcosim subset our SSDs keep to, loads the FMUs with its own FMI library and
steps them with its fixed-step (Jacobi-type) algorithm.  Used to show that the
FMUs and SSDs work outside our master, and to benchmark against it.

    python -m orchestration.libcosim_run SSP_DIR STOP_TIME OUT.npz [Element.variable ...]

``SSP_DIR`` is an unpacked archive (``build/ssp/<variant>/``).  Samples are taken at
every step.  The process must not have imported the checkout's core (the FMUs
refuse to share an interpreter with it).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

NS = 1_000_000_000


def run(ssp_dir: str | Path, stop_time: float, variables: list[str], step_size: float = 0.01
        ) -> dict[str, np.ndarray]:
    """Simulate with libcosim; return ``{"time": ..., "Element.variable": ...}`` and ``"wall"``."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    t0 = time.perf_counter()
    h = int(round(step_size * NS))
    n = int(round(stop_time * NS)) // h
    ex = CosimExecution.from_ssp_file(ssp_path=str(ssp_dir), step_size=h)
    obs = CosimObserver.create_time_series(buffer_size=n + 2)
    ex.add_observer(obs)
    index = {(i.name.decode() if isinstance(i.name, bytes) else i.name): i.index for i in ex.slave_infos()}
    refs = []
    for full in variables:
        element, var = full.split(".", 1)
        if element not in index:
            raise SystemExit(f"libcosim: no component {element!r} in {ssp_dir}")
        vs = {(v.name.decode() if isinstance(v.name, bytes) else v.name): v.reference
              for v in ex.slave_variables(index[element])}
        if var not in vs:
            raise SystemExit(f"libcosim: component {element!r} has no variable {var!r}")
        refs.append((full, index[element], vs[var]))
        obs.start_time_series(index[element], vs[var], CosimVariableType.REAL)
    ex.simulate_until(target_time=n * h)
    wall = time.perf_counter() - t0
    out: dict[str, np.ndarray] = {}
    for full, si, vr in refs:
        samples = obs.time_series_real_samples(slave_index=si, value_reference=vr, from_step=0,
                                               sample_count=n + 1)
        # libcosimpy returns (sample times in ns, step numbers, values)
        out[full] = np.asarray(samples[2], dtype=float)
        out["time"] = np.asarray(samples[0], dtype=float) / NS
    out["wall"] = np.array(wall)
    return out


def main(argv: list[str] | None = None) -> int:
    a = sys.argv[1:] if argv is None else argv
    if len(a) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    res = run(a[0], float(a[1]), a[3:])
    np.savez(a[2], **res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
