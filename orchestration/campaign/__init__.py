"""Campaigns: many co-simulations of one system, each a Dask task, gathered into one results table.

A *campaign* names a system (SSD folder, ``.ssd`` file or ``.ssp`` archive),
the parameter *dispersions* (random or swept values of ``Element.parameter``
names), the *variants* to compare (parameter sets such as the two weight
strategies), the number of runs per variant and the metrics to compute.  Every
variant runs the same dispersion samples (common random numbers), so the
variants are compared pairwise, sample by sample.

The campaign file (TOML), reproducibility (seeds, the environment a row records, replay) and
execution on Dask are documented in ``docs/campaigns.md``; :func:`replay` reproduces a row,
:func:`run_environment` says what a row records of its process.
"""

from .cli import (
    add_parser,
    main,
)
from .client import (
    NANNY_ENVIRONMENT,
    local_cluster,
    run_campaign,
)
from .environment import (
    environment_differences,
    recorded_environment,
    run_environment,
)
from .metrics import (
    compute_metrics,
)
from .plan import (
    Plan,
    plan,
    run_seed,
)
from .records import (
    DISTRIBUTIONS,
    FAILURES,
    MODES,
    REPLAY_ENVIRONMENT,
    SIDES,
    SOLVER_ENVIRONMENT,
    STATUS_ENDED_EARLY,
    STATUS_FAILED,
    STATUS_OK,
    STATUS_TIMEOUT,
    THREAD_ENVIRONMENT,
    VERSIONED_PACKAGES,
    WALL_CLOCK_COLUMNS,
    WALL_CLOCK_SIGNAL_SUFFIXES,
    Campaign,
    CampaignError,
    CampaignResult,
    Dispersion,
    Metrics,
    ReplayWarning,
    RunSpec,
    Saturation,
    Value,
    Variant,
)
from .replay import (
    replay,
    same_metrics,
    wall_clock_columns,
)
from .spec import (
    campaign_from_dict,
    load_campaign,
    positive_seconds,
)
from .table import (
    TABLE_VERSION,
    read_table,
    write_table,
)
from .worker import (
    RUN_STARTED,
    execute_run,
    failed_row,
)

__all__ = [
    "Campaign",
    "CampaignError",
    "CampaignResult",
    "DISTRIBUTIONS",
    "Dispersion",
    "FAILURES",
    "MODES",
    "Metrics",
    "NANNY_ENVIRONMENT",
    "Plan",
    "REPLAY_ENVIRONMENT",
    "RUN_STARTED",
    "ReplayWarning",
    "RunSpec",
    "SIDES",
    "SOLVER_ENVIRONMENT",
    "STATUS_ENDED_EARLY",
    "STATUS_FAILED",
    "STATUS_OK",
    "STATUS_TIMEOUT",
    "Saturation",
    "TABLE_VERSION",
    "THREAD_ENVIRONMENT",
    "VERSIONED_PACKAGES",
    "Value",
    "Variant",
    "WALL_CLOCK_COLUMNS",
    "WALL_CLOCK_SIGNAL_SUFFIXES",
    "add_parser",
    "campaign_from_dict",
    "compute_metrics",
    "environment_differences",
    "execute_run",
    "failed_row",
    "load_campaign",
    "local_cluster",
    "main",
    "plan",
    "positive_seconds",
    "read_table",
    "recorded_environment",
    "replay",
    "run_campaign",
    "run_environment",
    "run_seed",
    "same_metrics",
    "wall_clock_columns",
    "write_table",
]
