"""Element paths and column names (SSP 1.0 section 5.3), time in integer nanoseconds, closest-name hints."""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from decimal import Decimal, InvalidOperation
from typing import Any

from orchestration.errors import SspError


def did_you_mean(name: str, candidates: Iterable[str]) -> str:
    """``"; did you mean 'vx0'?"`` for the closest of ``candidates`` to ``name`` (difflib, ignoring case), or ``""``."""
    folded: dict[str, str] = {}
    for c in candidates:
        folded.setdefault(c.lower(), c)
    close = [folded[m] for m in difflib.get_close_matches(name.lower(), list(folded), n=3, cutoff=0.6)]
    if not close:
        return ""
    quoted = [repr(c) for c in close]
    listed = quoted[0] if len(quoted) == 1 else f"{', '.join(quoted[:-1])} or {quoted[-1]}"
    return f"; did you mean {listed}?"


# --------------------------------------------------------------------------- names
def quote_name(name: str) -> str:
    """An element name as written in a path: as is, or in double quotes (a quote inside doubled).

    A name is quoted when it holds a ``.`` or a ``"`` (or is empty): ``Plant`` stays
    ``Plant``, ``wing.left`` becomes ``"wing.left"``, and a quote in a name is written twice.
    """
    if name == "" or "." in name or '"' in name:
        return '"' + name.replace('"', '""') + '"'
    return name


def element_path_name(path: Sequence[str]) -> str:
    """The flat name of a nested element: its element names from the top-level system, each quoted, joined by ``.``.

    This one scheme names components in a flattened system, and so result
    columns (``<element path>.<variable>``, the FMU variable name verbatim),
    ``--start``/``--record`` names and hierarchical parameter names: for names
    without ``.`` and ``"`` it is SSP's own hierarchical naming (SSP 1.0 section
    5.2.3).  A component is a leaf of the hierarchy, so a column splits uniquely
    into the first whole names that name a component and the variable after
    them (:func:`split_column`).
    """
    return ".".join(quote_name(n) for n in path)


def _name_ends(text: str) -> Iterator[int]:
    """Offsets where the names of an element path at the start of ``text`` end (at a ``.`` or the end)."""
    i, n = 0, len(text)
    while i < n:
        if text[i] == '"':
            j = i + 1
            while True:
                k = text.find('"', j)
                if k < 0:
                    return
                if text.startswith('""', k):
                    j = k + 2
                    continue
                i = k + 1
                break
        else:
            k = text.find(".", i)
            i = n if k < 0 else k
        yield i
        if i >= n or text[i] != ".":
            return
        i += 1


def split_element_path(text: str) -> tuple[str, ...]:
    """The element names of a flat name written by :func:`element_path_name`.

    Raises
    ------
    SspError
        ``text`` is not such a name (an unbalanced or stray quote, an empty name).
    """
    names, start = [], 0
    for end in _name_ends(text):
        token = text[start:end]
        names.append(token[1:-1].replace('""', '"') if token.startswith('"') else token)
        start = end + 1
    out = tuple(names)
    if not out or element_path_name(out) != text:
        raise SspError(f"{text!r} is not an element path (names joined by '.', a name with '.' or '\"' in "
                       "double quotes, inner quotes doubled)")
    return out


def split_column(column: str, components: Iterable[str]) -> tuple[str, str] | None:
    """``(component, variable)`` of a result column or ``Element.variable`` name, or ``None``.

    ``components`` are flat component names (:func:`element_path_name`); the
    component is the first run of whole names that is one of them.
    """
    names = set(components)
    for end in _name_ends(column):
        if end < len(column) and column[:end] in names:
            return column[:end], column[end + 1:]
    return None


# --------------------------------------------------------------------------- time
NS_PER_S = 1_000_000_000


def seconds_to_ns(value: float | str | Decimal) -> int:
    """Seconds (float, decimal string or Decimal) to integer nanoseconds, rounded to nearest."""
    try:
        d = Decimal(value) if isinstance(value, str) else Decimal(repr(float(value)))
    except (InvalidOperation, ValueError) as exc:
        raise SspError(f"not a time in seconds: {value!r}") from exc
    if not d.is_finite():
        raise SspError(f"not a finite time: {value!r}")
    return int((d * NS_PER_S).to_integral_value())


def split_hierarchical(name: str, components: Mapping[str, Any]) -> tuple[str, str] | None:
    """``"Plant.mass.m"`` -> ``("Plant", "mass.m")`` for the longest matching element name."""
    best = None
    for cname in components:
        if name.startswith(cname + ".") and (best is None or len(cname) > len(best)):
            best = cname
    if best is None:
        return None
    return best, name[len(best) + 1:]
