"""The paper's printed numbers (Tables 2-4, ``paper_data.toml``) and the table times the analysis reads at."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
PAPER = tomllib.loads((Path(__file__).with_name("paper_data.toml")).read_text())
TABLE_TIMES_1 = [row[0] for row in PAPER["table2"]["rows"]]
TABLE_TIMES_2 = [row[0] for row in PAPER["table4"]["rows"]]
DEG = 180.0 / math.pi
_DEG_COLS = {"alpha", "beta", "mu", "delta_L", "delta_R", "delta_F"}


MIRROR_PAIRS = ((117.0, 260.2), (153.0, 224.0))
"""docs/readings.md C9: table times of the same reference speed (s)."""


def paper_rows(table: str) -> dict[float, dict[str, float]]:
    """The paper's Table ``table`` as ``{t: {column: value}}``."""
    cols = PAPER[table]["columns"]
    return {r[0]: dict(zip(cols, r[1:], strict=True)) for r in PAPER[table]["rows"]}


def md_table(header: list[str], rows: list[list[Any]]) -> str:
    """A Markdown table; floats with three decimals."""

    def fmt(v: Any) -> str:
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(out)
