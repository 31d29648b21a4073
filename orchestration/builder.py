"""Build an :class:`~orchestration.execution.Execution` from a system structure, and set start values."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from typing import Any

from orchestration.errors import SspError

from .algorithm import FixedStepAlgorithm
from .checks import _check_component, algebraic_loop, ignored, loop_message, unbound_elements, unbound_error
from .execution import Execution
from .slave import FmuSlave
from .ssp import (
    ParameterValue,
    SystemStructure,
    did_you_mean,
    seconds_to_ns,
)

log = logging.getLogger(__name__)

def build_execution(
    structure: SystemStructure,
    *,
    algorithm: str = "gauss-seidel",
    step_size: float | None = None,
    start_time: float | None = None,
    slave_factory: Callable[[Any], Any] | None = None,
    check_finite: bool = True,
    lenient_parameters: bool = False,
) -> Execution:
    """Load every component's FMU, apply the parameter bindings and connect them.

    Parameters
    ----------
    structure
        A loaded :class:`~orchestration.ssp.SystemStructure`.
    algorithm
        ``"gauss-seidel"`` (in ``structure.order``) or ``"jacobi"``.
    step_size
        Base step (s); default the SSD's ``osp:FixedStepAlgorithm`` base step.
    start_time
        Start time (s); default the SSD's DefaultExperiment start time.
    slave_factory
        ``component -> slave``; default :class:`FmuSlave` on the component's source.
    check_finite
        Stop at the first non-finite Real output (see :class:`Execution`).
    lenient_parameters
        Ignore (with a warning) parameter bindings that match no variable, as
        the SSP standard permits; by default they are errors, since a
        misspelt name would otherwise silently leave the default in place.

    Raises
    ------
    SspError
        No step size, a bad FMU file, connectors or bindings that do not fit the
        FMUs, an algebraic loop that no ``mr:Delay`` breaks, a bad ``mr:Bound``.
    """
    de = structure.default_experiment
    h = step_size if step_size is not None else de.base_step_size
    if h is None:
        raise SspError(f"{structure.ssd_path}: no step size: give one, or an osp:FixedStepAlgorithm "
                       "baseStepSize in ssd:DefaultExperiment")
    if not h > 0:
        raise SspError(f"step size {h} s must be positive")
    base_ns = seconds_to_ns(h)
    t0 = de.start_time if start_time is None else start_time
    ex = Execution(FixedStepAlgorithm(base_ns, algorithm, structure.order), seconds_to_ns(t0),
                   check_finite=check_finite)
    factory = slave_factory or (lambda comp: FmuSlave(comp.name, comp.path))
    unbound = unbound_elements(structure)
    try:
        for comp in structure.components:
            try:
                slave = factory(comp)
            except SspError as exc:
                raise SspError(f"{comp.location}: {exc}") from None
            ex.add_slave(slave, structure.decimation(comp.name, base_ns))
            errors, warnings = _check_component(comp, slave.variables)
            if errors:
                raise SspError(errors[0])
            unbound += warnings
            for name, pv in comp.parameters.items():
                if name in slave.variables:
                    ex.set_start_value(comp.name, name, pv.value, pv.origin)
        if unbound and not lenient_parameters:
            raise SspError(unbound_error(unbound[0], "lenient_parameters"))
        for u in unbound:
            log.warning("%s", ignored(u))
        for c in structure.connections:
            try:
                ex.connect(c.start_element, c.start_connector, c.end_element, c.end_connector, c.transform,
                           c.delayed)
            except SspError as exc:
                raise SspError(f"{c.location}: {exc}") from exc
        cycle = algebraic_loop(structure, {s.name: s.feedthrough for s in ex.slaves})
        if cycle:
            raise SspError(loop_message(cycle))
        for b in structure.bounds:
            ex.add_bound(b)
    except BaseException:
        for s in ex.slaves:
            s.free()
        raise
    return ex


def apply_start_values(ex: Execution, values: Iterable[ParameterValue]) -> None:
    """Set ``Element.name`` start values (command line) on a built execution."""
    names = {s.name: None for s in ex.slaves}
    from .ssp.names import split_hierarchical

    for pv in values:
        target = split_hierarchical(pv.name, names)
        if target is None:
            hint = did_you_mean(pv.name.split(".", 1)[0], names)
            raise SspError(f"{pv.origin}: {pv.name!r} names no component (use Element.variable){hint}")
        ex.set_start_value(target[0], target[1], pv.value, pv.origin)
