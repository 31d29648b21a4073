"""What the master reads of an FMU before it runs any of its code: the model description.

:func:`variables_of` is the one reading of a model description's variables; :func:`inspect_fmu_archive`
the bounded, secure look at an FMU before fmpy reads it; :func:`coerce` the one conversion of a value
to an FMI 2.0 base type.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from orchestration.errors import SspError

from .input_files import open_archive, read_document, read_member
from .ssp import refuse_doctype, secure_parser

log = logging.getLogger(__name__)

FMI2_INTEGER_MIN, FMI2_INTEGER_MAX = -(2**31), 2**31 - 1
VAR_TYPES = ("Real", "Integer", "Boolean", "String")


@dataclass(frozen=True)
class VariableInfo:
    """A model variable: FMI name, value reference, base type and attributes."""

    name: str
    vr: int
    type: str
    causality: str = "local"
    variability: str = "continuous"
    initial: str | None = None
    start: Any = None
    unit: str | None = None
    description: str | None = None


def variables_of(md: Any) -> dict[str, VariableInfo]:
    """Name -> :class:`VariableInfo` of every model variable of an fmpy model description.

    Enumerations are Integers for the master; ``unit`` is the variable's own or its declared type's.
    """
    out: dict[str, VariableInfo] = {}
    for v in md.modelVariables:
        unit = v.unit or (getattr(v.declaredType, "unit", None) if v.declaredType is not None else None)
        out[v.name] = VariableInfo(v.name, v.valueReference, "Integer" if v.type == "Enumeration" else v.type,
                                   v.causality, v.variability, v.initial, v.start, unit, v.description)
    return out


def read_variables(path: Path, where: str) -> dict[str, VariableInfo]:
    """The variables of the FMU at ``path`` (file or extracted folder), read securely; no FMU code runs.

    Raises
    ------
    SspError
        Not an FMU, a hostile or unreadable model description, or not FMI 2.0 Co-Simulation;
        the message starts with ``where``.
    """
    from fmpy import read_model_description

    inspect_fmu_archive(path, where)
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises plain exceptions for bad archives/XML
        raise SspError(f"{where}: cannot read the FMU {path}: {exc}") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise SspError(f"{where}: {path} is not an FMI 2.0 Co-Simulation FMU")
    return variables_of(md)


def settable_before_init(v: VariableInfo) -> bool:
    """FMI 2.0: settable after instantiation: not constant, and initial exact/approx or an input."""
    return v.variability != "constant" and (v.initial in ("exact", "approx") or v.causality == "input")


def coerce(value: Any, typ: str, where: str) -> Any:
    """Convert a parameter/start value to the FMI base type ``typ``; raise naming ``where``.

    A Real must be finite and an Integer must fit ``fmi2Integer``, a C ``int`` (FMI 2.0
    section 2.1.2): a value beyond it would wrap silently in the FMU's call.
    """
    converted = _converted(value, typ)
    if converted is None:
        raise SspError(f"{where}: value {value!r} does not fit the variable's type {typ}")
    if typ == "Real" and not math.isfinite(converted):
        raise SspError(f"{where}: value {value!r} is not a finite Real")
    if typ == "Integer" and not FMI2_INTEGER_MIN <= converted <= FMI2_INTEGER_MAX:
        raise SspError(f"{where}: value {value!r} is outside the range of an FMI 2.0 Integer "
                       f"({FMI2_INTEGER_MIN} .. {FMI2_INTEGER_MAX})")
    return converted


def _converted(value: Any, typ: str) -> Any:
    """``value`` as the Python value of FMI type ``typ``, or None where it is not one."""
    try:
        if typ == "Real":
            return None if isinstance(value, str) else float(value)
        if typ == "Integer":
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                return None
            return int(value)
        if typ == "Boolean":
            if isinstance(value, bool):
                return value
            if isinstance(value, (int, float)) and value in (0, 1):
                return bool(value)
            return None
        if typ == "String":
            return str(value)
    except (TypeError, ValueError, OverflowError):
        pass
    return None


def inspect_fmu_archive(path: Path, where: str) -> None:
    """Refuse an FMU file that is not a zip, has no ``modelDescription.xml`` or a hostile one.

    The archive is checked from its central directory (:mod:`orchestration.input_files`:
    size, members, ratio, duplicate names) and the model description is parsed with the
    secure parser of :mod:`orchestration.ssp` (no DTD, no entities, no network) before
    fmpy reads it, so neither a decompression bomb nor an entity-expansion bomb is ever
    expanded.  ``where`` prefixes the message.

    Raises
    ------
    SspError
        Naming ``where`` and the file.
    """
    from lxml import etree

    if path.is_dir():
        md_path = path / "modelDescription.xml"
        if not md_path.exists():
            raise SspError(f"{where}: {path} has no modelDescription.xml")
        data = _named(where, lambda: read_document(md_path, "modelDescription.xml"))
    else:
        def read() -> bytes:
            with open_archive(path, "FMU") as zf:
                if "modelDescription.xml" not in zf.NameToInfo:
                    raise SspError(f"{path} is not an FMU (no modelDescription.xml at its root)")
                return read_member(zf, "modelDescription.xml", path)

        data = _named(where, read)
    refuse_doctype(data, f"{where}: {path}: modelDescription.xml")
    try:
        doc = etree.fromstring(data, secure_parser()).getroottree()
    except etree.XMLSyntaxError as exc:
        raise SspError(f"{where}: {path}: modelDescription.xml:{exc.lineno}: not well-formed XML: "
                       f"{exc.msg}") from None
    if doc.docinfo.doctype:
        raise SspError(f"{where}: {path}: modelDescription.xml: a DOCTYPE declaration is not allowed")


def _named(where: str, read: Callable[[], bytes]) -> bytes:
    """``read()``, its refusal prefixed with ``where`` (the component the file belongs to)."""
    try:
        return read()
    except SspError as exc:
        raise SspError(f"{where}: {exc}") from None


def feedthrough_of(md: Any) -> dict[str, tuple[str, ...] | None]:
    """Output name -> the inputs it depends on directly (``None``: all inputs, FMI 2.0 default)."""
    out: dict[str, tuple[str, ...] | None] = {}
    for u in md.outputs or ():
        if u.variable is None:
            continue
        deps = u.dependencies
        out[u.variable.name] = None if deps is None else tuple(
            d.name for d in deps if d.causality == "input")
    for v in md.modelVariables:
        if v.causality == "output" and v.name not in out:
            out[v.name] = None
    return out


def default_tolerance(md: Any, where: str) -> float | None:
    """The ``tolerance`` of the model description's DefaultExperiment (None if it declares none)."""
    de = getattr(md, "defaultExperiment", None)
    raw = getattr(de, "tolerance", None) if de is not None else None
    if raw is None:
        return None
    try:
        tol = float(raw)
    except (TypeError, ValueError):
        tol = math.nan
    if not (math.isfinite(tol) and tol > 0.0):
        log.warning("%s: DefaultExperiment tolerance %r is not a positive number; fmi2SetupExperiment is "
                    "given none", where, raw)
        return None
    return tol
