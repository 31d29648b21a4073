"""SSP 1.0 system structure: secure loading, schema validation and static checks.

A :class:`SystemStructure` is built from an SSD directory, an ``.ssd`` file or
an ``.ssp`` archive and checked without loading or running any FMU: unknown
elements and connectors, type and unit mismatches, output-to-output
connections, two sources into one input, duplicate names and bad step sizes
are reported as :class:`~orchestration.errors.SspError` naming the file, the line
and the element.

Parameter bindings follow the standard (SSP 1.0, ``ParameterBinding``):

- names in a component's bindings are local to the component (FMU variable
  names); names in the system's bindings are hierarchical (``Element.name``);
- ``prefix`` is prepended to every name of the parameter source, then an
  optional ``ParameterMapping`` renames (and may transform) the names;
- among the bindings of one element, a later binding wins; a binding at the
  system level wins over a binding at a component;
- names that match no variable are ignored (they are listed in
  :attr:`SystemStructure.warnings` once the FMUs are known, see
  :func:`orchestration.master.check_against_fmus`).

Connections may carry ``ssc:LinearTransformation`` (``target = factor * source
+ offset``, Real only), ``ssc:BooleanMappingTransformation`` or
``ssc:IntegerMappingTransformation`` (values without an entry pass unchanged),
and unit conversion between connector units defined in ``ssd:Units`` unless
``suppressUnitConversion`` is set.

Two annotations of our own (type ``org.microraptor.cosim``, prefix ``mr:``),
which other tools ignore:

- ``mr:Envelope`` on the system, a list of ``mr:Bound element= variable= min=
  max=``: physical bounds of a healthy run; the master stops a run that leaves
  them (diverged), naming the variable, its value, the bound and the time;
- ``mr:Delay`` on a connection: the declared break of an algebraic loop (a
  cycle of direct feed-through); the initial propagation leaves its input at
  its start value.  A loop with no such connection is refused.

XML is parsed with entity resolution, DTD loading and network access off, and
documents with a DOCTYPE are refused.  Archives are extracted with every member
path checked: no absolute paths, no ``..``, no links, bounded total size.
"""

from __future__ import annotations

import difflib
import math
import re
import shutil
import stat
import tempfile
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from decimal import Decimal, InvalidOperation
from functools import cache
from pathlib import Path, PurePosixPath
from typing import Any
from urllib.parse import unquote, urlparse

from lxml import etree

from orchestration.errors import SspError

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

MAX_ARCHIVE_BYTES = 4 * 1024**3
"""Upper bound of the total uncompressed size of an ``.ssp`` archive (bytes)."""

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
    """An ``ssd:Connector`` of a component: name, kind, type (``None`` if untyped), unit."""

    name: str
    kind: str
    type: str | None
    unit: str | None
    location: Location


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
    """An ``ssd:Connection`` from ``start_element.start_connector`` to ``end_element.end_connector``.

    ``transform`` is the callable applied to each transferred value (``None``:
    identity); it composes unit conversion and the connection's transformation.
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
    comes from an ``osp:StepSizeHint`` annotation.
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

    def connector(self, name: str) -> Connector | None:
        for c in self.connectors:
            if c.name == name:
                return c
        return None


@dataclass(frozen=True)
class DefaultExperiment:
    """``ssd:DefaultExperiment`` plus the ``osp:FixedStepAlgorithm`` base step (s)."""

    start_time: float = 0.0
    stop_time: float | None = None
    base_step_size: float | None = None


@dataclass(frozen=True)
class SystemStructure:
    """A flat SSP system: components, connections, parameters, default experiment.

    Built by :func:`load`; runs no FMU code.  ``order`` is the Gauss-Seidel
    order of the components: the ``mr:ExecutionOrder`` annotation of the system
    if present, else the order of the elements in the SSD.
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
    _keepalive: Any = field(default=None, repr=False, compare=False)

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
        """Return a copy with system-level values (hierarchical names) bound last, so they win."""
        comps = {c.name: dict(c.parameters) for c in self.components}
        unbound = list(self.unbound)
        for pv in values:
            target = _split_hierarchical(pv.name, comps)
            if target is None:
                unbound.append(f"{pv.origin}: {pv.name}")
                continue
            cname, local = target
            comps[cname][local] = replace(pv, name=local)
        new = tuple(replace(c, parameters=comps[c.name]) for c in self.components)
        return replace(self, components=new, unbound=tuple(unbound))

    def with_source(self, element: str, path: str | Path) -> SystemStructure:
        """Return a copy whose component ``element`` runs the FMU ``path`` (its connectors and bindings kept).

        Nothing is checked against the new FMU here (see
        :func:`orchestration.master.check_against_fmus`); ``path`` must exist.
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
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise SspError(f"{path}: cannot read: {exc.strerror or exc}") from exc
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
def _safe_extract(archive: Path, dest: Path) -> None:
    try:
        zf = zipfile.ZipFile(archive)
    except (OSError, zipfile.BadZipFile) as exc:
        raise SspError(f"{archive}: not a readable SSP (zip) archive: {exc}") from exc
    with zf:
        total = 0
        dest_resolved = dest.resolve()
        for info in zf.infolist():
            name = info.filename
            p = PurePosixPath(name.replace("\\", "/"))
            mode = info.external_attr >> 16
            if p.is_absolute() or ".." in p.parts or re.match(r"^[A-Za-z]:", name):
                raise SspError(f"{archive}: member {name!r} escapes the archive folder")
            if stat.S_ISLNK(mode):
                raise SspError(f"{archive}: member {name!r} is a symbolic link")
            total += info.file_size
            if total > MAX_ARCHIVE_BYTES:
                raise SspError(f"{archive}: uncompressed size exceeds {MAX_ARCHIVE_BYTES} bytes")
            target = (dest / p).resolve()
            if dest_resolved != target and dest_resolved not in target.parents:
                raise SspError(f"{archive}: member {name!r} escapes the archive folder")
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            with zf.open(info) as src, open(target, "wb") as out:
                shutil.copyfileobj(src, out)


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
        _safe_extract(p, dest)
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


_MAP_VALUE = {"Boolean": _bool, "Integer": int, "Enumeration": str}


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


def _parse_connectors(el: etree._Element, path: Path, owner: str) -> tuple[Connector, ...]:
    out: list[Connector] = []
    seen: set[str] = set()
    for c in el.iterfind("ssd:Connectors/ssd:Connector", NS):
        name = c.get("name")
        where = _loc(path, c)
        if name in seen:
            raise SspError(f"{where}: {owner}: duplicate ssd:Connector name {name!r}")
        seen.add(name)
        typ, unit = None, None
        for t in CONNECTOR_TYPES:
            te = c.find(f"ssc:{t}", NS)
            if te is not None:
                typ, unit = t, te.get("unit")
        if typ == "Binary":
            raise SspError(f"{where}: {owner}: connector {name!r} of type Binary is not supported")
        out.append(Connector(name, c.get("kind"), typ, unit, where))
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


def load(
    path: str | Path,
    *,
    extract_dir: str | Path | None = None,
    check_sources: bool = True,
    extra_parameters: Iterable[ParameterValue] = (),
    search_dirs: Sequence[str | Path] = (),
) -> SystemStructure:
    """Load, validate and check a system structure.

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
    root_dir = ssd_path.parent if from_archive else None
    base_dir = ssd_path.parent
    search = () if from_archive else tuple(Path(d) for d in search_dirs)
    root = parse_xml(ssd_path, "ssd")
    system = root.find("ssd:System", NS)
    units = _parse_units(root)

    warnings: list[str] = []
    sys_connectors = _parse_connectors(system, ssd_path, f"System {system.get('name')!r}")
    components: list[Component] = []
    comp_xml: dict[str, etree._Element] = {}
    elements = system.find("ssd:Elements", NS)
    for el in (elements if elements is not None else []):
        if not isinstance(el.tag, str):
            continue
        where = _loc(ssd_path, el)
        local = etree.QName(el).localname
        name = el.get("name")
        if local != "Component":
            raise SspError(f"{where}: ssd:{local} {name!r}: only flat systems of components are supported")
        if name in comp_xml:
            raise SspError(f"{where}: duplicate element name {name!r}")
        comp_xml[name] = el
        ctype = el.get("type", FMU_MIME)
        if ctype != FMU_MIME:
            raise SspError(f"{where}: Component {name!r}: type {ctype!r} is not supported (only FMUs)")
        impl = el.get("implementation", "any")
        if impl not in ("any", "CoSimulation"):
            raise SspError(f"{where}: Component {name!r}: implementation {impl!r} is not supported")
        source = el.get("source")
        fmu_path = _look_up(_resolve_uri(source, base_dir, root_dir, where, f"Component {name!r} source"), search)
        if check_sources and not fmu_path.is_file():
            raise SspError(f"{where}: Component {name!r}: source {source!r} not found ({fmu_path})")
        hint = None
        for ann in _annotations(el, OSP_ANNOTATION):
            h = ann.find("osp:StepSizeHint", NS)
            if h is not None:
                try:
                    hint = float(h.get("value"))
                except (TypeError, ValueError):
                    raise SspError(f"{_loc(ssd_path, h)}: Component {name!r}: osp:StepSizeHint needs a "
                                   "numeric value (s)") from None
                if not (hint > 0.0 and math.isfinite(hint)):
                    raise SspError(f"{_loc(ssd_path, h)}: Component {name!r}: osp:StepSizeHint value {hint} "
                                   "must be a positive number of seconds")
        params: dict[str, ParameterValue] = {}
        for pv in _parse_bindings(el, ssd_path, root_dir, base_dir, search, warnings):
            params[pv.name] = pv
        connectors = _parse_connectors(el, ssd_path, f"Component {name!r}")
        components.append(Component(name, source, fmu_path, ctype, impl, connectors, params, hint, where))

    by_name = {c.name: c for c in components}

    # system-level bindings: hierarchical names, bound after (and so over) component-level ones
    sys_values = _parse_bindings(system, ssd_path, root_dir, base_dir, search, warnings)

    connections = _parse_connections(system, ssd_path, by_name, {c.name for c in sys_connectors}, units)
    order = _parse_order(system, ssd_path, by_name)
    bounds = _parse_envelope(system, ssd_path, by_name)
    st = SystemStructure(
        name=root.get("name"),
        system_name=system.get("name"),
        ssd_path=ssd_path,
        components=tuple(components),
        connections=tuple(connections),
        default_experiment=_parse_default_experiment(root, ssd_path),
        order=order,
        units=units,
        bounds=bounds,
        warnings=tuple(warnings),
        _keepalive=keep,
    )
    st = st.with_parameters(sys_values)
    extra = list(extra_parameters)
    if extra:
        st = st.with_parameters(extra)
    return st


def _parse_order(system: etree._Element, path: Path, by_name: Mapping[str, Component]) -> tuple[str, ...]:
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


def _parse_envelope(system: etree._Element, path: Path,
                    by_name: Mapping[str, Component]) -> tuple[Bound, ...]:
    """``mr:Envelope`` annotations of the system: physical bounds that a healthy run stays inside."""
    out: list[Bound] = []
    for ann in _annotations(system, MR_ANNOTATION):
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
            out.append(Bound(elem, var, lo, hi, where))
    return tuple(out)


def _is_delayed(connection: etree._Element) -> bool:
    """``mr:Delay`` annotation on a connection: the declared break of an algebraic loop."""
    return any(a.find("mr:Delay", NS) is not None for a in _annotations(connection, MR_ANNOTATION))


def _unit_transform(src: Connector, dst: Connector, units: Mapping[str, Unit], where: Location,
                    label: str) -> Any:
    if src.unit is None or dst.unit is None or src.unit == dst.unit:
        return None
    us, ut = units.get(src.unit), units.get(dst.unit)
    if us is None or ut is None:
        raise SspError(
            f"{where}: ssd:Connection {label}: units {src.unit!r} and {dst.unit!r} differ and are not both "
            "defined in ssd:Units (set suppressUnitConversion='true' to connect them anyway)"
        )
    if us.base != ut.base:
        raise SspError(f"{where}: ssd:Connection {label}: units {src.unit!r} and {dst.unit!r} "
                       "are incompatible")
    if us.factor == ut.factor and us.offset == ut.offset:
        return None
    return UnitConversion(us, ut)


def _parse_connections(system: etree._Element, path: Path, by_name: Mapping[str, Component],
                       sys_connectors: set[str], units: Mapping[str, Unit]) -> list[Connection]:
    out: list[Connection] = []
    sinks: dict[tuple[str, str], Connection] = {}
    for ce in system.iterfind("ssd:Connections/ssd:Connection", NS):
        where = _loc(path, ce)
        se, sc = ce.get("startElement"), ce.get("startConnector")
        ee, ec = ce.get("endElement"), ce.get("endConnector")
        label = f"{se}.{sc} -> {ee}.{ec}"
        if se is None or ee is None:
            raise SspError(f"{where}: ssd:Connection {label}: connections to system connectors "
                           "are not supported")
        ends = []
        for elem, conn, role in ((se, sc, "start"), (ee, ec, "end")):
            comp = by_name.get(elem)
            if comp is None:
                raise SspError(f"{where}: ssd:Connection {label}: unknown {role}Element {elem!r}")
            c = comp.connector(conn)
            if c is None:
                raise SspError(f"{where}: ssd:Connection {label}: element {elem!r} has no connector {conn!r}")
            ends.append(c)
        src, dst = ends
        if src.kind not in SOURCE_KINDS:
            raise SspError(f"{where}: ssd:Connection {label}: start connector is of kind {src.kind!r}, "
                           "not an output")
        if dst.kind not in SINK_KINDS:
            raise SspError(f"{where}: ssd:Connection {label}: end connector is of kind {dst.kind!r}, "
                           "not an input (output -> output?)")
        if (ee, ec) in sinks:
            raise SspError(f"{where}: ssd:Connection {label}: input {ee}.{ec} already has a source "
                           f"({sinks[(ee, ec)].label}, line {sinks[(ee, ec)].location.line})")
        transformation = _parse_transformation(ce, path)
        styp = "Integer" if src.type == "Enumeration" else src.type
        dtyp = "Integer" if dst.type == "Enumeration" else dst.type
        if styp and dtyp and styp != dtyp:
            raise SspError(f"{where}: ssd:Connection {label}: type mismatch {src.type} -> {dst.type}")
        ctype = styp or dtyp
        if isinstance(transformation, LinearTransformation) and ctype not in ("Real", None):
            raise SspError(f"{where}: ssd:Connection {label}: LinearTransformation on a {ctype} connection")
        if isinstance(transformation, MappingTransformation) and ctype not in (transformation.type, None):
            raise SspError(f"{where}: ssd:Connection {label}: {transformation.type}MappingTransformation "
                           f"on a {ctype} connection")
        suppress = ce.get("suppressUnitConversion", "false") in ("true", "1")
        unit_tf = None if suppress else _unit_transform(src, dst, units, where, label)
        if unit_tf is not None and transformation is not None:
            transform: Any = ComposedTransformation(unit_tf, transformation)
        else:
            transform = unit_tf or transformation
        conn = Connection(se, sc, ee, ec, transformation, suppress, where, transform, _is_delayed(ce))
        sinks[(ee, ec)] = conn
        out.append(conn)
    return out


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
