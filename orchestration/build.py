"""``microraptor build``: every FMU of the checkout, then the SSP archives of the paper's variants.

The FMU build (:mod:`fmus.build`) makes FMUs and nothing else, then their native twins
(:mod:`fmus.build_native`, into ``<fmu-out>/native``; skipped with one warning line where no C
compiler exists); packing them with
the SSDs and SSV files of ``ssp/`` into ``build/ssp/<variant>.ssp`` (and an
unpacked copy beside each) is the orchestration's (:func:`orchestration.variants.pack`), and so is
``build/ssp/<variant>_native.ssp``, the same system with the four twins, where they were built.

    microraptor build [--fmu-out build/fmus] [--ssp-out build/ssp]
    python -m orchestration.build ...        # the same
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from .variants import COMPONENTS, NATIVE_SUFFIX, ROOT, pack


def build(fmu_out: Path = ROOT / "build" / "fmus", ssp_out: Path = ROOT / "build" / "ssp",
          quiet: bool = False) -> tuple[list[Path], list[Path]]:
    """Build every FMU into ``fmu_out``, then pack the archives into ``ssp_out``; return both lists."""
    from fmus.build import build_all  # stages the core in processes of its own: none is imported here
    from fmus.build_native import build_twins

    fmus = build_all(fmu_out, quiet=quiet)
    twins = build_twins(fmu_out, fmu_out / "native", quiet=quiet)
    archives = pack(fmu_out, ssp_out)
    if {p.stem for p in twins} >= set(COMPONENTS):
        archives += pack(fmu_out / "native", ssp_out, suffix=NATIVE_SUFFIX)
    fmus += twins
    if not quiet:
        for a in archives:
            print(f"packed {a.relative_to(ROOT) if a.is_relative_to(ROOT) else a}")
    return fmus, archives


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fmu-out", type=Path, default=ROOT / "build" / "fmus", help="folder of the FMUs")
    p.add_argument("--ssp-out", type=Path, default=ROOT / "build" / "ssp", help="folder of the SSP archives")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orchestration.build", description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    a = ap.parse_args(argv)
    build(a.fmu_out, a.ssp_out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
