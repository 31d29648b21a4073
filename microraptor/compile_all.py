"""Compile the core's generated C at its defaults: plant step, controller cycle, allocation solvers and cycle.

    python -m microraptor.compile_all [--out DIR]      # default: the user cache

The FMU build runs it on a staged copy of the core and bundles what it writes, so the FMUs need
no C compiler where they run.  It knows the plant, the controller and the allocation;
:mod:`microraptor.codegen`, the library it uses, knows none of them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .aero import default_aero
from .allocation._problems import stage1_nlp, stage2_nlp_fan_off, stage2_nlp_fan_on
from .allocation.backends.casadi_codegen import library_for
from .allocation.backends.casadi_sqp import solver_options
from .allocation.config import default_config
from .allocation.cycle import cycle_libraries
from .codegen import CodegenUnavailable, cache_dir
from .ndi import cycle_library
from .plant import plant_step_library


def allocation_libraries(out: Path) -> list[Path]:
    """Compile the allocation stages' solvers (default aero model and options) into ``out``."""
    opts = solver_options(default_config().casadi_options)
    return [library_for(nlp, opts, compile_into=out)[1]
            for nlp in (stage1_nlp(default_aero), stage2_nlp_fan_on(), stage2_nlp_fan_off())]


def compile_defaults(out: Path) -> list[Path]:
    """Compile the default libraries into ``out``: plant step, controller cycle, allocation solvers and
    the allocation cycle's two halves."""
    return [plant_step_library(5, compile_into=out), cycle_library(compile_into=out), *allocation_libraries(out),
            *cycle_libraries(default_config(), compile_into=out)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m microraptor.compile_all",
                                 description="Compile the plant step and allocation solvers (generated C).")
    ap.add_argument("--out", type=Path, default=cache_dir(), help="target directory (default: the user cache)")
    args = ap.parse_args(argv)
    try:
        for p in compile_defaults(args.out):
            print(p)
    except CodegenUnavailable as exc:
        print(f"error: {exc}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
