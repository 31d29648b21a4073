"""Planning: one :class:`RunSpec` a variant and sample, seeds drawn from the master seed, common random numbers."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import ssp
from .records import Campaign, CampaignError, RunSpec, Value


# --------------------------------------------------------------------------- planning
def run_seed(master_seed: int, sample: int) -> int:
    """The seed of dispersion sample ``sample`` (a 32-bit integer)."""
    return int(np.random.SeedSequence(master_seed, spawn_key=(sample,)).generate_state(1)[0])


def _model_variables(path: Path) -> dict[str, Any]:
    from fmpy import read_model_description

    from ..model_description import inspect_fmu_archive

    inspect_fmu_archive(path, "campaign")  # bounded and secure before fmpy reads it
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises plain exceptions
        raise CampaignError(f"cannot read the FMU {path}: {exc}") from exc
    return {v.name: v for v in md.modelVariables}


def _split(name: str, components: Mapping[str, Any], what: str) -> tuple[str, str]:
    split = ssp.split_hierarchical(name, components)
    if split is None or not split[1]:
        raise CampaignError(f"{what} {name!r}: names no element of the system (use Element.variable)")
    return split


def _start(v: Any) -> Value | None:
    """A model description variable's start value, typed (an Enumeration's is its Integer)."""
    if v.start is None:
        return None
    return ssp.typed_value("Integer" if v.type == "Enumeration" else v.type, str(v.start))


def plan(campaign: Campaign, runs: int | None = None) -> Plan:
    """Check ``campaign`` against its system and FMUs (no FMU code runs) and plan its runs.

    Run ``i`` is sample ``i % runs`` of variant ``i // runs``; the :class:`Plan` makes each
    run's specification when it is asked for.

    Raises
    ------
    CampaignError
        A parameter or signal that the system does not have, a non-settable
        target, a relative dispersion of a non-Real parameter.
    SspError
        The system cannot be loaded.
    """
    n = campaign.runs if runs is None else int(runs)
    if n < 1:
        raise CampaignError(f"runs = {n}: a campaign needs at least one run per variant")
    structure = ssp.load(campaign.system)
    comps = {c.name: c for c in structure.components}
    variables = {c.name: _model_variables(c.path) for c in structure.components}

    def var(name: str, what: str) -> Any:
        cname, local = _split(name, comps, what)
        v = variables[cname].get(local)
        if v is None:
            raise CampaignError(f"{what} {name!r}: element {cname!r} ({comps[cname].source}) has no variable "
                                f"{local!r}")
        return v

    def settable(name: str, what: str) -> Any:
        v = var(name, what)
        if v.causality not in ("parameter", "input") or v.variability == "constant":
            raise CampaignError(f"{what} {name!r}: a {v.causality} variable cannot be set")
        return v

    for name, _ in campaign.parameters:
        settable(name, "parameter")
    ssv_values: dict[str, dict[str, Value]] = {}
    for vt in campaign.variants:
        for name, _ in vt.parameters:
            settable(name, f"variant {vt.name!r}: parameter")
        ssv_values[vt.name] = {}
        for spec in vt.ssv:
            element, sep, file = spec.rpartition("=")
            if sep and element not in comps:
                raise CampaignError(f"variant {vt.name!r}: ssv {spec!r}: no element {element!r}")
            for pv in ssp.load_ssv(file):
                name = f"{element}.{pv.name}" if sep else pv.name
                settable(name, f"variant {vt.name!r}: {Path(file).name}:")
                ssv_values[vt.name][name] = pv.value
    for d in campaign.dispersions:
        for t in d.targets:
            v = settable(t, f"dispersion {d.name!r}: target")
            if d.mode != "absolute" and v.type != "Real":
                raise CampaignError(f"dispersion {d.name!r}: mode {d.mode!r} on the {v.type} {t!r}")
    for s in campaign.metrics.signals():
        var(s, "metric signal")
    for s in campaign.metrics.saturation:
        for lim in (s.low, s.high):
            if isinstance(lim, str):
                var(lim, f"saturation {s.name!r}: limit")

    def nominal(name: str, bound: Mapping[str, Value]) -> Value | None:
        if name in bound:
            return bound[name]
        cname, local = _split(name, comps, "parameter")
        pv = comps[cname].parameters.get(local)
        return pv.value if pv is not None else _start(variables[cname][local])

    start = float(structure.default_experiment.start_time)
    if campaign.stop_time is not None and not campaign.stop_time > start:
        raise CampaignError(f"stop_time = {campaign.stop_time:g} s is not after the start time {start:g} s of "
                            f"{structure.ssd_path.name}")
    dispersed = {t for d in campaign.dispersions for t in d.targets}
    variants = []
    for vt in campaign.variants:
        from_ssv = {k: v for k, v in ssv_values[vt.name].items()
                    if k not in dict(vt.parameters) and k not in dict(campaign.parameters)}
        variants.append((vt.name, from_ssv, from_ssv | dict(campaign.parameters) | dict(vt.parameters)))

    def spec(run_id: int) -> RunSpec:
        iv, k = divmod(run_id, n)
        name, from_ssv, bound = variants[iv]
        seed = run_seed(campaign.seed, k)
        values = dict(bound)
        for d in campaign.dispersions:
            draw = d.draw(seed, k)
            for t in d.targets:
                values[t] = d.apply(draw, nominal(t, bound))
        limits = tuple(
            (s.name, *(None if lim is None else float(nominal(lim, values)) if isinstance(lim, str)
                       else float(lim) for lim in (s.low, s.high)))
            for s in campaign.metrics.saturation
        )
        own = tuple((k2, v) for k2, v in values.items() if k2 not in from_ssv or k2 in dispersed)
        rest = tuple((k2, v) for k2, v in values.items() if k2 in from_ssv and k2 not in dispersed)
        return RunSpec(campaign.name, run_id, name, k, seed, campaign.system, own, campaign.metrics, limits,
                       campaign.stop_time, campaign.step_size, campaign.algorithm, rest)

    return Plan(n * len(variants), spec)


class Plan(Sequence[RunSpec]):
    """The runs of a campaign, made as they are asked for: planning a billion runs costs nothing.

    Run ``i`` is sample ``i % runs`` of variant ``i // runs``; indexing and iteration give
    the same :class:`RunSpec` each time (every value is drawn from the run's own seed).
    """

    def __init__(self, count: int, make: Callable[[int], RunSpec]) -> None:
        self._count, self._make = count, make

    def __len__(self) -> int:
        return self._count

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, slice):
            return [self._make(i) for i in range(*index.indices(self._count))]
        i = index + self._count if index < 0 else index
        if not 0 <= i < self._count:
            raise IndexError(index)
        return self._make(i)

    def __iter__(self) -> Iterator[RunSpec]:
        return (self._make(i) for i in range(self._count))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and len(other) == len(self) and all(
            a == b for a, b in zip(self, other, strict=True))

    __hash__ = None  # type: ignore[assignment]
