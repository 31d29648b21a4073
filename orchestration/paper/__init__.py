"""Reproduce the paper's simulation examples through the FMU co-simulation: runs, figures, tables, report.

``python -m orchestration.paper`` runs the SSP archives of ``build/ssp/``
(Example 1 with strategy 1 and strategy 2, each with and without the Eq. 22
disturbance, and Example 2) through our master, each in a process of its own
(the FMUs are Python code: one interpreter per co-simulation), writes one
Parquet file per run, then the paper's figures (PNG), Tables 2-4 beside the
paper's values, the cross-checks of docs/readings.md and a Markdown report under
``results/``.

The analysis (this process) uses the pure core for physics (Eq. 14 thrust
vector, aerodynamic lift); it never loads an FMU, so it may import the core.
"""

from .analysis import (
    VANE_STOP_MARGIN,
    Limits,
    allocation_health,
    analyse,
    at,
    compare_table,
    force_balance,
    limit_violations,
    mirror_pair,
    pair_difference_test,
    table4_differences,
    table_fit,
    table_rows,
    tracking,
    vertical_balance,
)
from .cli import (
    main,
)
from .figures import (
    FIG8_MIN_Y_SPAN,
    attitude_figure,
    figures,
)
from .report import (
    conclusions,
    mirror_text,
    report,
)
from .runs import (
    finished,
    load_results,
    run_variants,
)
from .tables import (
    DEG,
    MIRROR_PAIRS,
    PAPER,
    ROOT,
    TABLE_TIMES_1,
    TABLE_TIMES_2,
    md_table,
    paper_rows,
)

__all__ = [
    "DEG",
    "FIG8_MIN_Y_SPAN",
    "Limits",
    "MIRROR_PAIRS",
    "PAPER",
    "ROOT",
    "TABLE_TIMES_1",
    "TABLE_TIMES_2",
    "VANE_STOP_MARGIN",
    "allocation_health",
    "analyse",
    "at",
    "attitude_figure",
    "compare_table",
    "conclusions",
    "figures",
    "finished",
    "force_balance",
    "limit_violations",
    "load_results",
    "main",
    "md_table",
    "mirror_pair",
    "mirror_text",
    "pair_difference_test",
    "paper_rows",
    "report",
    "run_variants",
    "table4_differences",
    "table_fit",
    "table_rows",
    "tracking",
    "vertical_balance",
]
