"""SSP 1.0 system structure: secure loading, schema validation, static checks and flattening.

A :class:`SystemStructure` is built from an SSD directory, an ``.ssd`` file or
an ``.ssp`` archive and checked without loading or running any FMU: unknown
elements and connectors, type and unit mismatches, connections along which no
data can flow, two sources into one input, duplicate names and bad step sizes
are reported as :class:`~orchestration.errors.SspError` naming the file, the line
and the element.

Nested systems (an ``ssd:System`` among the elements of a system, SSP 1.0
section 5.3) are flattened into one execution: every component of every
system, named by its element path (:func:`element_path_name`: the element
names from the top-level system down, joined by ``.``, a name holding ``.`` or
``"`` in double quotes with inner quotes doubled), connected from component to
component through the system connectors between them.  Result columns are
``<element path>.<variable>``.  The direction of each connection follows from
the kinds of its connectors (SSP 1.0 section 5.3.2), not from start and end.

Parameter bindings follow the standard (SSP 1.0 section 5.2.3, ``ParameterBinding``):

- names in a component's bindings are local to the component (FMU variable
  names); names in a system's bindings are hierarchical and relative to that
  system (``Element.name``, ``Subsystem.Element.name``, a system connector by
  its name, its value going to every component variable the connector feeds);
  a name that several variables share (names with dots) goes to each of them;
- ``prefix`` is prepended to every name of the parameter source, then an
  optional ``ParameterMapping`` (inline or an ``.ssm`` file, section 7.1) applies
  only the values it maps, each under every name it is mapped to, through the
  entry's transformation; a name that two entries map to is refused;
- among the bindings of one element, a later binding wins; a binding of a
  system wins over the bindings of the systems and components inside it;
- names that match no variable are ignored as the standard says (listed in
  :attr:`SystemStructure.unbound`, or found against the FMUs by
  :func:`orchestration.checks.check_against_fmus`); the command line warns of
  them with the closest names (``--strict-parameters``: an error).

Connections may carry ``ssc:LinearTransformation`` (``target = factor * source
+ offset``, Real only), ``ssc:BooleanMappingTransformation``,
``ssc:IntegerMappingTransformation`` (values without an entry pass unchanged)
or ``ssc:EnumerationMappingTransformation`` (between Enumeration connectors
whose types ``ssd:Enumerations`` declares), and unit conversion between
connector units defined in ``ssd:Units`` unless ``suppressUnitConversion`` is
set; along a chain through system connectors, each connection converts
between its own two connectors' units, then applies its own transformation.

Two annotations of our own (type ``org.microraptor.cosim``, prefix ``mr:``),
which other tools ignore:

- ``mr:Envelope`` on a system, a list of ``mr:Bound element= variable= min=
  max=`` on its components: physical bounds of a healthy run; the master stops
  a run that leaves them (diverged), naming the variable, its value, the bound
  and the time;
- ``mr:Delay`` on a connection: the declared break of an algebraic loop (a
  cycle of direct feed-through); the initial propagation leaves its input at
  its start value.  A loop with no such connection is refused.

XML is parsed with entity resolution, DTD loading and network access off, and
documents with a DOCTYPE are refused; every file is read bounded, and archives
are checked and extracted as :mod:`orchestration.input_files` says.
"""

from __future__ import annotations

import difflib
import math
import re
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from decimal import Decimal, InvalidOperation
from functools import cache, cached_property, reduce
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

from lxml import etree

from orchestration.errors import SspError

from .input_files import extract_archive, open_archive, read_document, read_member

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

NS_PER_S = 1_000_000_000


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


@dataclass(frozen=True)
class SystemStructure:
    """An SSP system flattened into one execution: components, connections, parameters, default experiment.

    Built by :func:`load`; runs no FMU code.  Nested systems are flattened:
    ``components`` are every component of every system, named by
    :func:`element_path_name`, and ``connections`` run from component to
    component through any system connectors; ``systems`` keeps the hierarchy
    (top-level system first, then depth first).  ``order`` is the Gauss-Seidel
    order of the components: in each system its ``mr:ExecutionOrder``
    annotation if present, else the order of its elements in the SSD, a
    nested system standing for its own components in its own order.
    ``warnings`` lists what was read but is not applied (a mapping entry with
    no value, a value for a system connector that feeds nothing).
    """

    name: str
    system_name: str
    ssd_path: Path
    components: tuple[Component, ...]
    connections: tuple[Connection, ...]
    default_experiment: DefaultExperiment
    order: tuple[str, ...]
    units: Mapping[str, Unit]
    unbound: tuple[str, ...] = ()
    bounds: tuple[Bound, ...] = ()
    warnings: tuple[str, ...] = ()
    systems: tuple[SystemNode, ...] = ()
    _keepalive: Any = field(default=None, repr=False, compare=False)
    _resolver: Any = field(default=None, repr=False, compare=False)

    @property
    def hierarchical(self) -> bool:
        """Whether the SSD nests systems."""
        return len(self.systems) > 1

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise SspError(f"{self.ssd_path}: no component named {name!r}")

    def decimation(self, name: str, base_step_ns: int) -> int:
        """Step multiple of component ``name`` for a base step (ns), from its step size hint."""
        hint = self.component(name).step_size_hint
        if hint is None:
            return 1
        ticks = seconds_to_ns(hint)
        if ticks <= 0 or ticks % base_step_ns:
            raise SspError(
                f"{self.component(name).location}: Component {name!r}: step size hint {hint} s is not "
                f"a positive multiple of the base step {base_step_ns / NS_PER_S} s"
            )
        return ticks // base_step_ns

    def with_parameters(self, values: Iterable[ParameterValue]) -> SystemStructure:
        """Return a copy with top-level values (hierarchical names, ``Element.name``) bound last, so they win.

        Names are resolved as in the top-level system's bindings (SSP 1.0 section 5.2.3,
        see :func:`load`); a flat component name of :func:`element_path_name` is taken too.
        """
        comps = {c.name: dict(c.parameters) for c in self.components}
        unbound, warnings = list(self.unbound), list(self.warnings)
        sources = {c.name: c.path for c in self.components}
        _bind(self._resolver, (), values, comps, sources, unbound, warnings)
        new = tuple(replace(c, parameters=comps[c.name]) for c in self.components)
        return replace(self, components=new, unbound=tuple(unbound), warnings=tuple(warnings))

    def with_source(self, element: str, path: str | Path) -> SystemStructure:
        """Return a copy whose component ``element`` runs the FMU ``path`` (its connectors and bindings kept).

        Nothing is checked against the new FMU here (see
        :func:`orchestration.checks.check_against_fmus`); ``path`` must exist.
        """
        p = Path(path)
        if element not in {c.name for c in self.components}:
            raise SspError(f"{self.ssd_path}: no element {element!r} to replace"
                           f"{did_you_mean(element, [c.name for c in self.components])}")
        if not p.exists():
            raise SspError(f"{p}: no such FMU (replacing element {element!r})")
        new = tuple(replace(c, source=str(p), path=p) if c.name == element else c for c in self.components)
        return replace(self, components=new)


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
def seconds_to_ns(value: float | str | Decimal) -> int:
    """Seconds (float, decimal string or Decimal) to integer nanoseconds, rounded to nearest."""
    try:
        d = Decimal(value) if isinstance(value, str) else Decimal(repr(float(value)))
    except (InvalidOperation, ValueError) as exc:
        raise SspError(f"not a time in seconds: {value!r}") from exc
    if not d.is_finite():
        raise SspError(f"not a finite time: {value!r}")
    return int((d * NS_PER_S).to_integral_value())


# --------------------------------------------------------------------------- XML
_SCHEMA_DIR: Path | None = None


def schema_dir() -> Path:
    """Folder of the SSP XSDs shipped with fmpy."""
    global _SCHEMA_DIR
    if _SCHEMA_DIR is None:
        import fmpy

        _SCHEMA_DIR = Path(fmpy.__file__).parent / "ssp" / "schema"
    return _SCHEMA_DIR


def secure_parser() -> etree.XMLParser:
    """An lxml parser with entity resolution, DTD loading and network access off."""
    return etree.XMLParser(
        resolve_entities=False, no_network=True, huge_tree=False, load_dtd=False,
        dtd_validation=False, remove_comments=True,
    )


@cache
def _schema(name: str) -> etree.XMLSchema:
    path = schema_dir() / name
    return etree.XMLSchema(etree.parse(str(path), secure_parser()))


_SCHEMA_FOR = {
    ("ssd", "1.0"): "SystemStructureDescription.xsd",
    ("ssd", "other"): "SystemStructureDescription11.xsd",
    ("ssv", "1.0"): "SystemStructureParameterValues.xsd",
    ("ssv", "other"): "SystemStructureParameterValues.xsd",
    ("ssm", "1.0"): "SystemStructureParameterMapping.xsd",
    ("ssm", "other"): "SystemStructureParameterMapping.xsd",
}


def _short(text: str) -> str:
    """Replace ``{uri}`` by the usual prefix in lxml messages."""
    return re.sub(r"\{([^}]*)\}", lambda m: (_PREFIX_OF.get(m.group(1), m.group(1)) + ":"), text)


def _qname(el: etree._Element) -> str:
    q = etree.QName(el)
    prefix = _PREFIX_OF.get(q.namespace or "", "")
    return f"{prefix}:{q.localname}" if prefix else q.localname


def refuse_doctype(data: bytes, where: str) -> None:
    """Raise :class:`SspError` if ``data`` holds a DOCTYPE declaration, before any parser sees it.

    Entity declarations (external entities, expansion bombs) can only come with a
    DOCTYPE; refusing it on the raw bytes means no entity is ever expanded, not
    even up to a parser's amplification limit.  UTF-16 text is decoded first.
    """
    text = data
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        text = data.decode("utf-16", "replace").encode("utf-8")
    k = text.find(b"<!DOCTYPE")
    if k >= 0:
        line = text.count(b"\n", 0, k) + 1
        raise SspError(f"{where}:{line}: a DOCTYPE declaration is not allowed (no DTDs or entities)")


def parse_xml(path: Path, kind: str, *, data: bytes | None = None) -> etree._Element:
    """Parse and schema-validate one SSP file; ``kind`` is ``"ssd"``, ``"ssv"`` or ``"ssm"``.

    Raises
    ------
    SspError
        Unreadable, not well-formed, with a DOCTYPE, wrong root, or schema-invalid;
        the message names the file, line and element.
    """
    if data is None:
        data = read_document(path, kind.upper())
    refuse_doctype(data, str(path))
    try:
        doc = etree.fromstring(data, secure_parser(), base_url=None).getroottree()
    except etree.XMLSyntaxError as exc:
        raise SspError(f"{path}:{exc.lineno}: not well-formed XML: {exc.msg}") from exc
    if doc.docinfo.doctype:
        raise SspError(f"{path}:1: a DOCTYPE declaration is not allowed in SSP files")
    root = doc.getroot()
    expected = {"ssd": "SystemStructureDescription", "ssv": "ParameterSet", "ssm": "ParameterMapping"}[kind]
    if etree.QName(root).localname != expected or etree.QName(root).namespace != NS[kind]:
        raise SspError(
            f"{path}:{root.sourceline}: root element {_short(root.tag)} is not {kind}:{expected} "
            f"(namespace {NS[kind]})"
        )
    version = root.get("version", "")
    schema = _schema(_SCHEMA_FOR[(kind, "1.0" if version == "1.0" else "other")])
    if not schema.validate(doc):
        err = schema.error_log.filter_from_errors()[0] if schema.error_log.filter_from_errors() else None
        err = err or schema.error_log.last_error
        raise SspError(f"{path}:{err.line}: schema violation: {_short(err.message)}")
    return root


# --------------------------------------------------------------------------- input
def _find_ssd(folder: Path) -> Path:
    default = folder / DEFAULT_SSD_NAME
    if default.is_file():
        return default
    found = sorted(folder.glob("*.ssd"))
    if len(found) == 1:
        return found[0]
    if not found:
        raise SspError(f"{folder}: no .ssd file in this folder")
    names = ", ".join(f.name for f in found)
    raise SspError(f"{folder}: several .ssd files ({names}); name one")


def resolve_input(path: str | Path, extract_dir: str | Path | None = None) -> tuple[Path, Any, bool]:
    """Find the SSD for a directory, ``.ssd`` file or ``.ssp`` archive.

    Returns ``(ssd_path, keepalive, from_archive)``; ``keepalive`` owns a
    temporary extraction folder (if any) and must live as long as the files are used.
    """
    p = Path(path)
    if not p.exists():
        raise SspError(f"{p}: no such file or folder")
    if p.is_dir():
        return _find_ssd(p), None, False
    if p.suffix.lower() == ".ssd":
        return p, None, False
    if p.suffix.lower() == ".ssp" or zipfile.is_zipfile(p):
        keep: Any = None
        if extract_dir is None:
            keep = tempfile.TemporaryDirectory(prefix="ssp_")
            dest = Path(keep.name)
        else:
            dest = Path(extract_dir)
            dest.mkdir(parents=True, exist_ok=True)
        extract_archive(p, dest, "SSP")
        ssd = dest / DEFAULT_SSD_NAME
        if not ssd.is_file():
            raise SspError(f"{p}: archive has no {DEFAULT_SSD_NAME} at its root")
        return ssd, keep, True
    raise SspError(f"{p}: not an SSD folder, .ssd file or .ssp archive")


def _resolve_uri(uri: str, base: Path, root: Path | None, where: Location, what: str) -> Path:
    parsed = urlparse(uri)
    if parsed.scheme in ("", "file"):
        rel = unquote(parsed.path)
    else:
        raise SspError(f"{where}: {what} {uri!r}: only relative or file: URIs are supported (no network)")
    p = Path(rel) if Path(rel).is_absolute() else base / rel
    if root is not None:
        rp, rr = p.resolve(), root.resolve()
        if rp != rr and rr not in rp.parents:
            raise SspError(f"{where}: {what} {uri!r} points outside the SSP archive")
    return p


def _look_up(p: Path, search_dirs: Sequence[Path]) -> Path:
    """``p`` if it exists, else the first file of that name in ``search_dirs``, else ``p``."""
    if not search_dirs or p.exists():
        return p
    for d in search_dirs:
        cand = Path(d) / p.name
        if cand.exists():
            return cand
    return p


# --------------------------------------------------------------------------- values
def _bool(text: str) -> bool:
    return text.strip() in ("true", "1")


def _typed_value(typ: str, text: str) -> float | int | bool | str:
    if typ == "Real":
        return float(text)
    if typ == "Integer":
        return int(text)
    if typ == "Boolean":
        return _bool(text)
    return text


def _loc(path: Path, el: etree._Element) -> Location:
    return Location(str(path), el.sourceline)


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
            value = _typed_value(typ, raw)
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


def _split_hierarchical(name: str, components: Mapping[str, Any]) -> tuple[str, str] | None:
    """``"Plant.mass.m"`` -> ``("Plant", "mass.m")`` for the longest matching element name."""
    best = None
    for cname in components:
        if name.startswith(cname + ".") and (best is None or len(cname) > len(best)):
            best = cname
    if best is None:
        return None
    return best, name[len(best) + 1:]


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


def _annotations(el: etree._Element, atype: str) -> list[etree._Element]:
    return [a for a in el.iterfind("ssd:Annotations/ssc:Annotation", NS) if a.get("type") == atype]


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


def load(
    path: str | Path,
    *,
    extract_dir: str | Path | None = None,
    check_sources: bool = True,
    extra_parameters: Iterable[ParameterValue] = (),
    search_dirs: Sequence[str | Path] = (),
) -> SystemStructure:
    """Load, validate, check and flatten a system structure.

    Nested systems (SSP 1.0 section 5.3) become one flat set of components named by
    :func:`element_path_name`, connected from component to component through the
    system connectors between them.  Parameter bindings are applied at every level
    (SSP 1.0 section 5.2.3): a component's with its variables' names, a system's with
    hierarchical names relative to it (a system connector by its name); of several
    bindings of one element a later one wins, and a binding of a system wins over the
    bindings of the systems and components inside it.  A value for a system
    connector is applied to every component variable that the connector feeds.

    Parameters
    ----------
    path
        SSD folder (``SystemStructure.ssd`` or its only ``.ssd``), ``.ssd`` file or ``.ssp`` archive.
    extract_dir
        Where to extract an archive (default: a temporary folder owned by the result).
    check_sources
        Require every component's FMU file to exist.
    extra_parameters
        Values with hierarchical names (``Element.name``) bound after the SSD's own bindings.
    search_dirs
        Folders where a source (FMU, SSV, SSM) of an SSD folder or ``.ssd`` file that is not
        where the SSD places it is looked up by its file name, in order (not for archives).
        A source tree whose ``resources/...`` are made by a build uses it.

    Raises
    ------
    SspError
        Anything wrong with the files or the structure; the message names file, line and element.
    """
    ssd_path, keep, from_archive = resolve_input(path, extract_dir)
    search = () if from_archive else tuple(Path(d) for d in search_dirs)
    rd = _Reader(ssd_path, ssd_path.parent if from_archive else None, ssd_path.parent, search, check_sources)
    root = parse_xml(ssd_path, "ssd")
    units = _parse_units(root)
    top = _parse_system(root.find("ssd:System", NS), (), rd)
    systems = list(_walk(top))
    components = list(_leaves(top))

    hops: list[_Hop] = []
    sinks: dict[_Node, _Hop] = {}
    enumerations = _parse_enumerations(root)
    for s in systems:
        hops += _parse_hops(s, ssd_path, units, enumerations, sinks)
    connections, feeds = _flatten(hops, units)
    bounds = tuple(b for s in systems for b in _parse_envelope(s, ssd_path))
    resolver = _Resolver(top, feeds)

    params = {c.name: dict(c.parameters) for c in components}
    sources = {c.name: c.path for c in components}
    unbound: list[str] = []
    for s in sorted(systems, key=lambda s: -len(s.path)):  # inner systems first: outer bindings win
        _bind(resolver, s.path, s.bindings, params, sources, unbound, rd.warnings)
    st = SystemStructure(
        name=root.get("name"),
        system_name=top.name,
        ssd_path=ssd_path,
        components=tuple(replace(c, parameters=params[c.name]) for c in components),
        connections=tuple(connections),
        default_experiment=_parse_default_experiment(root, ssd_path),
        order=tuple(_order(top, ssd_path)),
        units=units,
        unbound=tuple(unbound),
        bounds=bounds,
        warnings=tuple(rd.warnings),
        systems=tuple(s.node() for s in systems),
        _keepalive=keep,
        _resolver=resolver,
    )
    extra = list(extra_parameters)
    if extra:
        st = st.with_parameters(extra)
    return st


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
            raise SspError(f"{where}: ssd:Connection {label}: end connector is of kind {b[1].kind!r}, "
                           "not an input (output -> output?)")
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


# --------------------------------------------------------------------------- hierarchical names
def _fmu_variable_names(path: Path) -> frozenset[str] | None:
    """The names of an FMU's variables from its ``modelDescription.xml``, or ``None`` if it cannot be read."""
    try:
        with open_archive(path, "FMU") as zf:
            data = read_member(zf, "modelDescription.xml", path)
        refuse_doctype(data, str(path))
        root = etree.fromstring(data, secure_parser())
    except (OSError, KeyError, zipfile.BadZipFile, etree.XMLSyntaxError, SspError):
        return None
    return frozenset(v.get("name") for v in root.iterfind("ModelVariables/ScalarVariable"))


class _Resolver:
    """Hierarchical parameter names (SSP 1.0 section 5.2.3) over the systems of one SSD.

    In a system, a name is a connector of the system, or an element's name, a dot
    and a name in that element (for a component, its variable's name).  Names
    with dots may match several variables (punning); the value goes to each that
    exists.
    """

    def __init__(self, top: _System, feeds: Mapping[tuple[tuple[str, ...], str], list[tuple[str, str, Any]]]):
        self._systems: dict[tuple[str, ...], tuple[frozenset[str], dict[str, tuple[str, Any]]]] = {}
        for s in _walk(top):
            elements = {n: ("C", e.name) if isinstance(e, Component) else ("S", e.path)
                        for n, e in s.elements.items()}
            self._systems[s.path] = (frozenset(s.connectors), elements)
        self.feeds = feeds
        self._names: dict[Path | None, frozenset[str] | None] = {}

    def _targets(self, system: tuple[str, ...], name: str) -> list[_Node]:
        connectors, elements = self._systems[system]
        out: list[_Node] = [("S", system, name)] if name in connectors else []
        for local, (kind, ref) in elements.items():
            if name.startswith(local + "."):
                rest = name[len(local) + 1:]
                out += [("C", ref, rest)] if kind == "C" else self._targets(ref, rest)
        return out

    def targets(self, system: tuple[str, ...], name: str, sources: Mapping[str, Path]) -> list[_Node]:
        """What ``name`` in the bindings of ``system`` names; ``sources`` maps components to their FMU files."""
        out = self._targets(system, name)
        if not out and not system:
            split = _split_hierarchical(name, sources)  # a flat name of element_path_name
            out = [("C", *split)] if split else []
        if len(out) > 1:
            out = self._existing(out, sources)
        return out

    def _existing(self, targets: list[_Node], sources: Mapping[str, Path]) -> list[_Node]:
        """Of several variables of one name those the FMUs have (all of them if an FMU cannot be read)."""
        keep = []
        for t in targets:
            if t[0] == "C":
                p = sources.get(t[1])
                if p not in self._names:
                    self._names[p] = None if p is None else _fmu_variable_names(p)
                names = self._names[p]
                if names is None:
                    return targets
                if t[2] not in names:
                    continue
            keep.append(t)
        # none exists: the longest element name, so that the FMU check names the missing variable
        return keep or [max((t for t in targets if t[0] == "C"), key=lambda t: len(t[1]))]


def _through(transform: Any, pv: ParameterValue, via: str) -> Any:
    if transform is None:
        return pv.value
    try:
        return transform(pv.value)
    except (TypeError, ValueError):
        raise SspError(f"{pv.origin}: {pv.name}: the value {pv.value!r} cannot pass the transformation of the "
                       f"connection from system connector {via}") from None


def _bind(resolver: _Resolver | None, system: tuple[str, ...], values: Iterable[ParameterValue],
          params: dict[str, dict[str, ParameterValue]], sources: Mapping[str, Path], unbound: list[str],
          warnings: list[str]) -> None:
    """Bind ``values`` (names relative to ``system``) over ``params``, in order, so that later values win."""
    for pv in values:
        if resolver is None:
            split = _split_hierarchical(pv.name, params)
            targets: list[_Node] = [("C", *split)] if split else []
        else:
            targets = resolver.targets(system, pv.name, sources)
        if not targets:
            unbound.append(f"{pv.origin}: {pv.name}")
            continue
        for kind, owner, local in targets:
            if kind == "C":
                params[owner][local] = replace(pv, name=local)
                continue
            via = _node_name((kind, owner, local))
            fed = resolver.feeds.get((owner, local), ()) if resolver is not None else ()
            if not fed:
                warnings.append(f"{pv.origin}: {pv.name}: system connector {via} feeds no component variable; "
                                "the value is not applied")
            for comp, var, transform in fed:
                params[comp][var] = replace(pv, name=var, value=_through(transform, pv, via))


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
