"""The ``microraptor`` command line: ``run``, ``validate``, ``info`` on an SSD folder, ``.ssd`` or ``.ssp``,
and ``campaign run | replay | report`` (Monte Carlo campaigns on Dask, :mod:`orchestration.campaign`).

Exit status: 0 on success, 1 when the input is bad or the run fails (one line
on stderr, partial results kept), 2 for a wrong command line (argparse).
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from dataclasses import replace

from orchestration.errors import OrchestrationError

from . import ssp
from .master import SCHEDULES, check_against_fmus

PROG = "microraptor"


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Run, validate and inspect SSP co-simulations.")
    p.add_argument("-v", "--verbose", action="store_true", help="log FMU messages and warnings")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a system (SSD folder, .ssd file or .ssp archive)")
    r.add_argument("path", help="SSD folder, .ssd file or .ssp archive")
    r.add_argument("--stop-time", type=float, help="stop time in s (default: the SSD's DefaultExperiment)")
    r.add_argument("--start-time", type=float, help="start time in s (default: the SSD's DefaultExperiment)")
    r.add_argument("--step-size", type=float,
                   help="base step in s (default: the SSD's osp:FixedStepAlgorithm baseStepSize)")
    r.add_argument("--algorithm", choices=SCHEDULES, default="gauss-seidel", help="co-simulation schedule")
    r.add_argument("--output-file", help="result file, .csv or .parquet (default: <SSD name>_out.csv)")
    r.add_argument("--start", action="append", default=[], metavar="ELEMENT.NAME=VALUE",
                   help="start value or parameter set before initialisation (repeatable)")
    r.add_argument("--ssv", action="append", default=[], metavar="[ELEMENT=]FILE",
                   help="extra parameter set, bound after the SSD's own (names Element.name, or bare names "
                        "with ELEMENT=); repeatable")
    r.add_argument("--record", action="append", default=[], metavar="ELEMENT.NAME",
                   help="record only these variables (repeatable; default: every output of every component)")
    r.add_argument("--lenient-parameters", action="store_true",
                   help="ignore parameter bindings that match no variable (default: an error)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--quiet", action="store_true", help="no run summary")

    v = sub.add_parser("validate", help="check an SSD (schema, structure) and its FMUs")
    v.add_argument("path")
    v.add_argument("--no-fmus", action="store_true", help="check the SSD only, not the FMUs")
    v.add_argument("--lenient-parameters", action="store_true",
                   help="parameter bindings that match no variable are warnings, not errors")

    i = sub.add_parser("info", help="list components, connectors, connections and parameters")
    i.add_argument("path")

    from .campaign import add_parser as add_campaign_parser

    add_campaign_parser(sub)
    return p


def _extra_ssv(specs: Sequence[str], known: Sequence[str]) -> list[ssp.ParameterValue]:
    values: list[ssp.ParameterValue] = []
    for spec in specs:
        prefix = ""
        element, sep, rest = spec.partition("=")
        if sep and element in known:
            prefix, spec = element + ".", rest
        for pv in ssp.load_ssv(spec):
            values.append(replace(pv, name=prefix + pv.name))
    return values


def _record(specs: Sequence[str]) -> dict[str, list[str]] | None:
    if not specs:
        return None
    out: dict[str, list[str]] = {}
    for s in specs:
        for item in s.split(","):
            element, dot, name = item.strip().partition(".")
            if not dot or not name:
                raise OrchestrationError(f"--record {item!r}: expected ELEMENT.NAME")
            out.setdefault(element, []).append(name)
    return out


def _cmd_run(args: argparse.Namespace) -> int:
    from .run import RunFailed, simulate

    structure = ssp.load(args.path)
    extra = _extra_ssv(args.ssv, [c.name for c in structure.components])
    if extra:
        structure = structure.with_parameters(extra)
    starts = [ssp.parse_start_value(s, "--start") for s in args.start]
    output = args.output_file or f"{structure.name}_out.csv"
    try:
        run = simulate(structure, stop_time=args.stop_time, step_size=args.step_size,
                       start_time=args.start_time, algorithm=args.algorithm, output_file=output,
                       variables=_record(args.record), start_values=starts,
                       progress=False if args.no_progress else None,
                       lenient_parameters=args.lenient_parameters)
    except RunFailed as exc:
        print(f"{PROG}: error: {_one_line(exc)} (results up to t = "
              f"{exc.partial.summary.start_time + exc.partial.summary.simulated_time:g} s kept in {output})",
              file=sys.stderr)
        return 1
    if not args.quiet:
        print(run.summary.format())
        print(f"results: {output}")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    structure = ssp.load(args.path, check_sources=not args.no_fmus)
    problems: list[str] = []
    warnings: list[str] = [f"{u}: matches no element; ignored" for u in structure.unbound]
    if not args.no_fmus:
        check = check_against_fmus(structure, lenient_parameters=args.lenient_parameters)
        problems += check.errors
        warnings = list(check.warnings)
    de = structure.default_experiment
    if de.base_step_size is not None:
        base = ssp.seconds_to_ns(de.base_step_size)
        for c in structure.components:
            try:
                structure.decimation(c.name, base)
            except OrchestrationError as exc:
                problems.append(str(exc))
    for w in warnings:
        print(f"warning: {w}")
    if problems:
        for e in problems[1:]:
            print(f"error: {_one_line(e)}")
        more = f" (and {len(problems) - 1} more, listed above)" if len(problems) > 1 else ""
        print(f"{PROG}: error: {_one_line(problems[0])}{more}", file=sys.stderr)
        return 1
    print(f"{structure.ssd_path.name}: valid ({len(structure.components)} components, "
          f"{len(structure.connections)} connections)")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    s = ssp.load(args.path, check_sources=False)
    de = s.default_experiment
    print(f"system {s.name!r} (SSD {s.ssd_path.name}, system {s.system_name!r})")
    print(f"default experiment: start {de.start_time:g} s, stop "
          f"{'-' if de.stop_time is None else f'{de.stop_time:g} s'}, base step "
          f"{'-' if de.base_step_size is None else f'{de.base_step_size:g} s'}")
    print(f"execution order: {' -> '.join(s.order)}")
    for c in s.components:
        hint = "" if c.step_size_hint is None else f", step size hint {c.step_size_hint:g} s"
        print(f"component {c.name} ({c.source}{hint})")
        for k in ("parameter", "input", "output", "inout", "calculatedParameter"):
            names = [f"{x.name}:{x.type or '?'}{f' [{x.unit}]' if x.unit else ''}" for x in c.connectors
                     if x.kind == k]
            if names:
                print(f"  {k}s ({len(names)}): {', '.join(names)}")
        if c.parameters:
            print(f"  bound parameters ({len(c.parameters)}):")
            for name, pv in c.parameters.items():
                print(f"    {name} = {pv.value!r}{f' {pv.unit}' if pv.unit else ''}")
    print(f"connections ({len(s.connections)}):")
    for c in s.connections:
        tf = "" if c.transformation is None else f"  [{c.transformation}]"
        print(f"  {c.label}{tf}")
    return 0


def _cmd_campaign(args: argparse.Namespace) -> int:
    from .campaign import main as campaign_main

    return campaign_main(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``microraptor`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.ERROR,
                        format=f"{PROG}: %(levelname)s: %(message)s")
    commands = {"run": _cmd_run, "validate": _cmd_validate, "info": _cmd_info, "campaign": _cmd_campaign}
    try:
        return commands[args.command](args)
    except (OrchestrationError, OSError) as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug of ours: still one line, the traceback only with --verbose
        logging.getLogger(PROG).info("internal error", exc_info=True)
        print(f"{PROG}: internal error: {type(exc).__name__}: {_one_line(exc)} (run with -v for the "
              "traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
