"""Write SSD and SSV files inside the subset that libcosim reads, and nested systems beyond it.

The subset: a flat system; the literal prefixes
``ssd:``, ``ssc:``, ``ssv:`` and ``osp:``; a type on every connector; an
``osp:FixedStepAlgorithm`` annotation in ``ssd:DefaultExperiment``; at most
one parameter binding per component (libcosim applies only the first), with
an SSV file as its source; component rates as ``osp:StepSizeHint``.  Our own
Gauss-Seidel order goes into an ``mr:ExecutionOrder`` annotation of the
system, which other tools ignore.  A :class:`SystemSpec` with ``subsystems``
or ``connectors`` (nested ``ssd:System`` elements, SSP 1.0 section 5.3, and
system connectors) leaves that subset: our loader flattens it, libcosim
does not read it.

:func:`closed_loop_ssd` builds the project's closed loop (scenario,
controller, allocator, plant) from the signal tables of
:mod:`microraptor.signals`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lxml import etree

from orchestration.errors import SspError

from .ssp import MR_ANNOTATION, NS, OSP_ANNOTATION, parse_xml


@dataclass(frozen=True)
class ConnectorSpec:
    """A connector to declare: name, kind (input/output/parameter/...), type and unit."""

    name: str
    kind: str
    type: str = "Real"
    unit: str | None = None


@dataclass(frozen=True)
class ComponentSpec:
    """A component to declare: element name, FMU source URI, connectors, optional SSV and rate."""

    name: str
    source: str
    connectors: tuple[ConnectorSpec, ...]
    parameter_set: str | None = None
    step_size_hint: float | None = None


@dataclass(frozen=True)
class ConnectionSpec:
    """``start_element.start_connector -> end_element.end_connector``, optional linear transformation.

    An empty element names a connector of the system the connection is in.
    """

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    factor: float | None = None
    offset: float | None = None


@dataclass(frozen=True)
class BoundSpec:
    """A physical bound ``min <= element.variable <= max`` for an ``mr:Envelope`` (None: open side)."""

    element: str
    variable: str
    min: float | None = None
    max: float | None = None


@dataclass(frozen=True)
class SubsystemSpec:
    """A nested ``ssd:System``: its connectors, elements, connections and an optional SSV bound to it."""

    name: str
    connectors: tuple[ConnectorSpec, ...] = ()
    components: tuple[ComponentSpec, ...] = ()
    subsystems: tuple[SubsystemSpec, ...] = ()
    connections: tuple[ConnectionSpec, ...] = ()
    parameter_set: str | None = None


@dataclass(frozen=True)
class SystemSpec:
    """A system and its default experiment (s); flat unless it has ``subsystems``."""

    name: str
    components: tuple[ComponentSpec, ...]
    connections: tuple[ConnectionSpec, ...]
    start_time: float = 0.0
    stop_time: float = 10.0
    base_step_size: float = 0.01
    execution_order: tuple[str, ...] | None = None
    units: Mapping[str, Any] = field(default_factory=dict)
    envelope: tuple[BoundSpec, ...] = ()
    subsystems: tuple[SubsystemSpec, ...] = ()
    connectors: tuple[ConnectorSpec, ...] = ()


def _q(prefix: str, local: str) -> str:
    return f"{{{NS[prefix]}}}{local}"


def _fmt(x: float) -> str:
    return repr(float(x))


def _connectors(parent: etree._Element, connectors: Sequence[ConnectorSpec]) -> None:
    if connectors:
        conns = etree.SubElement(parent, _q("ssd", "Connectors"))
        for c in connectors:
            e = etree.SubElement(conns, _q("ssd", "Connector"), name=c.name, kind=c.kind)
            t = etree.SubElement(e, _q("ssc", c.type))
            if c.unit and c.type == "Real":
                t.set("unit", c.unit)


def _binding(parent: etree._Element, parameter_set: str | None) -> None:
    if parameter_set:
        pbs = etree.SubElement(parent, _q("ssd", "ParameterBindings"))
        etree.SubElement(pbs, _q("ssd", "ParameterBinding"), source=parameter_set)


def _system_body(system: etree._Element, components: Sequence[ComponentSpec], subsystems: Sequence[SubsystemSpec],
                 connections: Sequence[ConnectionSpec]) -> None:
    """Elements and connections of a system (its connectors and bindings are written before)."""
    elements = etree.SubElement(system, _q("ssd", "Elements"))
    for comp in components:
        ce = etree.SubElement(elements, _q("ssd", "Component"), name=comp.name, source=comp.source,
                              type="application/x-fmu-sharedlibrary")
        _connectors(ce, comp.connectors)
        _binding(ce, comp.parameter_set)
        if comp.step_size_hint is not None:
            anns = etree.SubElement(ce, _q("ssd", "Annotations"))
            ann = etree.SubElement(anns, _q("ssc", "Annotation"), type=OSP_ANNOTATION)
            etree.SubElement(ann, _q("osp", "StepSizeHint"), value=_fmt(comp.step_size_hint))
    for sub in subsystems:
        se = etree.SubElement(elements, _q("ssd", "System"), name=sub.name)
        _connectors(se, sub.connectors)
        _binding(se, sub.parameter_set)
        _system_body(se, sub.components, sub.subsystems, sub.connections)
    if connections:
        cons = etree.SubElement(system, _q("ssd", "Connections"))
        for c in connections:
            ends = {"startElement": c.start_element, "startConnector": c.start_connector,
                    "endElement": c.end_element, "endConnector": c.end_connector}
            ce = etree.SubElement(cons, _q("ssd", "Connection"), {k: v for k, v in ends.items() if v})
            if c.factor is not None or c.offset is not None:
                lt = etree.SubElement(ce, _q("ssc", "LinearTransformation"))
                if c.factor is not None:
                    lt.set("factor", _fmt(c.factor))
                if c.offset is not None:
                    lt.set("offset", _fmt(c.offset))


def ssd_tree(spec: SystemSpec) -> etree._ElementTree:
    """The SSD of ``spec`` as an lxml tree (prefixes ssd/ssc/osp, and mr where needed)."""
    nsmap = {p: NS[p] for p in ("ssd", "ssc", "ssv", "osp")}
    if spec.execution_order or spec.envelope:
        nsmap["mr"] = NS["mr"]
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=nsmap, name=spec.name, version="1.0")
    system = etree.SubElement(root, _q("ssd", "System"), name=spec.name)
    _connectors(system, spec.connectors)
    _system_body(system, spec.components, spec.subsystems, spec.connections)
    if spec.execution_order or spec.envelope:
        anns = etree.SubElement(system, _q("ssd", "Annotations"))
    if spec.execution_order:
        ann = etree.SubElement(anns, _q("ssc", "Annotation"), type=MR_ANNOTATION)
        eo = etree.SubElement(ann, _q("mr", "ExecutionOrder"))
        eo.text = " ".join(spec.execution_order)
    if spec.envelope:
        ann = etree.SubElement(anns, _q("ssc", "Annotation"), type=MR_ANNOTATION)
        env = etree.SubElement(ann, _q("mr", "Envelope"))
        for b in spec.envelope:
            be = etree.SubElement(env, _q("mr", "Bound"), element=b.element, variable=b.variable)
            if b.min is not None:
                be.set("min", _fmt(b.min))
            if b.max is not None:
                be.set("max", _fmt(b.max))
    de = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=_fmt(spec.start_time),
                          stopTime=_fmt(spec.stop_time))
    anns = etree.SubElement(de, _q("ssd", "Annotations"))
    ann = etree.SubElement(anns, _q("ssc", "Annotation"), type=OSP_ANNOTATION)
    alg = etree.SubElement(ann, _q("osp", "Algorithm"))
    etree.SubElement(alg, _q("osp", "FixedStepAlgorithm"), baseStepSize=_fmt(spec.base_step_size))
    return etree.ElementTree(root)


def write_ssd(spec: SystemSpec, path: str | Path) -> Path:
    """Write the SSD of ``spec`` and validate it against the SSP 1.0 schema; return the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    data = etree.tostring(ssd_tree(spec), xml_declaration=True, encoding="UTF-8", pretty_print=True)
    parse_xml(p, "ssd", data=data)
    p.write_bytes(data)
    return p


def write_ssv(name: str, values: Mapping[str, Any], path: str | Path,
              units: Mapping[str, str] | None = None) -> Path:
    """Write an SSV parameter set (types from the Python values) and validate it; return the path."""
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap={"ssv": NS["ssv"]}, version="1.0", name=name)
    pars = etree.SubElement(root, _q("ssv", "Parameters"))
    for k, v in values.items():
        pe = etree.SubElement(pars, _q("ssv", "Parameter"), name=k)
        if isinstance(v, bool):
            etree.SubElement(pe, _q("ssv", "Boolean"), value="true" if v else "false")
        elif isinstance(v, int):
            etree.SubElement(pe, _q("ssv", "Integer"), value=str(v))
        elif isinstance(v, float):
            e = etree.SubElement(pe, _q("ssv", "Real"), value=_fmt(v))
            if units and k in units:
                e.set("unit", units[k])
        elif isinstance(v, str):
            etree.SubElement(pe, _q("ssv", "String"), value=v)
        else:
            raise SspError(f"parameter {k!r}: cannot write a value of type {type(v).__name__}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    data = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    parse_xml(p, "ssv", data=data)
    p.write_bytes(data)
    return p


# --------------------------------------------------------------------------- the project's closed loop
CLOSED_LOOP_ORDER = ("Scenario", "Controller", "Allocator", "Plant")


def _conns(table: Sequence[Any], kind: str) -> tuple[ConnectorSpec, ...]:
    return tuple(ConnectorSpec(s.name, kind, s.type, s.unit if s.type == "Real" else None) for s in table)


def closed_loop_components(sources: Mapping[str, str], parameter_sets: Mapping[str, str] | None = None,
                           ) -> tuple[ComponentSpec, ...]:
    """The four components with connectors from :mod:`microraptor.signals`."""
    from microraptor import signals  # only here: the master's process must not import the core

    ps = parameter_sets or {}
    controller_out = signals.CONTROLLER_OUTPUTS + signals.CONTROLLER_DIAGNOSTICS
    tables = {
        "Scenario": _conns(signals.SCENARIO_OUTPUTS, "output"),
        "Controller": _conns(signals.CONTROLLER_INPUTS, "input") + _conns(controller_out, "output"),
        "Allocator": (_conns(signals.ALLOCATOR_INPUTS, "input") + _conns(signals.STAGE1_OUTPUTS, "output")
                      + _conns(signals.ALLOCATOR_COMMANDS, "output")),
        "Plant": _conns(signals.PLANT_INPUTS, "input") + _conns(signals.PLANT_OUTPUTS, "output"),
    }
    return tuple(ComponentSpec(n, sources[n], tables[n], ps.get(n)) for n in CLOSED_LOOP_ORDER)


def closed_loop_connections(components: Sequence[ComponentSpec]) -> tuple[ConnectionSpec, ...]:
    """Every input of every component fed by the one output of the same name.

    Inputs are matched to outputs by name in the order scenario, controller,
    allocator, plant; an input with no output of its name, or with two, is an
    error (so the signal tables must stay unambiguous).
    """
    outputs: dict[str, list[str]] = {}
    for comp in components:
        for c in comp.connectors:
            if c.kind == "output":
                outputs.setdefault(c.name, []).append(comp.name)
    out: list[ConnectionSpec] = []
    for comp in components:
        for c in comp.connectors:
            if c.kind != "input":
                continue
            src = [s for s in outputs.get(c.name, []) if s != comp.name]
            if len(src) != 1:
                raise SspError(f"input {comp.name}.{c.name}: {len(src)} outputs of that name "
                               f"({', '.join(src)})")
            out.append(ConnectionSpec(src[0], c.name, comp.name, c.name))
    return tuple(out)


def closed_loop_ssd(name: str, sources: Mapping[str, str], *, parameter_sets: Mapping[str, str] | None = None,
                    stop_time: float = 280.0, step_size: float = 0.01) -> SystemSpec:
    """The closed loop (docs/readings.md, section 8) as a :class:`SystemSpec` (libcosim subset).

    Parameters
    ----------
    sources
        FMU source URI per element (``Scenario, Controller, Allocator, Plant``).
    parameter_sets
        SSV source URI per element (one binding per component at most).
    stop_time, step_size
        Default experiment (s).
    """
    comps = closed_loop_components(sources, parameter_sets)
    return SystemSpec(name, comps, closed_loop_connections(comps), 0.0, stop_time, step_size,
                      execution_order=CLOSED_LOOP_ORDER)
