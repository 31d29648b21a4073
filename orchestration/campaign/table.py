"""A campaign's results table: one Parquet row a run, the campaign's identity in the schema metadata.

Shared by the campaign (which writes it as rows come) and its report (which reads it).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

TABLE_VERSION = "1"
"""``microraptor.campaign_table`` of the tables this version writes."""


def write_table(rows: Sequence[Mapping[str, Any]], path: str | Path,
                campaign: Any = None, status: str = "complete") -> Path:
    """Write the rows (one per run) as one Parquet table; the campaign (a dataclass) in the schema metadata.

    ``status`` (``microraptor.campaign_status``) says whether every planned run is in it.
    The file is written under a temporary name and moved into place: never half-written.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols: dict[str, list[Any]] = {}
    for r in rows:
        for k in r:
            cols.setdefault(k, [])
    for r in rows:
        for k, lst in cols.items():
            lst.append(r.get(k))
    arrays = {}
    for k, vals in cols.items():
        try:
            arrays[k] = pa.array(vals)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            arrays[k] = pa.array([None if v is None else str(v) for v in vals])
    table = pa.table(arrays)
    meta = {"microraptor.campaign_table": TABLE_VERSION, "microraptor.campaign_status": status}
    if campaign is not None:
        meta["microraptor.campaign"] = json.dumps(dataclasses.asdict(campaign), sort_keys=True)
    table = table.replace_schema_metadata(meta)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    pq.write_table(table, str(tmp))
    os.replace(tmp, p)
    return p


def read_table(path: str | Path) -> list[dict[str, Any]]:
    """Read a results table back as rows (dicts), in run-id order."""
    import pyarrow.parquet as pq

    rows = pq.read_table(str(path)).to_pylist()
    return sorted(rows, key=lambda r: r["run_id"])
