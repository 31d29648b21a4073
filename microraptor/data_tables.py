"""The data files of ``data/`` and their flat names: one reading for the vehicle, the controller and the scenario.

Each file is a TOML document of groups of entries ``{value, unit, source}``; an entry is known by
its flat name ``group.key`` (the FMU parameter's name) and held in SI: angles written in deg are
converted to rad on reading.  A record of records (one frozen dataclass a group) is made from and
turned back into flat values here.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from importlib import resources
from typing import Any

from .errors import ParameterError

UNIT_TO_SI = {"deg": math.pi / 180.0, "deg/s": math.pi / 180.0}
"""Factor from a unit the data files may use to its SI unit (absent: the unit is SI)."""

SI_UNIT = {"deg": "rad", "deg/s": "rad/s"}


@dataclass(frozen=True)
class ParamInfo:
    """Metadata of one data entry (SI value, SI unit, source)."""

    name: str
    value: float
    unit: str
    source: str


def read_document(filename: str) -> dict[str, Any]:
    """The TOML document ``data/<filename>`` of this copy of the core."""
    return tomllib.loads(resources.files(__package__).joinpath(f"data/{filename}").read_text("utf-8"))


def read_data_table(filename: str, groups: Sequence[str]) -> tuple[ParamInfo, ...]:
    """Entries ``{value, unit, source}`` of ``data/<filename>`` as SI :class:`ParamInfo`, in file order."""
    doc = read_document(filename)
    out = []
    for group in groups:
        if group not in doc:
            raise ParameterError(f"{filename}: group [{group}] missing")
        for key, entry in doc[group].items():
            unit = entry["unit"]
            out.append(ParamInfo(f"{group}.{key}", float(entry["value"]) * UNIT_TO_SI.get(unit, 1.0),
                                 SI_UNIT.get(unit, unit), entry["source"]))
    return tuple(out)


def records_from_flat(group_types: Mapping[str, type], flat: Mapping[str, float], what: str) -> dict[str, Any]:
    """One frozen record per group from flat ``group.key`` values, all finite (their other conditions
    are the record's checks: :func:`refuse_violated`)."""
    out: dict[str, Any] = {}
    for group, cls in group_types.items():
        kw = {}
        for f in fields(cls):
            key = f"{group}.{f.name}"
            if key not in flat:
                raise ParameterError(f"{what} parameter '{key}' missing")
            val = float(flat[key])
            if not math.isfinite(val):
                raise ParameterError(f"{what} parameter '{key}' = {val} is not finite")
            kw[f.name] = val
        out[group] = cls(**kw)
    return out


Check = tuple[Any, str, str | None]
"""``(violated, message, about)``: ``violated`` is true (nonzero) where the data are refused, built
from floats or CasADi symbols alike; ``about`` names the flat parameter whose value the message's
``{value}`` shows (or is None)."""


def positive_checks(record: Any, group_types: Mapping[str, type], positive: Iterable[str], what: str) -> list[Check]:
    """The checks that the flat parameters ``positive`` of a record of records are > 0, in field order."""
    keys = set(positive)
    return [(getattr(getattr(record, group), f.name) <= 0.0, f"{what} parameter '{key}' = {{value}} must be > 0", key)
            for group, cls in group_types.items() for f in fields(cls)
            if (key := f"{group}.{f.name}") in keys]


def refuse_violated(checks: Iterable[Check], flat: Mapping[str, float]) -> None:
    """Raise :class:`ParameterError` with the message of the first violated check (floats)."""
    for violated, message, about in checks:
        if violated:
            raise ParameterError(message.format(value=flat[about]) if about else message)


def flat_of(record: Any, group_types: Mapping[str, type]) -> dict[str, float]:
    """Flat ``{"group.key": value}`` of a record of records."""
    out: dict[str, float] = {}
    for group in group_types:
        rec = getattr(record, group)
        for f in fields(rec):
            out[f"{group}.{f.name}"] = float(getattr(rec, f.name))
    return out


__all__ = ["Check", "ParamInfo", "SI_UNIT", "UNIT_TO_SI", "flat_of", "positive_checks", "read_data_table",
           "read_document", "records_from_flat", "refuse_violated"]
