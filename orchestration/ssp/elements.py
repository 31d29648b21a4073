"""The SSD as read, before flattening: units, enumerations, connectors, components, systems, order and envelope."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lxml import etree

from orchestration.errors import SspError

from .documents import _annotations, _loc, _short
from .names import element_path_name
from .parameter_sets import _parse_bindings
from .records import (
    CONNECTOR_TYPES,
    FMU_MIME,
    MR_ANNOTATION,
    NS,
    OSP_ANNOTATION,
    Bound,
    Component,
    Connector,
    DefaultExperiment,
    Location,
    ParameterValue,
    SystemNode,
    Unit,
)
from .sources import _look_up, _resolve_uri


# --------------------------------------------------------------------------- SSD
def _parse_units(root: etree._Element) -> dict[str, Unit]:
    units: dict[str, Unit] = {}
    dims = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
    for u in root.iterfind("ssd:Units/ssc:Unit", NS):
        b = u.find("ssc:BaseUnit", NS)
        base = tuple(int(b.get(d, "0")) for d in dims) if b is not None else (0,) * len(dims)
        factor = float(b.get("factor", "1")) if b is not None else 1.0
        offset = float(b.get("offset", "0")) if b is not None else 0.0
        units[u.get("name")] = Unit(u.get("name"), base, factor, offset)
    return units


def _parse_enumerations(root: etree._Element) -> dict[str, dict[str, int]]:
    """``ssd:Enumerations``: enumeration name -> {item name: value}."""
    return {e.get("name"): {i.get("name"): int(i.get("value")) for i in e.iterfind("ssc:Item", NS)}
            for e in root.iterfind("ssd:Enumerations/ssc:Enumeration", NS)}


_SSC = f"{{{NS['ssc']}}}"  # the SSC namespace as lxml writes it in a tag


def _parse_connectors(el: etree._Element, path: Path, owner: str) -> tuple[Connector, ...]:
    out: list[Connector] = []
    seen: set[str] = set()
    for c in el.iterfind("ssd:Connectors/ssd:Connector", NS):
        name = c.get("name")
        where = _loc(path, c)
        if name in seen:
            raise SspError(f"{where}: {owner}: duplicate ssd:Connector name {name!r}")
        seen.add(name)
        typ, unit, enum = None, None, None
        for te in c:  # one pass over the children: the schema allows one type element
            if isinstance(te.tag, str) and te.tag.startswith(_SSC) and te.tag[len(_SSC):] in CONNECTOR_TYPES:
                typ, unit = te.tag[len(_SSC):], te.get("unit")
                enum = te.get("name") if typ == "Enumeration" else None
        if typ == "Binary":
            raise SspError(f"{where}: {owner}: connector {name!r} of type Binary is not supported")
        out.append(Connector(name, c.get("kind"), typ, unit, where, enum))
    return tuple(out)


def _parse_default_experiment(root: etree._Element, path: Path) -> DefaultExperiment:
    de = root.find("ssd:DefaultExperiment", NS)
    if de is None:
        return DefaultExperiment()
    start = float(de.get("startTime", "0.0"))
    stop = float(de.get("stopTime")) if de.get("stopTime") is not None else None
    base = None
    for ann in _annotations(de, OSP_ANNOTATION):
        alg = ann.find("osp:Algorithm", NS)
        if alg is None:
            continue
        for a in alg:
            if not isinstance(a.tag, str):
                continue
            if etree.QName(a).localname != "FixedStepAlgorithm":
                raise SspError(f"{_loc(path, a)}: unknown algorithm {_short(a.tag)}")
            try:
                base = float(a.get("baseStepSize"))
            except (TypeError, ValueError) as exc:
                raise SspError(f"{_loc(path, a)}: osp:FixedStepAlgorithm needs a numeric "
                               "baseStepSize") from exc
            if not (base > 0.0 and math.isfinite(base)):
                raise SspError(f"{_loc(path, a)}: osp:FixedStepAlgorithm baseStepSize must be > 0")
    if stop is not None and not stop > start:
        raise SspError(f"{_loc(path, de)}: ssd:DefaultExperiment stopTime must exceed startTime")
    return DefaultExperiment(start, stop, base)


@dataclass
class _Reader:
    """Where an SSD's sources are looked up, and what reading it found worth a warning."""

    ssd_path: Path
    root_dir: Path | None
    base_dir: Path
    search: tuple[Path, ...]
    check_sources: bool
    warnings: list[str] = field(default_factory=list)


@dataclass
class _System:
    """An ``ssd:System`` as read, before flattening: its connectors, elements (in order) and bound values."""

    path: tuple[str, ...]
    name: str
    el: etree._Element
    location: Location
    connectors: dict[str, Connector]
    elements: dict[str, Component | _System]
    bindings: list[ParameterValue] = field(default_factory=list)

    def node(self) -> SystemNode:
        kinds = tuple(("Component" if isinstance(e, Component) else "System", n) for n, e in self.elements.items())
        return SystemNode(self.path, self.name, tuple(self.connectors.values()), kinds, self.location)


def _walk(system: _System) -> Iterator[_System]:
    """``system`` and every system below it, depth first in document order."""
    yield system
    for e in system.elements.values():
        if isinstance(e, _System):
            yield from _walk(e)


def _leaves(system: _System) -> Iterator[Component]:
    """Every component of ``system`` and of the systems below it, in document order."""
    for e in system.elements.values():
        if isinstance(e, Component):
            yield e
        else:
            yield from _leaves(e)


def _parse_component(el: etree._Element, path: tuple[str, ...], rd: _Reader) -> Component:
    where = _loc(rd.ssd_path, el)
    name = element_path_name(path)
    ctype = el.get("type", FMU_MIME)
    if ctype != FMU_MIME:
        raise SspError(f"{where}: Component {name!r}: type {ctype!r} is not supported (only FMUs)")
    impl = el.get("implementation", "any")
    if impl not in ("any", "CoSimulation"):
        raise SspError(f"{where}: Component {name!r}: implementation {impl!r} is not supported")
    source = el.get("source")
    fmu_path = _look_up(_resolve_uri(source, rd.base_dir, rd.root_dir, where, f"Component {name!r} source"),
                        rd.search)
    if rd.check_sources and not fmu_path.is_file():
        raise SspError(f"{where}: Component {name!r}: source {source!r} not found ({fmu_path})")
    hint = None
    for ann in _annotations(el, OSP_ANNOTATION):
        h = ann.find("osp:StepSizeHint", NS)
        if h is not None:
            try:
                hint = float(h.get("value"))
            except (TypeError, ValueError):
                raise SspError(f"{_loc(rd.ssd_path, h)}: Component {name!r}: osp:StepSizeHint needs a "
                               "numeric value (s)") from None
            if not (hint > 0.0 and math.isfinite(hint)):
                raise SspError(f"{_loc(rd.ssd_path, h)}: Component {name!r}: osp:StepSizeHint value {hint} "
                               "must be a positive number of seconds")
    params: dict[str, ParameterValue] = {}
    for pv in _parse_bindings(el, rd.ssd_path, rd.root_dir, rd.base_dir, rd.search, rd.warnings):
        params[pv.name] = pv
    connectors = _parse_connectors(el, rd.ssd_path, f"Component {name!r}")
    return Component(name, source, fmu_path, ctype, impl, connectors, params, hint, where, path)


def _parse_system(el: etree._Element, path: tuple[str, ...], rd: _Reader) -> _System:
    """An ``ssd:System`` and everything below it (SSP 1.0 section 5.3)."""
    name = el.get("name")
    owner = f"System {element_path_name(path) or name!r}"
    system = _System(path, name, el, _loc(rd.ssd_path, el),
                     {c.name: c for c in _parse_connectors(el, rd.ssd_path, owner)}, {})
    elements = el.find("ssd:Elements", NS)
    for child in (elements if elements is not None else []):
        if not isinstance(child.tag, str):
            continue
        where = _loc(rd.ssd_path, child)
        local = etree.QName(child).localname
        cname = child.get("name")
        if cname in system.elements:
            raise SspError(f"{where}: duplicate element name {cname!r}")
        if local == "Component":
            system.elements[cname] = _parse_component(child, (*path, cname), rd)
        elif local == "System":
            system.elements[cname] = _parse_system(child, (*path, cname), rd)
        else:
            raise SspError(f"{where}: ssd:{local} {cname!r}: signal dictionaries are not supported")
    system.bindings = _parse_bindings(el, rd.ssd_path, rd.root_dir, rd.base_dir, rd.search, rd.warnings)
    return system


def _parse_order(system: etree._Element, path: Path, by_name: Mapping[str, Any]) -> tuple[str, ...]:
    order = tuple(by_name)
    for ann in _annotations(system, MR_ANNOTATION):
        eo = ann.find("mr:ExecutionOrder", NS)
        if eo is None:
            continue
        names = tuple((eo.text or "").split())
        where = _loc(path, eo)
        unknown = [n for n in names if n not in by_name]
        if unknown:
            raise SspError(f"{where}: mr:ExecutionOrder names unknown element(s) {', '.join(unknown)}")
        if sorted(names) != sorted(by_name):
            raise SspError(f"{where}: mr:ExecutionOrder must list every element exactly once")
        order = names
    return order


def _order(system: _System, path: Path) -> list[str]:
    """Flat component names in Gauss-Seidel order; a nested system stands for its components in its order."""
    out: list[str] = []
    for name in _parse_order(system.el, path, system.elements):
        e = system.elements[name]
        out += [e.name] if isinstance(e, Component) else _order(e, path)
    return out


def _parse_envelope(system: _System, path: Path) -> tuple[Bound, ...]:
    """``mr:Envelope`` annotations of a system: bounds on its components that a healthy run stays inside."""
    out: list[Bound] = []
    by_name = {n: e for n, e in system.elements.items() if isinstance(e, Component)}
    for ann in _annotations(system.el, MR_ANNOTATION):
        env = ann.find("mr:Envelope", NS)
        if env is None:
            continue
        for b in env.iterfind("mr:Bound", NS):
            where = _loc(path, b)
            elem, var = b.get("element"), b.get("variable")
            comp = by_name.get(elem or "")
            if comp is None:
                raise SspError(f"{where}: mr:Bound names unknown element {elem!r}")
            if not var:
                raise SspError(f"{where}: mr:Bound on {elem!r} has no variable")
            lims: list[float | None] = []
            for side in ("min", "max"):
                text = b.get(side)
                if text is None:
                    lims.append(None)
                    continue
                try:
                    x = float(text)
                except ValueError:
                    raise SspError(f"{where}: mr:Bound {elem}.{var}: {side}={text!r} is not a number"
                                   ) from None
                if math.isnan(x):
                    raise SspError(f"{where}: mr:Bound {elem}.{var}: {side} is NaN")
                lims.append(x)
            lo, hi = lims
            if lo is None and hi is None:
                raise SspError(f"{where}: mr:Bound {elem}.{var} has neither min nor max")
            if lo is not None and hi is not None and not lo < hi:
                raise SspError(f"{where}: mr:Bound {elem}.{var}: min {lo} must be below max {hi}")
            out.append(Bound(comp.name, var, lo, hi, where))
    return tuple(out)
