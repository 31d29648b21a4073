"""Load an SSP system structure: read, validate, check, flatten and bind."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path

from .bindings import _bind, _Resolver
from .connections import _flatten, _Hop, _Node, _parse_hops
from .documents import parse_xml
from .elements import (
    _leaves,
    _order,
    _parse_default_experiment,
    _parse_enumerations,
    _parse_envelope,
    _parse_system,
    _parse_units,
    _Reader,
    _walk,
)
from .records import NS, ParameterValue
from .sources import resolve_input
from .structure import SystemStructure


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
