"""The records of a loaded SSP system structure, and the standard's names and constants."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

from .names import element_path_name

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "mr": "urn:microraptor:ssp-annotations",
}
_PREFIX_OF = {uri: p for p, uri in NS.items()}

OSP_ANNOTATION = "com.opensimulationplatform"
MR_ANNOTATION = "org.microraptor.cosim"
FMU_MIME = "application/x-fmu-sharedlibrary"
SSV_MIME = "application/x-ssp-parameter-set"
SSM_MIME = "application/x-ssp-parameter-mapping"
DEFAULT_SSD_NAME = "SystemStructure.ssd"

CONNECTOR_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
SOURCE_KINDS = ("output", "inout", "parameter", "calculatedParameter")
SINK_KINDS = ("input", "inout")



# --------------------------------------------------------------------------- records
@dataclass(frozen=True)
class Location:
    """Where an element was read: file and line."""

    file: str
    line: int | None = None

    def __str__(self) -> str:
        return f"{self.file}:{self.line}" if self.line else self.file


@dataclass(frozen=True)
class Unit:
    """An ``ssc:Unit``: SI value = ``factor * value + offset``; ``base`` = SI exponents."""

    name: str
    base: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Connector:
    """An ``ssd:Connector`` of a component or system: name, kind, type (``None`` if untyped), unit.

    ``enumeration`` names the connector's ``ssc:Enumeration`` type (Enumeration connectors only).
    """

    name: str
    kind: str
    type: str | None
    unit: str | None
    location: Location
    enumeration: str | None = None


@dataclass(frozen=True)
class LinearTransformation:
    """``target = factor * source + offset`` (Real connections only)."""

    factor: float = 1.0
    offset: float = 0.0

    def __call__(self, value: float) -> float:
        return self.factor * value + self.offset


@dataclass(frozen=True)
class MappingTransformation:
    """Boolean, Integer or Enumeration value mapping; values without an entry pass unchanged.

    ``type`` is ``"Boolean"``, ``"Integer"`` or ``"Enumeration"`` (entries of
    enumeration item names; on a connection it is turned into an Integer
    mapping of the items' values).
    """

    type: str
    entries: tuple[tuple[Any, Any], ...]

    def __call__(self, value: Any) -> Any:
        return dict(self.entries).get(value, value)


@dataclass(frozen=True)
class MappingEntry:
    """An ``ssm:MappingEntry``: the parameter ``source`` is applied as ``target``, transformed if given."""

    source: str
    target: str
    transformation: LinearTransformation | MappingTransformation | None
    location: Location


@dataclass(frozen=True)
class UnitConversion:
    """Conversion between two connector units through SI: ``(f_s v + o_s - o_t) / f_t``."""

    source: Unit
    target: Unit

    def __call__(self, value: float) -> float:
        return (self.source.factor * value + self.source.offset - self.target.offset) / self.target.factor


@dataclass(frozen=True)
class ComposedTransformation:
    """Unit conversion first, then the connection's own transformation."""

    first: Any
    second: Any

    def __call__(self, value: Any) -> Any:
        return self.second(self.first(value))


@dataclass(frozen=True)
class Connection:
    """A data flow from ``start_element.start_connector`` (an output) to ``end_element.end_connector`` (an input).

    Both ends are components (flat names, see :func:`element_path_name`).  In a
    hierarchical system one connection may be a chain of ``ssd:Connection``
    elements through system connectors (``via``, in order); ``transformation``
    is then the chain's own transformations composed, ``location`` the last
    element of the chain.  ``transform`` is the callable applied to each
    transferred value (``None``: identity): for every ``ssd:Connection`` of
    the chain, the unit conversion between its two connectors, then its
    transformation.
    """

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    transformation: LinearTransformation | MappingTransformation | None
    suppress_unit_conversion: bool
    location: Location
    transform: Any = None
    delayed: bool = False
    via: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        return f"{self.start_element}.{self.start_connector} -> {self.end_element}.{self.end_connector}"


@dataclass(frozen=True)
class Bound:
    """A physical bound on one variable (``mr:Bound`` of an ``mr:Envelope`` annotation).

    A run whose ``element.variable`` leaves ``[min, max]`` (in the variable's
    own unit; ``None`` = unbounded on that side) has diverged and is stopped.
    """

    element: str
    variable: str
    min: float | None
    max: float | None
    location: Location

    def violated_by(self, value: float) -> str | None:
        """``None`` if ``value`` is inside the bound, else which side it crosses (``"min"``/``"max"``)."""
        if self.min is not None and not value >= self.min:
            return "min"
        if self.max is not None and not value <= self.max:
            return "max"
        return None


@dataclass(frozen=True)
class ParameterValue:
    """One parameter value from a binding; ``type`` is an SSV type or ``"auto"`` (command line)."""

    name: str
    type: str
    value: float | int | bool | str
    unit: str | None
    origin: str


@dataclass(frozen=True)
class Component:
    """An ``ssd:Component`` (an FMU), with its bound parameter values already resolved.

    ``path`` is the resolved local file of ``source``; ``step_size_hint`` (s)
    comes from an ``osp:StepSizeHint`` annotation.  ``name`` is the flat name
    :func:`element_path_name` makes of ``element_path``, the element names from
    the top-level system down to the component.
    """

    name: str
    source: str
    path: Path
    type: str
    implementation: str
    connectors: tuple[Connector, ...]
    parameters: Mapping[str, ParameterValue]
    step_size_hint: float | None
    location: Location
    element_path: tuple[str, ...] = ()

    def connector(self, name: str) -> Connector | None:
        return self._connectors_by_name.get(name)

    @cached_property
    def _connectors_by_name(self) -> dict[str, Connector]:
        # A connection looks its connectors up by name: a dict keeps loading linear in the connections.
        return {c.name: c for c in self.connectors}


@dataclass(frozen=True)
class SystemNode:
    """An ``ssd:System`` as the SSD declares it (the hierarchy, for inspection; the execution is flat).

    ``path`` holds the element names from the top-level system down (``()``
    for the top-level system); ``elements`` lists ``(kind, name)`` of its
    elements in document order, ``kind`` ``"Component"`` or ``"System"``.
    """

    path: tuple[str, ...]
    name: str
    connectors: tuple[Connector, ...]
    elements: tuple[tuple[str, str], ...]
    location: Location

    @property
    def flat_name(self) -> str:
        """The system's name in the flat naming scheme (``""`` for the top-level system)."""
        return element_path_name(self.path)


@dataclass(frozen=True)
class DefaultExperiment:
    """``ssd:DefaultExperiment`` plus the ``osp:FixedStepAlgorithm`` base step (s)."""

    start_time: float = 0.0
    stop_time: float | None = None
    base_step_size: float | None = None
