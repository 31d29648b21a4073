"""Write the two weight strategies of the paper as SSV parameter sets of the Allocator FMU.

Usage::

    python fmus/allocator/strategy_ssv.py [OUT_DIR]     # default: ssp/

Each file sets every allocation parameter of the Allocator FMU (flat names of
:func:`microraptor.allocation.config.flat_table`) to the values of one strategy
of ``microraptor/data/allocation.toml``; the tests check the committed files
against this generator.
"""

from __future__ import annotations

import sys
from pathlib import Path

from microraptor.allocation.config import default_config, flat_table
from orchestration.ssd_writer import write_ssv

STRATEGIES = {"strategy1": "allocator_strategy1.ssv", "strategy2": "allocator_strategy2.ssv"}
ROOT = Path(__file__).resolve().parent.parent.parent


def strategy_values(strategy: str) -> dict[str, float]:
    return {p.name: float(p.value) for p in flat_table(default_config(), strategy)}


def write_all(out_dir: Path) -> list[Path]:
    return [write_ssv(f"Allocator {name}", strategy_values(name), out_dir / fname)
            for name, fname in STRATEGIES.items()]


if __name__ == "__main__":
    for p in write_all(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "ssp"):
        print(p)
