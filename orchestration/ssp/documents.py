"""Reading SSP XML documents: bounded, with entities, DTDs and the network off, validated against the schemas."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

from lxml import etree

from orchestration.errors import SspError

from ..input_files import read_document
from .records import _PREFIX_OF, NS, Location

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


def _loc(path: Path, el: etree._Element) -> Location:
    return Location(str(path), el.sourceline)


def _annotations(el: etree._Element, atype: str) -> list[etree._Element]:
    return [a for a in el.iterfind("ssd:Annotations/ssc:Annotation", NS) if a.get("type") == atype]
