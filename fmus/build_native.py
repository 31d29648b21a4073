"""Native twins of the FMUs: the same model description, a shared library of C and nothing else.

A twin is built from its Python FMU, which must exist: it keeps that FMU's model name, model
identifier, variables, value references, causalities, units and start values (read from its
``modelDescription.xml``), so it is swapped in by changing an element's ``source`` and nothing
else.  Its binary joins four parts, compiled into one translation unit:

* ``<Name>_table.h``, written here from the model description: every variable with its type,
  causality, start value and admitted range (parameters: min/max; inputs: their unit's
  plausible magnitude, as the Python FMUs check), and the value-reference lists the model uses;
* the C that CasADi generates from the core's own expressions (the laws, written once);
* the model file ``native/<name>_model.c`` (what the expressions need from outside them);
* the FMI 2.0 co-simulation layer ``native/fmi2_cs.c`` shared by every twin.

It needs no Python and no CasADi where it runs: its dynamic dependencies are the C library and
libm.  Without a C compiler the build skips the twins with one warning line.

    python -m fmus.build_native [--fmus build/fmus] [--out build/fmus/native] [NAME ...]
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

FMUS = Path(__file__).resolve().parent
NATIVE = FMUS / "native"
ROOT = FMUS.parent
CFLAGS = ("-O2", "-fPIC", "-shared", "-std=c99", "-ffp-contract=off", "-fvisibility=hidden")
GENERATION_TOOL = "microraptor native build (CasADi-generated C, shared FMI 2.0 layer)"
_TYPES = {"Real": "VT_REAL", "Integer": "VT_INTEGER", "Boolean": "VT_BOOLEAN"}
_CAUSALITIES = {"parameter": "VC_PARAMETER", "input": "VC_INPUT", "output": "VC_OUTPUT", "local": "VC_LOCAL",
                "calculatedParameter": "VC_LOCAL"}


@dataclass(frozen=True)
class NativeModel:
    """One twin: its FMU name, its model file, and what the build writes into its table.

    ``functions()`` gives the CasADi functions whose C the model file calls; ``table()`` the
    model-specific lines of ``<Name>_table.h`` (value-reference lists and constants);
    ``publish_on_enter`` is its Python FMU's: the outputs at t0 follow from the parameters alone,
    so the trial initialisation on entering Initialization Mode publishes them.
    """

    name: str
    model_file: str
    functions: Callable[[], list[Any]]
    table: Callable[[dict[str, int]], str]
    nstate: int | Callable[[], int] = 0  # doubles of model state (or what gives them, imported when built)
    publish_on_enter: bool = True
    laws: Callable[[str], str] | None = None  # what the generated C needs besides CasADi's own text


def _scenario_functions() -> list[Any]:
    from microraptor.scenario import scenario_functions

    return list(scenario_functions())


def _checks_table(checks: list[tuple[Any, str, str | None]], vr: dict[str, int], prefix: str = "",
                  constants: frozenset[str] = frozenset()) -> list[str]:
    """The refusals' messages (printf formats) and the variable each one shows.

    ``constants`` are the names the checks read that are not variables of the FMU (held at their
    defaults, so never refused; their messages show no value).
    """
    messages = [_c_string(m.replace("%", "%%").replace("{value}", "%g")) for _, m, _ in checks]
    about = [str(vr[a]) if a and a not in constants else "-1" for _, _, a in checks]
    n = f"N_{prefix}CHECKS"
    return [
        f"#define {n} {len(checks)}",
        f"static const char *const {prefix}CHECK_MESSAGES[{n}] = {{{', '.join(messages)}}};",
        f"static const int {prefix}CHECK_ABOUT[{n}] = {{{', '.join(about)}}};",
    ]


def _scenario_table(vr: dict[str, int]) -> str:
    from microraptor.scenario import OUTPUT_NAMES, data_checks, default_scenario_data, scenario_param_table

    return "\n".join([
        _vr_list("DATA_VRS", [p.name for p in scenario_param_table()], vr),
        _vr_list("OUTPUT_VRS", list(OUTPUT_NAMES), vr),
        f"#define N_OUTPUTS {len(OUTPUT_NAMES)}",
        *_checks_table(data_checks(default_scenario_data()), vr),
    ])


def _plant_functions() -> list[Any]:
    from microraptor.ports.plant import plant_functions

    return plant_functions()


def _plant_table(vr: dict[str, int]) -> str:
    from microraptor.params import default_params, vehicle_checks
    from microraptor.plant import CMD_NAMES, DIST_NAMES, NA, ND, NU, NX, OUTPUT_NAMES
    from microraptor.trim import EXCESS_LIMIT, RESIDUAL_LIMIT

    return "\n".join([
        f"#define NX {NX}", f"#define NA {NA}", f"#define NU {NU}", f"#define ND {ND}",
        _vr_list("PARAM_VRS", list(default_params().to_flat()), vr),  # the order of the laws' p
        _vr_list("CMD_VRS", list(CMD_NAMES[:NU - 1]), vr),
        _vr_list("DIST_VRS", list(DIST_NAMES), vr),
        _vr_list("OUTPUT_VRS", list(OUTPUT_NAMES), vr),
        f"#define N_OUTPUTS {len(OUTPUT_NAMES)}",
        f"#define TRIM_RESIDUAL_LIMIT {_c_double(RESIDUAL_LIMIT)}",
        f"#define TRIM_EXCESS_LIMIT {_c_double(EXCESS_LIMIT)}",
        *_checks_table(vehicle_checks(default_params()), vr),
    ])


def _controller_functions() -> list[Any]:
    from microraptor.ports.controller import controller_functions

    return controller_functions()


def _controller_table(vr: dict[str, int]) -> str:
    from microraptor.ndi import CYCLE_INPUTS, CYCLE_OUTPUTS, MEMORY_NAMES
    from microraptor.ndi_config import controller_checks, default_config
    from microraptor.params import default_params, vehicle_checks
    from microraptor.ports.controller import CONTROLLER_DT_REL, CONTROLLER_TUNING_EXCLUDED

    tuning = default_config().to_flat()  # the order of the cycle's tuning
    tuning_vrs = ", ".join("-1" if n in CONTROLLER_TUNING_EXCLUDED else str(vr[n]) for n in tuning)
    return "\n".join([
        f"#define N_MEMORY {len(MEMORY_NAMES)}",
        _vr_list("INPUT_VRS", list(CYCLE_INPUTS), vr),
        f"static const int TUNING_VRS[{len(tuning)}] = {{{tuning_vrs}}};",
        f"static const double TUNING_DEFAULTS[{len(tuning)}] = {{{', '.join(map(_c_double, tuning.values()))}}};",
        _vr_list("PARAM_VRS", list(default_params().to_flat()), vr),
        _vr_list("OUTPUT_VRS", list(CYCLE_OUTPUTS), vr),
        f"#define N_OUTPUTS {len(CYCLE_OUTPUTS)}",
        f"#define DEFAULT_DT {_c_double(default_config().timing.dt)}",
        f"#define CONTROLLER_DT_REL {_c_double(CONTROLLER_DT_REL)}",
        *_checks_table(controller_checks(default_config()), vr, "TUNING_", CONTROLLER_TUNING_EXCLUDED),
        *_checks_table(vehicle_checks(default_params()), vr),
    ])


def _memory_size() -> int:
    from microraptor.allocation.cycle import MEMORY

    return MEMORY.length


def _allocator_functions() -> list[Any]:
    from microraptor.ports.allocator import allocator_functions

    return allocator_functions()


def _allocator_laws(src: str) -> str:
    """The generated solvers of the cycle made to report their exits, as the cycle reads them."""
    from microraptor.allocation.backends.casadi_codegen import patched_solvers
    from microraptor.allocation.config import default_config
    from microraptor.allocation.cycle import half_solvers
    from microraptor.allocation.stage2 import CONVEXIFIED

    rescue = default_config().stage2.rescue_backend == CONVEXIFIED
    nlps = half_solvers("allocation_stage1", rescue) + half_solvers("allocation_stage2", rescue)
    return patched_solvers(src, nlps)


# the Allocator's outputs in the order its model file writes them
_ALLOCATOR_OUTPUT_ORDER = (
    "alpha_c", "beta_c", "mu_c", "Tx_c", "Ty_c", "Tz_c", "T_L_cmd", "T_R_cmd", "T_F_cmd", "delta_L_cmd",
    "delta_R_cmd", "delta_F_cmd", "delta_a_cmd", "delta_e_cmd", "stage1_success", "stage1_fallback",
    "stage1_iterations", "stage1_solve_time", "stage2_success", "stage2_fallback", "stage2_iterations",
    "stage2_solve_time", "fan_model_on", "saturation_mask", "Tx_ach", "Ty_ach", "Tz_ach", "l_ach", "m_ach", "n_ach",
    "stage2_force_miss", "stage2_moment_miss")


def _allocator_table(vr: dict[str, int]) -> str:
    from microraptor.allocation.config import allocation_checks, default_config, flat_table
    from microraptor.allocation.cycle import MEMORY, STAGE1_OUTPUTS, STAGE2_OUTPUTS
    from microraptor.params import default_params, vehicle_checks
    from microraptor.ports.allocator import ALLOCATOR_INIT_STEP, ALLOCATOR_OUTPUTS, CYCLE_INPUTS

    outputs = [s.name for s in ALLOCATOR_OUTPUTS]
    if tuple(outputs) != _ALLOCATOR_OUTPUT_ORDER:
        raise NativeBuildUnavailable(f"Allocator: outputs {outputs} are not the ones allocator_model.c writes")
    offsets = [f"#define O1_{n.upper()} {STAGE1_OUTPUTS.offset(n)}" for n, _ in STAGE1_OUTPUTS.names]
    offsets += [f"#define O2_{n.upper()} {STAGE2_OUTPUTS.offset(n)}" for n, _ in STAGE2_OUTPUTS.names]
    return "\n".join([
        f"#define N_MEMORY {MEMORY.length}",
        f"#define N_STAGE1_OUTPUTS {STAGE1_OUTPUTS.length}",
        f"#define N_STAGE2_OUTPUTS {STAGE2_OUTPUTS.length}",
        *offsets,
        _vr_list("STAGE1_INPUT_VRS", list(CYCLE_INPUTS), vr),
        _vr_list("MOMENT_VRS", ["l_c", "m_c", "n_c"], vr),
        _vr_list("TUNING_VRS", [p.name for p in flat_table(default_config())] + ["alpha_balance"], vr),
        _vr_list("PARAM_VRS", list(default_params().to_flat()), vr),
        _vr_list("OUTPUT_VRS", outputs, vr),
        f"#define N_OUTPUTS {len(outputs)}",
        f"#define ALLOCATOR_INIT_STEP {_c_double(ALLOCATOR_INIT_STEP)}",
        *_checks_table(allocation_checks(default_config()), vr, "TUNING_"),
        *_checks_table(vehicle_checks(default_params()), vr),
    ])


MODELS: tuple[NativeModel, ...] = (
    NativeModel("Scenario", "scenario_model.c", _scenario_functions, _scenario_table),
    NativeModel("Plant", "plant_model.c", _plant_functions, _plant_table, nstate=23),
    NativeModel("Controller", "controller_model.c", _controller_functions, _controller_table, nstate=23,
                publish_on_enter=False),
    NativeModel("Allocator", "allocator_model.c", _allocator_functions, _allocator_table, nstate=_memory_size,
                publish_on_enter=False, laws=_allocator_laws),
)


class NativeBuildUnavailable(RuntimeError):
    """The twins cannot be built here (no C compiler, or no FMI headers): the reason is the message."""


def compiler() -> list[str]:
    cc = shlex.split(os.environ.get("CC", "cc"))
    if shutil.which(cc[0]) is None:
        raise NativeBuildUnavailable(f"no C compiler '{cc[0]}' on PATH")
    return cc


def fmi_headers() -> Path:
    """The FMI 2.0 C headers that fmpy ships."""
    import fmpy

    d = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (d / "fmi2Functions.h").is_file():
        raise NativeBuildUnavailable(f"fmpy ships no FMI 2.0 headers in {d}")
    return d


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_double(x: float) -> str:
    if math.isinf(x):
        return "HUGE_VAL" if x > 0 else "-HUGE_VAL"
    return repr(float(x))


def _vr_list(name: str, names: list[str], vr: dict[str, int]) -> str:
    return f"static const int {name}[{len(names)}] = {{{', '.join(str(vr[n]) for n in names)}}};"


def native_description(python_md: bytes) -> tuple[ET.ElementTree, str]:
    """The twin's model description from its Python FMU's: the same variables, its own GUID and capabilities."""
    root = ET.fromstring(python_md)
    guid = str(uuid.uuid5(uuid.NAMESPACE_URL, "microraptor-native:" + root.get("guid", "")))
    root.set("guid", "{" + guid + "}")
    root.set("generationTool", GENERATION_TOOL)
    cs = root.find("CoSimulation")
    assert cs is not None, "a co-simulation FMU"
    cs.set("needsExecutionTool", "false")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    cs.set("canBeInstantiatedOnlyOncePerProcess", "false")
    # FMI 2.0 section 4.3.1: the one file to compile (it includes the others of sources/), so a
    # tool can build the twin for another platform from the FMU alone
    for old in cs.findall("SourceFiles"):
        cs.remove(old)
    ET.SubElement(ET.SubElement(cs, "SourceFiles"), "File", name=f"{cs.get('modelIdentifier')}.c")
    return ET.ElementTree(root), root.get("guid", "")


def variable_table(md: ET.Element, model: NativeModel) -> str:
    """``<Name>_table.h``: the identifier, GUID and variables of the model description, by value reference."""
    from microraptor.signals import PLAUSIBLE_MAGNITUDE

    rows: dict[int, str] = {}
    vr: dict[str, int] = {}
    for sv in md.iter("ScalarVariable"):
        ref, name = int(sv.get("valueReference", "-1")), sv.get("name", "")
        kind = next(c for c in sv if c.tag in _TYPES)
        causality = sv.get("causality", "local")
        start = kind.get("start")
        if kind.tag == "Boolean":
            start_value = 1.0 if start == "true" else 0.0
        else:
            start_value = float(start) if start is not None else 0.0
        lo, hi = -math.inf, math.inf
        if causality == "parameter":
            lo = float(kind.get("min", "-inf"))
            hi = float(kind.get("max", "inf"))
        elif causality == "input" and kind.tag == "Real":
            limit = PLAUSIBLE_MAGNITUDE.get(kind.get("unit", ""))
            if limit is not None:
                lo, hi = -limit, limit
        rows[ref] = (f"    {{{_c_string(name)}, {_TYPES[kind.tag]}, {_CAUSALITIES[causality]}, "
                     f"{_c_double(start_value)}, {_c_double(lo)}, {_c_double(hi)}}},")
        vr[name] = ref
    if sorted(rows) != list(range(len(rows))):
        raise NativeBuildUnavailable(f"{model.name}: value references are not 0..{len(rows) - 1}")
    ident = md.find("CoSimulation").get("modelIdentifier")  # type: ignore[union-attr]
    named = [f"#define VR_{n} {r}" for n, r in vr.items() if n.isidentifier()]
    return "\n".join([
        f"/* {model.name}: written by fmus/build_native.py from the model description; do not edit. */",
        "#include <math.h>",
        '#include "model.h"',
        f"#define MODEL_IDENTIFIER {_c_string(str(ident))}",
        f"#define MODEL_GUID {_c_string(md.get('guid', ''))}",
        f"#define MODEL_NVARS {len(rows)}",
        f"#define MODEL_NSTATE {model.nstate() if callable(model.nstate) else model.nstate}",
        f"#define MODEL_PUBLISH_ON_ENTER {int(model.publish_on_enter)}",
        "static const VarInfo MODEL_VARS[MODEL_NVARS] = {\n" + "\n".join(rows[r] for r in sorted(rows)) + "\n};",
        *named,
        model.table(vr),
        "",
    ])


def generated_laws(functions: list[Any]) -> str:
    """CasADi's C of ``functions`` (one file, no header), with their work sizes as macros."""
    import casadi as ca

    sizes = []
    for f in functions:
        up = f.name().upper()
        sizes += [f"#define {up}_SZ_ARG {f.sz_arg()}", f"#define {up}_SZ_RES {f.sz_res()}",
                  f"#define {up}_SZ_IW {f.sz_iw()}", f"#define {up}_SZ_W {f.sz_w()}"]
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("laws.c", {"with_header": False, "casadi_int": "long long int"})
        for f in functions:
            cg.add(f)
        cg.generate(tmp + os.sep)
        return Path(tmp, "laws.c").read_text() + "\n" + "\n".join(sizes) + "\n"


def build_twin(model: NativeModel, python_fmu: Path, out: Path) -> Path:
    """Build ``out/<Name>.fmu``, the twin of ``python_fmu``; return its path."""
    import fmpy

    if not python_fmu.is_file():
        raise NativeBuildUnavailable(f"{model.name}: no Python FMU {python_fmu} to take the model description from "
                                     "(python -m orchestration.build builds both)")
    with zipfile.ZipFile(python_fmu) as z:
        md_tree, _ = native_description(z.read("modelDescription.xml"))
    md = md_tree.getroot()
    ident = md.find("CoSimulation").get("modelIdentifier")  # type: ignore[union-attr]
    with tempfile.TemporaryDirectory(prefix="mr_native_") as tmp:
        src = Path(tmp, "sources")
        src.mkdir()
        for f in ("fmi2_cs.c", "model.h", "model_support.h", "splitmix64.h", model.model_file):
            shutil.copy(NATIVE / f, src / f)
        (src / f"{model.name}_table.h").write_text(variable_table(md, model))
        laws = generated_laws(model.functions())
        (src / f"{model.name}_laws.c").write_text(model.laws(laws) if model.laws else laws)
        unit = src / f"{ident}.c"
        unit.write_text("\n".join([
            f"/* {model.name}, native: the table, the generated laws, the model file and the FMI layer.",
            " * Compiled alone, with the FMI 2.0 headers on the include path: cc -shared -fPIC ... -lm */",
            "#define CASADI_SYMBOL_EXPORT /* the laws stay inside the library: only the FMI calls are exported */",
            f'#include "{model.name}_table.h"',
            f'#include "{model.name}_laws.c"',
            f'#include "{model.model_file}"',
            '#include "fmi2_cs.c"',
            ""]))
        lib = Path(tmp, f"{ident}{_suffix()}")
        cmd = [*compiler(), *CFLAGS, "-I", str(src), "-I", str(fmi_headers()), str(unit), "-o", str(lib), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise NativeBuildUnavailable(f"{model.name}: compiling the twin failed:\n{proc.stderr[-3000:]}")
        out.mkdir(parents=True, exist_ok=True)
        target = out / f"{model.name}.fmu"
        partial = target.with_suffix(".fmu.part")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", ET.tostring(md, encoding="unicode", xml_declaration=True))
            z.write(lib, f"binaries/{fmpy.platform}/{lib.name}")
            for f in sorted(src.iterdir()):
                z.write(f, f"sources/{f.name}")
            z.writestr("documentation/index.html", _documentation(model.name))
        os.replace(partial, target)  # never a half-written FMU
    return target


def _suffix() -> str:
    return {"win32": ".dll", "darwin": ".dylib"}.get(sys.platform, ".so")


def _documentation(name: str) -> str:
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{name} (native)</title></head><body>"
            f"<h1>{name}, native twin</h1><p>The same model description as the Python FMU {name}: "
            "its variables, value references, units and defaults. Its binary is C that CasADi generates "
            "from the Python core's expressions, with a shared FMI 2.0 co-simulation layer; it needs no "
            "Python at run time (dependencies: the C library and libm). Sources in <code>sources/</code>. "
            "It can save, restore and serialise its state (fmi2GetFMUstate, fmi2SerializeFMUstate).</p>"
            "</body></html>")


def build_twins(fmus: Path, out: Path, names: list[str] | None = None, quiet: bool = False) -> list[Path]:
    """Build the twins of the Python FMUs in ``fmus`` into ``out``; none, with one warning line, without a compiler."""
    try:
        compiler()
        fmi_headers()
    except NativeBuildUnavailable as exc:
        print(f"warning: native twins skipped: {exc}", file=sys.stderr)
        return []
    built = []
    for m in MODELS:
        if names and m.name not in names:
            continue
        path = build_twin(m, fmus / f"{m.name}.fmu", out)
        if not quiet:
            print(f"built {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path} (native)")
        built.append(path)
    return built


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fmus.build_native", description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", help="twins to build (default: all)")
    ap.add_argument("--fmus", type=Path, default=ROOT / "build" / "fmus", help="folder of the Python FMUs")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "fmus" / "native", help="output folder")
    a = ap.parse_args(argv)
    try:
        build_twins(a.fmus, a.out, a.names)
    except NativeBuildUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
