"""Connections (SSP 1.0 section 5.3.2): direction, types, units and transformations, flattened."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import reduce
from pathlib import Path
from typing import Any

from lxml import etree

from orchestration.errors import SspError

from .documents import _annotations, _loc
from .elements import _System
from .names import did_you_mean, element_path_name
from .parameter_sets import _parse_transformation
from .records import (
    MR_ANNOTATION,
    NS,
    SINK_KINDS,
    SOURCE_KINDS,
    Component,
    ComposedTransformation,
    Connection,
    Connector,
    LinearTransformation,
    Location,
    MappingTransformation,
    Unit,
    UnitConversion,
)


def _is_delayed(connection: etree._Element) -> bool:
    """``mr:Delay`` annotation on a connection: the declared break of an algebraic loop."""
    return any(a.find("mr:Delay", NS) is not None for a in _annotations(connection, MR_ANNOTATION))


def _unit_transform(su: str | None, du: str | None, units: Mapping[str, Unit], where: Location,
                    label: str) -> Any:
    """The conversion between the units of a connection's two connectors, or ``None``."""
    if su is None or du is None or su == du:
        return None
    us, ut = units.get(su), units.get(du)
    if us is None or ut is None:
        raise SspError(
            f"{where}: ssd:Connection {label}: units {su!r} and {du!r} differ and are not both "
            "defined in ssd:Units (set suppressUnitConversion='true' to connect them anyway)"
        )
    if us.base != ut.base:
        raise SspError(f"{where}: ssd:Connection {label}: units {su!r} and {du!r} "
                       "are incompatible")
    if us.factor == ut.factor and us.offset == ut.offset:
        return None
    return UnitConversion(us, ut)


# --------------------------------------------------------------------------- connections and flattening
_Node = tuple[str, Any, str]
"""One end of a data flow: ``("C", flat component name, connector)`` or ``("S", system path, connector)``."""

# which connector kinds a connection end can be the source / the destination of, by who owns the connector
# as the connection's system sees it (SSP 1.0 section 5.3.2): one of its components, one of its systems
# (whose connectors are seen from outside), or the system itself (its connectors seen from inside)
_SOURCE_ROLE = {"component": SOURCE_KINDS, "system": ("output", "calculatedParameter"),
                "self": ("input", "parameter")}
_SINK_ROLE = {"component": SINK_KINDS, "system": ("input", "parameter"), "self": ("output", "calculatedParameter")}


@dataclass(frozen=True)
class _Hop:
    """One ``ssd:Connection``, oriented along its data flow."""

    src: _Node
    dst: _Node
    src_conn: Connector
    dst_conn: Connector
    transformation: Any
    suppress: bool
    delayed: bool
    location: Location
    label: str


def _node_name(node: _Node) -> str:
    """A connection end in the flat naming scheme (a top-level system connector by its own name)."""
    owner = node[1] if node[0] == "C" else element_path_name(node[1])
    return f"{owner}.{node[2]}" if owner else node[2]


def _end(system: _System, elem: str | None, conn: str, role: str, where: Location,
         label: str) -> tuple[_Node, Connector, str]:
    """A connection end in ``system``: its node, connector and owner (``component``, ``system``, ``self``)."""
    if elem is None:
        c = system.connectors.get(conn)
        if c is None:
            raise SspError(f"{where}: ssd:Connection {label}: system {system.name!r} has no connector {conn!r}"
                           f"{did_you_mean(conn, system.connectors)}")
        return ("S", system.path, conn), c, "self"
    e = system.elements.get(elem)
    if e is None:
        raise SspError(f"{where}: ssd:Connection {label}: unknown {role}Element {elem!r}"
                       f"{did_you_mean(elem, system.elements)}")
    if isinstance(e, Component):
        c = e.connector(conn)
        node: _Node = ("C", e.name, conn)
        owner = "component"
    else:
        c = e.connectors.get(conn)
        node = ("S", e.path, conn)
        owner = "system"
    if c is None:
        raise SspError(f"{where}: ssd:Connection {label}: element {elem!r} has no connector {conn!r}")
    return node, c, owner


def _can_source(end: tuple[_Node, Connector, str]) -> bool:
    return end[1].kind in _SOURCE_ROLE[end[2]]


def _can_sink(end: tuple[_Node, Connector, str], src: tuple[_Node, Connector, str]) -> bool:
    # a system's own parameter connector may also feed a parameter of one of its components
    return end[1].kind in _SINK_ROLE[end[2]] or (
        end[2] == "component" and end[1].kind == "parameter" and src[2] == "self" and src[1].kind == "parameter")


def _base_type(typ: str | None) -> str | None:
    return "Integer" if typ == "Enumeration" else typ


def _check_transformation(tf: Any, ctype: str | None, where: Location, label: str) -> None:
    if isinstance(tf, LinearTransformation) and ctype not in ("Real", None):
        raise SspError(f"{where}: ssd:Connection {label}: LinearTransformation on a {ctype} connection")
    if isinstance(tf, MappingTransformation) and ctype not in (tf.type, None):
        raise SspError(f"{where}: ssd:Connection {label}: {tf.type}MappingTransformation "
                       f"on a {ctype} connection")


def _enumeration_mapping(tf: MappingTransformation, src: Connector, dst: Connector,
                         enumerations: Mapping[str, Mapping[str, int]], where: Location,
                         label: str) -> MappingTransformation:
    """An ``EnumerationMappingTransformation`` on a connection as the mapping of the items' values."""
    types: list[Mapping[str, int]] = []
    for c in (src, dst):
        items = enumerations.get(c.enumeration or "") if c.type == "Enumeration" else None
        if items is None:
            raise SspError(f"{where}: ssd:Connection {label}: an EnumerationMappingTransformation needs two "
                           "Enumeration connectors whose types are declared in ssd:Enumerations")
        types.append(items)
    entries = []
    for pair in tf.entries:
        for item, c, items in zip(pair, (src, dst), types, strict=True):
            if item not in items:
                raise SspError(f"{where}: ssd:Connection {label}: EnumerationMappingTransformation: {item!r} is no "
                               f"item of enumeration {c.enumeration!r}{did_you_mean(item, items)}")
        entries.append((types[0][pair[0]], types[1][pair[1]]))
    return MappingTransformation("Integer", tuple(entries))


def _parse_hops(system: _System, path: Path, units: Mapping[str, Unit],
                enumerations: Mapping[str, Mapping[str, int]], sinks: dict[_Node, _Hop]) -> list[_Hop]:
    """The connections of one system, each checked and oriented from its source to its destination.

    Which end is the source follows from the kinds of the connectors (SSP 1.0
    section 5.3.2: start and end do not denote the direction of the data flow).
    """
    out: list[_Hop] = []
    for ce in system.el.iterfind("ssd:Connections/ssd:Connection", NS):
        where = _loc(path, ce)
        se, sc = ce.get("startElement"), ce.get("startConnector")
        ee, ec = ce.get("endElement"), ce.get("endConnector")
        label = f"{se + '.' if se is not None else ''}{sc} -> {ee + '.' if ee is not None else ''}{ec}"
        a = _end(system, se, sc, "start", where, label)
        b = _end(system, ee, ec, "end", where, label)
        if _can_source(a) and _can_sink(b, a):
            src, dst = a, b
        elif _can_source(b) and _can_sink(a, b):
            src, dst = b, a
        elif a[2] != "component" or b[2] != "component":
            own = {"component": "", "system": " of a nested system", "self": f" of system {system.name!r}"}
            raise SspError(f"{where}: ssd:Connection {label}: no data can flow between a connector of kind "
                           f"{a[1].kind!r}{own[a[2]]} and one of kind {b[1].kind!r}{own[b[2]]}")
        elif not _can_source(a):
            raise SspError(f"{where}: ssd:Connection {label}: start connector is of kind {a[1].kind!r}, "
                           "not an output")
        else:
            hint = " (output -> output?)" if b[1].kind == "output" else ""
            raise SspError(f"{where}: ssd:Connection {label}: end connector is of kind {b[1].kind!r}, "
                           f"not an input{hint}")
        (src_node, sconn, _), (dst_node, dconn, dst_owner) = src, dst
        prev = sinks.get(dst_node)
        if prev is not None:
            what = "input" if dst_owner == "component" else "connector"
            raise SspError(f"{where}: ssd:Connection {label}: {what} {_node_name(dst_node)} already has a source "
                           f"({prev.label}, line {prev.location.line})")
        transformation = _parse_transformation(ce, path)
        styp, dtyp = _base_type(sconn.type), _base_type(dconn.type)
        if styp and dtyp and styp != dtyp:
            raise SspError(f"{where}: ssd:Connection {label}: type mismatch {sconn.type} -> {dconn.type}")
        if isinstance(transformation, MappingTransformation) and transformation.type == "Enumeration":
            transformation = _enumeration_mapping(transformation, sconn, dconn, enumerations, where, label)
        _check_transformation(transformation, styp or dtyp, where, label)
        suppress = ce.get("suppressUnitConversion", "false") in ("true", "1")
        if not suppress:
            _unit_transform(sconn.unit, dconn.unit, units, where, label)
        hop = _Hop(src_node, dst_node, sconn, dconn, transformation, suppress, _is_delayed(ce), where, label)
        sinks[dst_node] = hop
        out.append(hop)
    return out


def _compose(steps: Sequence[Any]) -> Any:
    """``steps`` applied in order as one callable (``None`` for none)."""
    return reduce(ComposedTransformation, steps) if steps else None


def _chain_transform(chain: Sequence[_Hop], units: Mapping[str, Unit]) -> Any:
    """The callable of a chain of connections: per connection, its unit conversion, then its transformation.

    The type is followed along the chain, so an untyped system connector between
    two typed ones passes no value of another type.
    """
    steps: list[Any] = []
    carried = chain[0].src_conn.type
    for hop in chain:
        st, dt = _base_type(carried), _base_type(hop.dst_conn.type)
        if st and dt and st != dt:
            raise SspError(f"{hop.location}: ssd:Connection {hop.label}: type mismatch {carried} -> "
                           f"{hop.dst_conn.type} (from {_node_name(chain[0].src)})")
        _check_transformation(hop.transformation, st or dt, hop.location, hop.label)
        carried = hop.dst_conn.type or carried
        if not hop.suppress:
            unit_tf = _unit_transform(hop.src_conn.unit, hop.dst_conn.unit, units, hop.location, hop.label)
            if unit_tf is not None:
                steps.append(unit_tf)
        if hop.transformation is not None:
            steps.append(hop.transformation)
    return _compose(steps)


def _flatten(hops: Sequence[_Hop], units: Mapping[str, Unit],
             ) -> tuple[list[Connection], dict[tuple[tuple[str, ...], str], list[tuple[str, str, Any]]]]:
    """Component-to-component connections through the system connectors, and what each system connector feeds.

    Returns the flat connections (in document order of their first element) and,
    for every system connector a value can be bound to (a system's input or
    parameter seen from inside), the ``(component, variable, transform)`` it feeds.
    """
    out_of: dict[_Node, list[_Hop]] = {}
    for h in hops:
        out_of.setdefault(h.src, []).append(h)

    def chains(hop: _Hop, seen: frozenset[_Node]) -> Iterator[tuple[_Hop, ...]]:
        if hop.dst[0] == "C":
            yield (hop,)
            return
        if hop.dst in seen:
            raise SspError(f"{hop.location}: ssd:Connection {hop.label}: the connections through system connector "
                           f"{_node_name(hop.dst)} form a loop that passes no component")
        for nxt in out_of.get(hop.dst, ()):
            for rest in chains(nxt, seen | {hop.dst}):
                yield (hop, *rest)

    connections: list[Connection] = []
    feeds: dict[tuple[tuple[str, ...], str], list[tuple[str, str, Any]]] = {}
    for h in hops:
        if h.src[0] == "C":
            for chain in chains(h, frozenset()):
                first, last = chain[0], chain[-1]
                if last.dst_conn.kind not in SINK_KINDS:
                    raise SspError(f"{last.location}: ssd:Connection {last.label}: {_node_name(first.src)} would set "
                                   f"the {last.dst_conn.kind} {_node_name(last.dst)} while the system runs")
                own = [x.transformation for x in chain if x.transformation is not None]
                connections.append(Connection(
                    first.src[1], first.src[2], last.dst[1], last.dst[2], _compose(own),
                    all(x.suppress for x in chain), last.location, _chain_transform(chain, units),
                    any(x.delayed for x in chain), tuple(_node_name(x.src) for x in chain[1:])))
        elif h.src_conn.kind in ("input", "parameter"):
            for chain in chains(h, frozenset()):
                last = chain[-1]
                feeds.setdefault((h.src[1], h.src[2]), []).append(
                    (last.dst[1], last.dst[2], _chain_transform(chain, units)))
    return connections, feeds
