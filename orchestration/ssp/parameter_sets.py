"""Parameter values (SSV), mappings (SSM) and an element's bindings (SSP 1.0 sections 5.2.3, 7.1)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from lxml import etree

from orchestration.errors import SspError

from .documents import _loc, parse_xml
from .names import did_you_mean
from .records import NS, SSM_MIME, SSV_MIME, LinearTransformation, MappingEntry, MappingTransformation, ParameterValue
from .sources import _look_up, _resolve_uri


# --------------------------------------------------------------------------- values
def _bool(text: str) -> bool:
    return text.strip() in ("true", "1")


def typed_value(typ: str, text: str) -> float | int | bool | str:
    if typ == "Real":
        return float(text)
    if typ == "Integer":
        return int(text)
    if typ == "Boolean":
        return _bool(text)
    return text


def _parse_parameter_set(root: etree._Element, path: Path) -> list[ParameterValue]:
    out: list[ParameterValue] = []
    for par in root.iterfind("ssv:Parameters/ssv:Parameter", NS):
        name = par.get("name")
        typed = next((c for c in par if isinstance(c.tag, str)), None)
        if typed is None:
            raise SspError(f"{_loc(path, par)}: ssv:Parameter {name!r} has no value element")
        typ = etree.QName(typed).localname
        if typ not in ("Real", "Integer", "Boolean", "String", "Enumeration"):
            raise SspError(f"{_loc(path, typed)}: ssv:Parameter {name!r}: type {typ} is not supported")
        raw = typed.get("value", "")
        try:
            value = typed_value(typ, raw)
        except ValueError:
            raise SspError(f"{_loc(path, typed)}: ssv:Parameter {name!r}: {raw!r} is not a valid {typ} "
                           "value") from None
        if typ == "Real" and not math.isfinite(value):  # type: ignore[arg-type]
            # xs:double admits INF and NaN, and 1e309 reads as INF: no parameter of a physical model means it
            raise SspError(f"{_loc(path, typed)}: ssv:Parameter {name!r}: {raw!r} is not a finite Real "
                           "(a value beyond +-1.8e308, INF or NaN)")
        out.append(ParameterValue(name, typ, value, typed.get("unit"), str(_loc(path, par))))
    return out


def _parse_mapping(root: etree._Element, path: Path) -> list[MappingEntry]:
    """The entries of an ``ssm:ParameterMapping``, in document order.

    One source may be mapped to several targets; a target named by two entries
    is refused (SSP 1.0 section 7.1: several parameters MUST NOT be mapped to one name).
    """
    entries: list[MappingEntry] = []
    by_target: dict[str, MappingEntry] = {}
    for e in root.iterfind("ssm:MappingEntry", NS):
        where = _loc(path, e)
        src, tgt = e.get("source"), e.get("target")
        prev = by_target.get(tgt)
        if prev is not None:
            again = "is already mapped to it" if prev.source == src else f"{prev.source!r} is already mapped to it"
            raise SspError(f"{where}: ssm:MappingEntry {src!r} -> {tgt!r}: {again} (line {prev.location.line}); "
                           "several parameters must not be mapped to one name (SSP 1.0 section 7.1)")
        entry = MappingEntry(src, tgt, _parse_transformation(e, path), where)
        by_target[tgt] = entry
        entries.append(entry)
    return entries


_MAP_VALUE: dict[str, Callable[[str], Any]] = {"Boolean": _bool, "Integer": int, "Enumeration": str}


def _parse_transformation(parent: etree._Element, path: Path, ns: str = "ssc") -> Any:
    """The transformation child of a connection or mapping entry, or ``None``."""
    lin = parent.find(f"{ns}:LinearTransformation", NS)
    if lin is not None:
        return LinearTransformation(float(lin.get("factor", "1.0")), float(lin.get("offset", "0.0")))
    for kind, conv in _MAP_VALUE.items():
        m = parent.find(f"{ns}:{kind}MappingTransformation", NS)
        if m is None:
            continue
        entries: list[tuple[Any, Any]] = []
        seen: set[Any] = set()
        for e in m.iterfind(f"{ns}:MapEntry", NS):
            source = conv(e.get("source"))
            if source in seen:
                raise SspError(f"{_loc(path, e)}: ssc:{kind}MappingTransformation maps the source value "
                               f"{e.get('source')!r} twice (at most one entry a source value)")
            seen.add(source)
            entries.append((source, conv(e.get("target"))))
        return MappingTransformation(kind, tuple(entries))
    return None


def _mapped_value(pv: ParameterValue, entry: MappingEntry) -> Any:
    """The value of ``pv`` after ``entry``'s transformation; refuses a transformation of another type."""
    tf = entry.transformation
    if tf is None:
        return pv.value
    if isinstance(tf, LinearTransformation):
        kind, fits = "LinearTransformation", pv.type in ("Real", "auto") and isinstance(pv.value, (int, float)) \
            and not isinstance(pv.value, bool)
    else:
        kind, fits = f"{tf.type}MappingTransformation", pv.type in (tf.type, "auto")
    if not fits:
        raise SspError(f"{entry.location}: ssm:MappingEntry {entry.source!r} -> {entry.target!r}: a {kind} cannot "
                       f"transform the {pv.type} value {pv.value!r} ({pv.origin})")
    return tf(float(pv.value)) if isinstance(tf, LinearTransformation) else tf(pv.value)


def _parse_bindings(
    element: etree._Element, ssd_path: Path, root: Path | None, base_dir: Path,
    search_dirs: Sequence[Path] = (), warnings: list[str] | None = None,
) -> list[ParameterValue]:
    """All values of an element's ParameterBindings, in document order, names after prefix and mapping.

    With a ``ParameterMapping`` only the mapped values are applied, each under every name it is
    mapped to (SSP 1.0 sections 5.2.3 and 7.1); a mapping entry whose source is in no value of the
    set is reported in ``warnings``.
    """
    values: list[ParameterValue] = []
    for binding in element.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        where = _loc(ssd_path, binding)
        btype = binding.get("type", SSV_MIME)
        if btype != SSV_MIME:
            raise SspError(f"{where}: ssd:ParameterBinding type {btype!r} is not supported")
        source = binding.get("source")
        inline = binding.find("ssd:ParameterValues", NS)
        if source and inline is not None:
            raise SspError(f"{where}: ssd:ParameterBinding has both a source and inline ssd:ParameterValues")
        if source:
            if binding.get("sourceBase", "SSD") == "component":
                raise SspError(f"{where}: ssd:ParameterBinding sourceBase='component' is not supported")
            ssv_path = _look_up(_resolve_uri(source, base_dir, root, where, "parameter source"), search_dirs)
            pset = parse_xml(ssv_path, "ssv")
            pvals = _parse_parameter_set(pset, ssv_path)
        elif inline is not None:
            pset = inline.find("ssv:ParameterSet", NS)
            if pset is None:
                raise SspError(f"{where}: ssd:ParameterValues holds no ssv:ParameterSet")
            pvals = _parse_parameter_set(pset, ssd_path)
        else:
            raise SspError(f"{where}: ssd:ParameterBinding has neither a source nor ssd:ParameterValues")
        mapping: list[MappingEntry] | None = None
        mel = binding.find("ssd:ParameterMapping", NS)
        if mel is not None:
            mtype = mel.get("type", SSM_MIME)
            if mtype != SSM_MIME:
                raise SspError(f"{_loc(ssd_path, mel)}: ssd:ParameterMapping type {mtype!r} is not supported")
            msrc = mel.get("source")
            if msrc:
                if mel.get("sourceBase", "SSD") == "component":
                    raise SspError(f"{_loc(ssd_path, mel)}: ssd:ParameterMapping sourceBase='component' is not "
                                   "supported")
                mpath = _look_up(_resolve_uri(msrc, base_dir, root, _loc(ssd_path, mel), "parameter mapping"),
                                 search_dirs)
                mapping = _parse_mapping(parse_xml(mpath, "ssm"), mpath)
            else:
                inner = mel.find("ssm:ParameterMapping", NS)
                if inner is None:
                    raise SspError(f"{_loc(ssd_path, mel)}: ssd:ParameterMapping holds no "
                                   "ssm:ParameterMapping")
                mapping = _parse_mapping(inner, ssd_path)
        prefix = binding.get("prefix", "")
        if mapping is None:
            values += [replace(pv, name=prefix + pv.name) for pv in pvals]
            continue
        by_source: dict[str, list[MappingEntry]] = {}
        for entry in mapping:
            by_source.setdefault(entry.source, []).append(entry)
        names = [prefix + pv.name for pv in pvals]
        for pv, name in zip(pvals, names, strict=True):
            for entry in by_source.get(name, ()):
                values.append(replace(pv, name=entry.target, value=_mapped_value(pv, entry)))
        if warnings is not None:
            known = set(names)
            for entry in mapping:
                if entry.source not in known:
                    warnings.append(f"{entry.location}: ssm:MappingEntry {entry.source!r} -> {entry.target!r}: the "
                                    f"parameter set of the binding at {where} has no value {entry.source!r}"
                                    f"{did_you_mean(entry.source, names)}; nothing is mapped to {entry.target!r}")
    return values


# --------------------------------------------------------------------------- command-line values
def parse_start_value(text: str, origin: str = "command line") -> ParameterValue:
    """``"Element.name=VALUE"`` -> a :class:`ParameterValue` of type ``"auto"``.

    VALUE is read as Boolean (``true``/``false``), Integer, Real, or else String;
    the FMU variable's own type decides at setup.
    """
    if "=" not in text:
        raise SspError(f"{origin}: start value {text!r} is not of the form Element.name=VALUE")
    name, raw = text.split("=", 1)
    name, raw = name.strip(), raw.strip()
    if not name:
        raise SspError(f"{origin}: start value {text!r} has no name")
    value: float | int | bool | str
    if raw.lower() in ("true", "false"):
        value = raw.lower() == "true"
    else:
        try:
            value = int(raw)
        except ValueError:
            try:
                value = float(raw)
            except ValueError:
                value = raw
    return ParameterValue(name, "auto", value, None, origin)


def load_ssv(path: str | Path) -> list[ParameterValue]:
    """Read an SSV file (validated) into values; names as written in the file."""
    p = Path(path)
    return _parse_parameter_set(parse_xml(p, "ssv"), p)
