"""The ``microraptor`` command line: ``run``, ``validate``, ``info`` on an SSD folder, ``.ssd`` or ``.ssp``,
and ``campaign run | replay | report`` (Monte Carlo campaigns on Dask, :mod:`orchestration.campaign`).

``run --replace ELEMENT=PATH.fmu`` runs the system with one element's FMU swapped
(checked against the element's connectors and bindings first).  A source SSD
folder of the checkout's ``ssp/`` (whose ``resources/...`` the build makes) runs
on the build's FMUs (``build/fmus``) and the SSV files of ``ssp/``.

A parameter value whose name matches no variable is not applied, as SSP 1.0
section 5.2.3 says, with a warning naming it and the closest names (the default,
``--lenient-parameters``); ``--strict-parameters`` makes it an error.  ``info`` and ``validate`` show the hierarchy of a
system with nested systems, whose components are named by
:func:`orchestration.ssp.element_path_name`.

Exit status: 0 on success, 1 when the input is bad or the run fails (one line
on stderr, partial results kept), 2 for a wrong command line (argparse).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from orchestration.errors import OrchestrationError, SspError

from . import ssp
from .checks import check_against_fmus
from .model_description import VariableInfo, read_variables
from .slave import SCHEDULES
from .variants import ROOT, SSP

PROG = "microraptor"
BUILD_FMUS = ROOT / "build" / "fmus"
"""Where ``microraptor build`` puts the FMUs that a source SSD folder of ``ssp/`` runs."""
BUILD_COMMAND = "microraptor build"
LENIENT_BY_DEFAULT = True  # SSP 1.0 section 5.2.3: a value matching no variable is not applied
"""Whether a parameter value that matches no variable is ignored (with a warning) unless ``--strict-parameters``."""

log = logging.getLogger(PROG)


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _shown(path: str | Path) -> str:
    """A path as the user would type it: relative to the working folder when it is below it."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(p)


def _source_tree(path: str | Path) -> bool:
    """Whether ``path`` is a source SSD folder (or its ``.ssd``) of the checkout's ``ssp/``."""
    p = Path(path)
    folder = p if p.is_dir() else p.parent if p.suffix.lower() == ".ssd" else None
    return folder is not None and folder.resolve().parent == SSP.resolve()


def _load(path: str, *, check_sources: bool = True) -> ssp.SystemStructure:
    """Load a system; a source SSD folder of ``ssp/`` takes its FMUs from the build, its SSVs from ``ssp/``."""
    if not _source_tree(path):
        return ssp.load(path, check_sources=check_sources)
    structure = ssp.load(path, check_sources=False, search_dirs=(SSP, BUILD_FMUS))
    if check_sources:
        for c in structure.components:
            if not c.path.exists():
                raise SspError(f"{c.location}: Component {c.name!r}: source {c.source!r} is made by the build, "
                               f"and {_shown(BUILD_FMUS / c.path.name)} does not exist: build the FMUs first "
                               f"({BUILD_COMMAND})")
    return structure


def _replaced(structure: ssp.SystemStructure, specs: Sequence[str]) -> tuple[ssp.SystemStructure, dict[str, str]]:
    """Apply ``--replace ELEMENT=PATH`` options; returns the new structure and element -> option text."""
    names = [c.name for c in structure.components]
    done: dict[str, str] = {}
    for spec in specs:
        element, sep, path = spec.partition("=")
        element, path = element.strip(), path.strip()
        if not sep or not element or not path:
            raise SspError(f"--replace {spec!r}: expected ELEMENT=PATH.fmu")
        if element not in names:
            raise SspError(f"--replace {spec}: {structure.ssd_path.name} has no element {element!r}"
                           f"{ssp.did_you_mean(element, names)}")
        if element in done:
            raise SspError(f"--replace {spec}: element {element!r} is already replaced (--replace {done[element]})")
        if not Path(path).exists():
            raise SspError(f"--replace {spec}: {path}: no such file")
        structure = structure.with_source(element, path)
        done[element] = spec
    return structure, done


def _check_replacements(structure: ssp.SystemStructure, done: dict[str, str], lenient: bool) -> None:
    """Each replacing FMU against its element's connectors and bindings; the first mismatch as one line."""
    for element, spec in done.items():
        check = check_against_fmus(structure, lenient_parameters=lenient, only=[element])
        for e in check.errors:
            log.info("--replace %s: %s", spec, e)
        if check.errors:
            more = f" (and {len(check.errors) - 1} more; -v lists them)" if len(check.errors) > 1 else ""
            raise SspError(f"--replace {spec}: {check.errors[0]}{more}")


def _strictness_options(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    default = "(the default)" if LENIENT_BY_DEFAULT else ""
    g.add_argument("--lenient-parameters", dest="lenient_parameters", action="store_true",
                   default=LENIENT_BY_DEFAULT,
                   help=f"ignore, with a warning, parameter values whose names match no variable, as the SSP "
                        f"standard says {default}".rstrip())
    g.add_argument("--strict-parameters", dest="lenient_parameters", action="store_false",
                   help=f"a parameter value whose name matches no variable is an error "
                        f"{'' if LENIENT_BY_DEFAULT else '(the default)'}".rstrip())


def _parser() -> argparse.ArgumentParser:
    from .run import MAX_OUTPUT_BYTES, MAX_STEPS

    p = argparse.ArgumentParser(prog=PROG, description="Run, validate and inspect SSP co-simulations.")
    p.add_argument("-v", "--verbose", action="store_true", help="log FMU messages and warnings")
    p.add_argument("--max-unpacked", metavar="SIZE",
                   help="largest total an archive (.ssp, .fmu) may unpack to, e.g. 8GiB (default 2GiB)")
    p.add_argument("--max-members", metavar="N", help="most members an archive may hold (default 20000)")
    p.add_argument("--max-ratio", metavar="R",
                   help="largest compression ratio of an archive member over 1 MiB (default 200)")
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
    r.add_argument("--replace", action="append", default=[], metavar="ELEMENT=PATH.fmu",
                   help="run ELEMENT on another FMU, checked first against the element's connectors and "
                        "parameter bindings (repeatable)")
    _strictness_options(r)
    r.add_argument("--force", action="store_true",
                   help=f"run even a run of more than {MAX_STEPS:.0e} steps or about "
                        f"{MAX_OUTPUT_BYTES / 1e9:g} GB of results")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--quiet", action="store_true", help="no run summary")

    v = sub.add_parser("validate", help="check an SSD (schema, structure) and its FMUs")
    v.add_argument("path")
    v.add_argument("--no-fmus", action="store_true", help="check the SSD only, not the FMUs")
    v.add_argument("--replace", action="append", default=[], metavar="ELEMENT=PATH.fmu",
                   help="check ELEMENT with another FMU (repeatable)")
    _strictness_options(v)

    i = sub.add_parser("info", help="list components, connectors, connections and every parameter")
    i.add_argument("path")
    i.add_argument("--component", metavar="NAME", help="this component only")

    from .build import add_arguments as add_build_arguments
    from .campaign import add_parser as add_campaign_parser

    add_campaign_parser(sub)
    b = sub.add_parser("build", help="build every FMU of this checkout, then pack the SSP archives")
    add_build_arguments(b)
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


def _record(specs: Sequence[str], components: Sequence[str] = ()) -> dict[str, list[str]] | None:
    """``--record`` names: a component's flat name (nested: ``System.Element``), a dot, a variable."""
    if not specs:
        return None
    out: dict[str, list[str]] = {}
    for s in specs:
        for item in s.split(","):
            item = item.strip()
            split = ssp.split_column(item, components)
            element, dot, name = (split[0], ".", split[1]) if split else item.partition(".")
            if not dot or not name:
                raise OrchestrationError(f"--record {item!r}: expected ELEMENT.NAME")
            out.setdefault(element, []).append(name)
    return out


def _print_warnings(structure: ssp.SystemStructure, lenient: bool) -> None:
    """What the run leaves out, on stderr: the loader's warnings and, when lenient, the values it ignores."""
    lines = list(structure.warnings)
    if lenient:
        lines += check_against_fmus(structure, lenient_parameters=True).warnings
    for w in lines:
        print(f"{PROG}: warning: {_one_line(w)}", file=sys.stderr)


def _cmd_run(args: argparse.Namespace) -> int:
    from .interrupts import held

    with held():  # SIGINT/SIGTERM noted from the start: the run stops at its next communication point
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from .run import RunFailed, RunInterrupted, simulate

    structure = _load(args.path)
    structure, done = _replaced(structure, args.replace)
    _check_replacements(structure, done, args.lenient_parameters)
    extra = _extra_ssv(args.ssv, [c.name for c in structure.components])
    if extra:
        structure = structure.with_parameters(extra)
    starts = [ssp.parse_start_value(s, "--start") for s in args.start]
    output = args.output_file or f"{structure.name}_out.csv"
    variables = _record(args.record, [c.name for c in structure.components])
    _print_warnings(structure, args.lenient_parameters)
    try:
        run = simulate(structure, stop_time=args.stop_time, step_size=args.step_size,
                       start_time=args.start_time, algorithm=args.algorithm, output_file=output,
                       variables=variables, start_values=starts,
                       progress=False if args.no_progress else None,
                       lenient_parameters=args.lenient_parameters, force=args.force,
                       inputs=[args.path, *(spec.rpartition("=")[2] for spec in args.ssv + args.replace)])
    except RunInterrupted as exc:
        print(f"{PROG}: interrupted at t = {exc.interrupt.time:g} s; {exc.partial.kept()}", file=sys.stderr)
        return exc.interrupt.exit_status
    except RunFailed as exc:
        print(f"{PROG}: error: {_one_line(exc)} ({exc.partial.kept()})", file=sys.stderr)
        return 1
    if not args.quiet:
        print(run.summary.format())
        print(f"results: {output}")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from .checks import ignored, unbound_elements

    structure = _load(args.path, check_sources=not args.no_fmus)
    structure, _ = _replaced(structure, args.replace)
    problems: list[str] = []
    warnings: list[str] = [ignored(u) for u in unbound_elements(structure)]
    if not args.no_fmus:
        check = check_against_fmus(structure, lenient_parameters=args.lenient_parameters)
        problems += check.errors
        warnings = list(check.warnings)
    warnings = list(structure.warnings) + warnings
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
    systems = ""
    if structure.hierarchical:
        for line in _hierarchy_lines(structure):
            print(line)
        systems = f" in {len(structure.systems)} systems"
    print(f"{structure.ssd_path.name}: valid ({len(structure.components)} components{systems}, "
          f"{len(structure.connections)} connections)")
    return 0


def _connector_text(c: ssp.Connector) -> str:
    return f"{c.kind} {c.name}:{c.type or '?'}{f' [{c.unit}]' if c.unit else ''}"


def _hierarchy_lines(s: ssp.SystemStructure) -> list[str]:
    """The systems and components of ``s`` as an indented tree, each by its flat name, with its connectors."""
    systems = {n.path: n for n in s.systems}
    components = {c.element_path: c for c in s.components}
    lines = ["hierarchy:"]

    def walk(node: ssp.SystemNode, indent: str) -> None:
        label = node.flat_name or repr(node.name)
        conns = f": {', '.join(_connector_text(c) for c in node.connectors)}" if node.connectors else ""
        lines.append(f"{indent}system {label}{conns}")
        for kind, local in node.elements:
            path = (*node.path, local)
            if kind == "System":
                walk(systems[path], indent + "  ")
            else:
                lines.append(f"{indent}  component {components[path].name} ({components[path].source})")

    walk(systems[()], "  ")
    return lines


def _origin(origin: str, ssd_dir: Path) -> str:
    """A binding's ``file:line`` with the file shown relative to the SSD's folder (an archive's) or the cwd."""
    path, sep, line = origin.rpartition(":")
    if not sep or not line.isdigit():
        path, line = origin, ""
    p = Path(path)
    try:
        shown = str(p.relative_to(ssd_dir))
    except ValueError:
        shown = _shown(p)
    return f"{shown}:{line}" if line else shown


def _unit_text(unit: str | None) -> str:
    return f" {unit}" if unit and unit != "1" else ""


def _parameter_lines(c: ssp.Component, variables: dict[str, VariableInfo], ssd_dir: Path) -> list[str]:
    """One line per FMU parameter: name = value unit (binding; FMU start): description."""
    lines = []
    for v in variables.values():
        if v.causality not in ("parameter", "calculatedParameter"):
            continue
        desc = v.description or ""
        if v.unit and desc.endswith(f" [{v.unit}]"):  # the FMUs repeat the unit in the description
            desc = desc[: -len(v.unit) - 3]
        calc = " (calculated)" if v.causality == "calculatedParameter" else ""
        pv = c.parameters.get(v.name)
        if pv is None:
            text = f"{v.name} = {v.start if v.start is not None else '-'}{_unit_text(v.unit)}{calc}"
        else:
            text = (f"{v.name} = {pv.value!r}{_unit_text(pv.unit or v.unit)} (bound by "
                    f"{_origin(pv.origin, ssd_dir)}; FMU start {v.start})")
        lines.append(f"    {text}{f': {desc}' if desc else ''}")
    return lines


def _print_component(c: ssp.Component, ssd_dir: Path) -> None:
    hint = "" if c.step_size_hint is None else f", step size hint {c.step_size_hint:g} s"
    try:
        elsewhere = not c.path.resolve().is_relative_to(ssd_dir.resolve())
    except OSError:
        elsewhere = False
    where = f" -> {_shown(c.path)}" if elsewhere else ""
    print(f"component {c.name} ({c.source}{where}{hint})")
    for k in ("parameter", "input", "output", "inout", "calculatedParameter"):
        names = [f"{x.name}:{x.type or '?'}{f' [{x.unit}]' if x.unit else ''}" for x in c.connectors
                 if x.kind == k]
        if names:
            label = f"{k} connectors" if k in ("parameter", "calculatedParameter") else f"{k}s"
            print(f"  {label} ({len(names)}): {', '.join(names)}")
    if not c.path.exists():
        print(f"  FMU {_shown(c.path)} not found: only the bound parameters are listed")
        if c.parameters:
            print(f"  bound parameters ({len(c.parameters)}):")
            for name, pv in c.parameters.items():
                print(f"    {name} = {pv.value!r}{_unit_text(pv.unit)}")
        return
    variables = read_variables(c.path, f"{c.location}: Component {c.name!r}")
    lines = _parameter_lines(c, variables, ssd_dir)
    print(f"  parameters ({len(lines)}, {sum(n in variables for n in c.parameters)} bound):")
    for line in lines:
        print(line)
    stray = [n for n in c.parameters if n not in variables]
    if stray:
        print(f"  bound values that match no variable of the FMU ({len(stray)}):")
        for n in stray:
            pv = c.parameters[n]
            print(f"    {n} = {pv.value!r} ({_origin(pv.origin, ssd_dir)}"
                  f"{ssp.did_you_mean(n, [k for k, v in variables.items() if v.causality == 'parameter'])})")


def _cmd_info(args: argparse.Namespace) -> int:
    s = _load(args.path, check_sources=False)
    ssd_dir = s.ssd_path.parent
    if args.component is not None:
        names = [c.name for c in s.components]
        if args.component not in names:
            raise SspError(f"{s.ssd_path}: no component {args.component!r}{ssp.did_you_mean(args.component, names)}")
        _print_component(s.component(args.component), ssd_dir)
        return 0
    de = s.default_experiment
    print(f"system {s.name!r} (SSD {s.ssd_path.name}, system {s.system_name!r})")
    print(f"default experiment: start {de.start_time:g} s, stop "
          f"{'-' if de.stop_time is None else f'{de.stop_time:g} s'}, base step "
          f"{'-' if de.base_step_size is None else f'{de.base_step_size:g} s'}")
    print(f"execution order: {' -> '.join(s.order)}")
    if s.hierarchical:
        for line in _hierarchy_lines(s):
            print(line)
    for c in s.components:
        _print_component(c, ssd_dir)
    print(f"connections ({len(s.connections)}):")
    for conn in s.connections:
        via = f" (via {', '.join(conn.via)})" if conn.via else ""
        tf = "" if conn.transformation is None else f"  [{conn.transformation}]"
        print(f"  {conn.label}{via}{tf}")
    for w in s.warnings:
        print(f"warning: {w}")
    return 0


def _cmd_campaign(args: argparse.Namespace) -> int:
    from .campaign import main as campaign_main

    return campaign_main(args)


def _cmd_build(args: argparse.Namespace) -> int:
    from .build import build

    build(args.fmu_out, args.ssp_out)
    return 0


def _set_archive_limits(args: argparse.Namespace) -> None:
    """The ``--max-*`` options, as the environment that this process and those it starts read."""
    from .input_files import LIMIT_VARIABLES, archive_limits

    for name, variable in LIMIT_VARIABLES.items():
        option = {"total_bytes": args.max_unpacked, "members": args.max_members, "ratio": args.max_ratio}[name]
        if option is not None:
            os.environ[variable] = option
    archive_limits()  # a bad value is refused now, naming the option's variable


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``microraptor`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.ERROR,
                        format=f"{PROG}: %(levelname)s: %(message)s")
    commands = {"run": _cmd_run, "validate": _cmd_validate, "info": _cmd_info, "campaign": _cmd_campaign,
                "build": _cmd_build}
    try:
        _set_archive_limits(args)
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
