"""Hierarchical parameter names (SSP 1.0 section 5.2.3) resolved over the systems of one SSD, and applied."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from lxml import etree

from orchestration.errors import SspError

from ..input_files import open_archive, read_member
from .connections import _Node, _node_name
from .documents import refuse_doctype, secure_parser
from .elements import _System, _walk
from .names import split_hierarchical
from .records import Component, ParameterValue


# --------------------------------------------------------------------------- hierarchical names
def _fmu_variable_names(path: Path) -> frozenset[str] | None:
    """The names of an FMU's variables from its ``modelDescription.xml``, or ``None`` if it cannot be read."""
    try:
        with open_archive(path, "FMU") as zf:
            data = read_member(zf, "modelDescription.xml", path)
        refuse_doctype(data, str(path))
        root = etree.fromstring(data, secure_parser())
    except (KeyError, etree.XMLSyntaxError, SspError):  # open_archive reports an unreadable file as SspError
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
            split = split_hierarchical(name, sources)  # a flat name of element_path_name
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
    except TypeError:  # a value of another type than the connector's (the transformations take any number)
        raise SspError(f"{pv.origin}: {pv.name}: the value {pv.value!r} cannot pass the transformation of the "
                       f"connection from system connector {via}") from None


def _bind(resolver: _Resolver | None, system: tuple[str, ...], values: Iterable[ParameterValue],
          params: dict[str, dict[str, ParameterValue]], sources: Mapping[str, Path], unbound: list[str],
          warnings: list[str]) -> None:
    """Bind ``values`` (names relative to ``system``) over ``params``, in order, so that later values win."""
    for pv in values:
        if resolver is None:
            split = split_hierarchical(pv.name, params)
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
