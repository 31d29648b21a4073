"""Static checks of a system against its FMUs: connectors, parameter bindings, algebraic loops.

No FMU code runs: only model descriptions are read (bounded and securely).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from orchestration.errors import SspError

from .model_description import (
    VariableInfo,
    coerce,
    feedthrough_of,
    inspect_fmu_archive,
    settable_before_init,
    variables_of,
)
from .ssp import (
    SystemStructure,
    did_you_mean,
)

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class FmuCheck:
    """Outcome of checking an SSD against its FMUs' model descriptions (no FMU code is run)."""

    errors: tuple[str, ...]
    warnings: tuple[str, ...]


_KIND_CAUSALITY = {
    "input": ("input",), "output": ("output",), "inout": ("input", "output"),
    "parameter": ("parameter",), "calculatedParameter": ("calculatedParameter",),
}


def _check_component(comp: Any, variables: Mapping[str, VariableInfo]) -> tuple[list[str], list[str]]:
    errors, warnings = [], []
    for c in comp.connectors:
        v = variables.get(c.name)
        if v is None:
            errors.append(f"{c.location}: Component {comp.name!r}: the FMU has no variable for connector "
                          f"{c.name!r}")
            continue
        if v.causality not in _KIND_CAUSALITY.get(c.kind, ()):
            errors.append(f"{c.location}: Component {comp.name!r}: connector {c.name!r} of kind {c.kind!r} "
                          f"but the FMU variable has causality {v.causality!r}")
        ctype = "Integer" if c.type == "Enumeration" else c.type
        if ctype is not None and ctype != v.type:
            errors.append(f"{c.location}: Component {comp.name!r}: connector {c.name!r} is {c.type} but the "
                          f"FMU variable is {v.type}")
    for name, pv in comp.parameters.items():
        v = variables.get(name)
        if v is None:
            settable = [n for n, x in variables.items() if settable_before_init(x)]
            warnings.append(f"{pv.origin}: parameter {name!r} matches no variable of Component "
                            f"{comp.name!r}{did_you_mean(name, settable)}")
            continue
        if not settable_before_init(v):
            errors.append(f"{pv.origin}: {comp.name}.{name} (causality {v.causality}, variability "
                          f"{v.variability}) cannot be parameterised")
            continue
        try:
            coerce(pv.value, v.type, f"{pv.origin}: {comp.name}.{name}")
        except SspError as exc:
            errors.append(str(exc))
    return errors, warnings


def algebraic_loop(structure: SystemStructure,
                   feedthrough: Mapping[str, Mapping[str, tuple[str, ...] | None]]) -> list[Any] | None:
    """The first cycle of connections through direct feed-through that no ``mr:Delay`` breaks.

    ``feedthrough[element][output]`` lists the inputs the output depends on
    directly (``None``: every input); an element missing from the mapping has
    no feed-through.  Returns the connections of the cycle, in order, or None.
    """
    live = [c for c in structure.connections if not c.delayed]
    succ: dict[int, list[int]] = {k: [] for k in range(len(live))}
    for a, ca in enumerate(live):
        ft = feedthrough.get(ca.end_element, {})
        for b, cb in enumerate(live):
            if cb.start_element != ca.end_element or cb.start_connector not in ft:
                continue
            deps = ft[cb.start_connector]
            if deps is None or ca.end_connector in deps:
                succ[a].append(b)
    color = [0] * len(live)  # 0 new, 1 on the path, 2 done
    path: list[int] = []

    def visit(a: int) -> list[int] | None:
        color[a] = 1
        path.append(a)
        for b in succ[a]:
            if color[b] == 1:
                return path[path.index(b):]
            if color[b] == 0:
                found = visit(b)
                if found:
                    return found
        path.pop()
        color[a] = 2
        return None

    for a in range(len(live)):
        if color[a] == 0:
            cycle = visit(a)
            if cycle:
                return [live[k] for k in cycle]
    return None


def loop_message(cycle: Sequence[Any]) -> str:
    """One line naming the file, the line and every connection of an unbroken algebraic loop."""
    first = cycle[0]
    chain = " -> ".join(f"{c.start_element}.{c.start_connector}" for c in cycle)
    return (f"{first.location}: algebraic loop {chain} -> {first.start_element}.{first.start_connector}: "
            "every FMU on it declares direct feed-through (ModelStructure), and no connection of it "
            "declares how to break it (annotate one with mr:Delay)")


def ignored(unbound: str) -> str:
    """The warning for a parameter value that matches nothing and is ignored."""
    return f"{unbound} (ignored)" if unbound.endswith("?") else f"{unbound}; ignored"


def unbound_error(unbound: str, option: str) -> str:
    """The error for a parameter value that matches nothing (``option`` ignores it instead)."""
    guess = "" if unbound.endswith("?") else "a misspelt name? "
    return f"{unbound} ({guess}{option} ignores it)"


def unbound_elements(structure: SystemStructure) -> list[str]:
    """One line for each system-level value whose name matches no element, with the closest element names."""
    names = [c.name for c in structure.components]
    out = []
    for u in structure.unbound:
        value_name = u.rsplit(": ", 1)[-1]
        out.append(f"{u}: matches no element{did_you_mean(value_name.split('.', 1)[0], names)}")
    return out


def check_against_fmus(structure: SystemStructure, *, lenient_parameters: bool = False,
                       only: Iterable[str] | None = None) -> FmuCheck:
    """Check connectors, parameter bindings and algebraic loops against each FMU's modelDescription.xml.

    Parameters that match no variable are errors, or warnings with ``lenient_parameters``.
    ``only`` checks these components' FMUs alone (e.g. a replaced one), and not the loops,
    which need every FMU.
    """
    from fmpy import read_model_description

    errors: list[str] = []
    unbound = unbound_elements(structure) if only is None else []
    warnings: list[str] = []
    feedthrough: dict[str, Any] = {}
    chosen = None if only is None else set(only)
    for comp in structure.components:
        if chosen is not None and comp.name not in chosen:
            continue
        try:
            inspect_fmu_archive(comp.path, f"{comp.location}: Component {comp.name!r}")
        except SspError as exc:
            errors.append(str(exc))
            continue
        try:
            md = read_model_description(str(comp.path), validate=True)
        except Exception as exc:
            errors.append(f"{comp.location}: Component {comp.name!r}: invalid FMU {comp.source!r}: {exc}")
            continue
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            errors.append(f"{comp.location}: Component {comp.name!r}: {comp.source!r} is not an FMI 2.0 "
                          "Co-Simulation FMU")
            continue
        variables = variables_of(md)
        feedthrough[comp.name] = feedthrough_of(md)
        e, w = _check_component(comp, variables)
        errors += e
        unbound += w
    if lenient_parameters:
        warnings += [ignored(u) for u in unbound]
    else:
        errors += [unbound_error(u, "--lenient-parameters") for u in unbound]
    if not errors and chosen is None:
        cycle = algebraic_loop(structure, feedthrough)
        if cycle:
            errors.append(loop_message(cycle))
    return FmuCheck(tuple(errors), tuple(warnings))
