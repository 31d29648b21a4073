"""The flattened system structure: what a run needs of an SSD, and the edits a run makes to it."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from orchestration.errors import SspError

from .bindings import _bind
from .names import NS_PER_S, did_you_mean, seconds_to_ns
from .records import Bound, Component, Connection, DefaultExperiment, ParameterValue, SystemNode, Unit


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
