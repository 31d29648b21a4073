"""Build every FMU of the project into ``build/fmus/`` from the current checkout.

Usage::

    python -m fmus.build [--out build/fmus] [NAME ...]

It builds FMUs and nothing else: ``microraptor build`` (:mod:`orchestration.build`)
builds them and then packs the SSP archives.

Each FMU bundles its own copy of the pure core (``microraptor``), of the FMI
glue (``microraptor_fmi``) and of pythonfmu, stamped with one build id (a hash
of every source file that goes into the FMUs), and the entry module
``microraptor_fmu_loader_1`` that pythonfmu imports: it loads the FMU's own
copies under a package name of each instance's own, so FMUs of any builds run
side by side in one process (see that module).

Each FMU is built in a fresh Python process whose import path holds only the
staged copies, so the build never picks up the checkout's unstamped core.
"""

from __future__ import annotations

import argparse
import hashlib
import html
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FMUS = ROOT / "fmus"
LOADER = FMUS / "microraptor_fmu_loader_1.py"


@dataclass(frozen=True)
class FmuSource:
    """One FMU: its name (= its slave class and model identifier), its script and a one-line summary."""

    name: str
    script: Path
    summary: str


REGISTRY: tuple[FmuSource, ...] = (
    FmuSource("Plant", FMUS / "plant" / "microraptor_plant.py",
              "6-DOF nonlinear plant of the Microraptor thrust-vectored VTOL UAV"),
    FmuSource("Scenario", FMUS / "scenario" / "microraptor_scenario.py",
              "reference paths of the paper's examples, Eq. 22 disturbance, lift-fan schedule"),
    FmuSource("Controller", FMUS / "controller" / "microraptor_controller.py",
              "nonlinear dynamic inversion controller, four cascaded loops (Eq. 1-4)"),
    FmuSource("Allocator", FMUS / "allocator" / "microraptor_allocator.py",
              "two-stage progressive optimal control allocation with SC-AHP weights (Eq. 5-20)"),
)

_PACKAGES = (ROOT / "microraptor", FMUS / "microraptor_fmi")


def _source_files() -> list[Path]:
    files: list[Path] = []
    for pkg in _PACKAGES:
        files += sorted(p for p in pkg.rglob("*")
                        if p.is_file() and "__pycache__" not in p.parts and "_compiled" not in p.parts)
    files += [f.script for f in REGISTRY if f.script.exists()] + [LOADER]
    return files


def build_id() -> str:
    """Hash of every file bundled into the FMUs (12 hex digits)."""
    h = hashlib.sha256()
    for f in _source_files():
        h.update(str(f.relative_to(ROOT)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def _stage_packages(bid: str, stage: Path) -> None:
    for pkg in _PACKAGES:
        dst = stage / pkg.name
        shutil.copytree(pkg, dst, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "_compiled"))
        (dst / "_build.py").write_text(f'BUILD_ID = "{bid}"\n')


def stage_resources(src: FmuSource, bid: str, stage: Path, compiled: Path | None = None,
                    with_pythonfmu: bool = False) -> list[Path]:
    """Lay out the FMU's ``resources/`` in ``stage``; return the files and folders it holds.

    pythonfmu's builder adds its own copy of pythonfmu; ``with_pythonfmu`` copies it here
    too, so that the folder loads in-process exactly as an extracted FMU does.
    """
    from .microraptor_fmu_loader_1 import ENTRY_FILE

    _stage_packages(bid, stage)
    if compiled is not None:
        shutil.copytree(compiled, stage / "microraptor" / "_compiled")
    shutil.copy(src.script, stage / src.script.name)
    (stage / ENTRY_FILE).write_text(f"{src.script.stem}:{src.name}\n")
    shutil.copy(LOADER, stage / LOADER.name)
    if with_pythonfmu:
        import pythonfmu

        dst = stage / "pythonfmu"
        dst.mkdir()
        for f in Path(pythonfmu.__file__).parent.glob("*.py"):
            shutil.copy(f, dst)
    return [stage / p.name for p in _PACKAGES] + [stage / src.script.name, stage / ENTRY_FILE]


def _staged_env(stage: Path) -> dict[str, str]:
    """This environment with only the staged copies of the packages on the import path."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(stage)
    return env


def compile_libraries(bid: str, out: Path) -> Path | None:
    """Compile the core's generated C (plant step, allocation solvers) for the staged core of build ``bid``.

    Every FMU bundles them in ``microraptor/_compiled/`` (whichever FMU's copy of the core a
    process imports first serves all), so the FMUs need no C compiler where they run.  The
    libraries are keyed by the staged sources, so they are compiled against a staged copy.
    Without a compiler here the FMUs are built without them and compile (or interpret)
    where they run.
    """
    with tempfile.TemporaryDirectory(prefix="mr_core_") as tmp:
        _stage_packages(bid, Path(tmp))
        env = _staged_env(Path(tmp))
        proc = subprocess.run([sys.executable, "-m", "microraptor.compile_all", "--out", str(out)],
                              cwd=tmp, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        print(f"build: warning: compiled libraries not bundled (they are compiled or interpreted at run "
              f"time): {(proc.stdout + proc.stderr).strip()[-1000:]}", file=sys.stderr)
        return None
    return out


# The shell lines of the contract, one line each so that users can paste them (the tests run them).
LINUX_EXPORTS = (
    'export LD_PRELOAD="$(python3 -c \'import os, sysconfig as s; print(os.path.join('
    's.get_config_var("LIBDIR"), s.get_config_var("INSTSONAME")))\')"',
    'export PYTHONPATH="$(python3 -c \'import os, sys; print(os.pathsep.join('
    'p for p in sys.path if p.endswith(("site-packages", "dist-packages"))))\')"',
)
ENVIRONMENT_CHECK = (
    'python3 -c "import os, sys, sysconfig; so = os.environ.get(\'LD_PRELOAD\', \'\'); '
    "assert os.path.isfile(so) and so.endswith(sysconfig.get_config_var('INSTSONAME')), "
    "'LD_PRELOAD does not name this Python library'; import numpy, scipy, casadi; "
    "print('FMU environment ok: Python', sys.version.split()[0], 'numpy', numpy.__version__, "
    "'scipy', scipy.__version__, 'casadi', casadi.__version__)\""
)

RUNTIME_CONTRACT = f"""\
This FMU is a pythonfmu FMU: its binary embeds no Python of its own. It runs the
Python code in resources/ on a CPython interpreter of the process that loads it.

What the host needs
- 64-bit CPython 3.11 or newer, built with a shared libpython (python.org,
  distribution and conda Pythons are; pyenv needs
  PYTHON_CONFIGURE_OPTS=--enable-shared), with numpy>=1.26, scipy>=1.11 and
  casadi>=3.6.5 importable. A virtual environment made with that Python is fine.
- Python hosts (fmpy, this project's master, any Python program): nothing else.

Native hosts on Linux (OMSimulator, libcosim's cosim, Simulink, Dymola, a C/C++
or Java program): the tool has no Python of its own, so the libpython must be
preloaded and the packages put on the path. Run these two lines with the
python3 you chose (for a virtual environment: activate it first, or call its
bin/python3), in the shell that then starts the tool:

{LINUX_EXPORTS[0]}
{LINUX_EXPORTS[1]}

  Without the preload the FMU's library does not load ("undefined symbol:
  _Py_NoneStruct"). Without PYTHONPATH the embedded interpreter sees only its
  base installation's site-packages (never a virtual environment's); if a
  package is missing there, fmi2Instantiate fails with a logged message naming
  it. Do not mix Pythons: the preloaded libpython and the site-packages on
  PYTHONPATH must be of the same Python version.

Windows: no preload. The FMU's DLL loads python3.dll, so the folder that holds
python3.dll and python3XY.dll of the chosen installation (the base installation,
not a venv's Scripts folder) must be on the tool's PATH, and PYTHONPATH must
name the site-packages with the packages (a venv's Lib\\site-packages), e.g.
      set PATH=C:\\Python312;%PATH%
      set PYTHONPATH=C:\\path\\to\\venv\\Lib\\site-packages
Set PYTHONHOME only if Python cannot find its standard library.

One-line check, run in the same environment as the tool (after the exports):
{ENVIRONMENT_CHECK}
  (on Windows, the same without the LD_PRELOAD part:
   python -c "import numpy, scipy, casadi; print('FMU environment ok')")

Errors: a missing package fails fmi2Instantiate with a message naming it (to
the FMI logger when logging is on, and to stderr); a failed step is logged with
its Python traceback at fmi2Error level and returned as fmi2Discard; a
non-finite input is refused with a message naming it; a bad parameter fails
initialisation (fmi2Fatal) with a message naming it; errors and warnings reach
the host's logger whether or not it turned debug logging on.

Loading: every instance imports this FMU's own copy of its code (resources/)
under a package name of its own, and maps its own copy of each compiled
library, so any number of instances and loads, of any builds, run in one
process; freeing the instance unloads them (see microraptor_fmu_loader_1.py).

Compiled code: resources/microraptor/_compiled/ holds the plant step and the
allocation solvers as C libraries for the platform the FMU was built on.
Elsewhere the FMU compiles them at first use with cc into ~/.cache/microraptor
(MICRORAPTOR_CACHE_DIR), or runs the same code interpreted (slower, with a
logged warning); the answers are the same.
"""


def documentation_html(src: FmuSource, bid: str) -> str:
    text = src.script.read_text()
    m = re.search(r'^"""(.*?)"""', text, re.S)
    doc = m.group(1).strip() if m else src.summary
    return (
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
        f"<title>{html.escape(src.name)}</title></head><body>\n"
        f"<h1>{html.escape(src.name)}: {html.escape(src.summary)}</h1>\n"
        f"<pre>{html.escape(doc)}</pre>\n"
        "<h2>Using this FMU in other tools</h2>\n"
        f"<pre>{html.escape(RUNTIME_CONTRACT)}</pre>\n"
        f"<p>Build id: <code>{bid}</code>. Variables, units and descriptions: modelDescription.xml.</p>\n"
        "</body></html>\n"
    )


_BUILDER = """
import sys
from pythonfmu.builder import FmuBuilder
dest = FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2], project_files=sys.argv[4:],
                            documentation_folder=sys.argv[3])
print(dest)
"""


def build_one(src: FmuSource, out: Path, bid: str, compiled: Path | None = None) -> Path:
    with tempfile.TemporaryDirectory(prefix="mr_fmu_") as tmp:
        stage = Path(tmp)
        project = stage_resources(src, bid, stage, compiled)
        doc = stage / "documentation"
        doc.mkdir()
        (doc / "index.html").write_text(documentation_html(src, bid))
        env = _staged_env(stage)
        args = [sys.executable, "-c", _BUILDER, str(stage / LOADER.name), str(out / f"{src.name}.fmu"),
                str(doc), *(str(p) for p in project)]
        proc = subprocess.run(args, cwd=stage, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"build: {src.name} failed:\n{proc.stderr.strip()}")
    return out / f"{src.name}.fmu"


def build_all(out: Path | None = None, names: list[str] | None = None, quiet: bool = False) -> list[Path]:
    """Build the named FMUs (all that exist by default) into ``out``; return their paths."""
    out = Path(out or ROOT / "build" / "fmus")
    out.mkdir(parents=True, exist_ok=True)
    bid = build_id()
    wanted = [f for f in REGISTRY if (not names or f.name in names)]
    unknown = set(names or ()) - {f.name for f in REGISTRY}
    if unknown:
        raise SystemExit(f"build: unknown FMU name(s) {sorted(unknown)}; known: {[f.name for f in REGISTRY]}")
    built = []
    with tempfile.TemporaryDirectory(prefix="mr_lib_") as libs:
        compiled = compile_libraries(bid, Path(libs) / "_compiled")
        for src in wanted:
            if not src.script.exists():
                if names:
                    raise SystemExit(f"build: {src.name}: {src.script.relative_to(ROOT)} does not exist")
                continue
            built.append(_built(build_one(src, out, bid, compiled), bid, quiet))
    return built


def _built(path: Path, bid: str, quiet: bool) -> Path:
    if not quiet:
        print(f"built {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path} (build {bid})")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fmus.build", description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", help="FMUs to build (default: all)")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "fmus", help="output folder of the FMUs")
    a = ap.parse_args(argv)
    build_all(a.out, a.names)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
