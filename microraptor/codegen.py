"""CasADi functions as generated, compiled C: found, or compiled once, and loaded as libraries.

The plant's communication step and the allocation's SQP solvers run about five times
faster as C than in CasADi's virtual machine, with the same operations in the same order
(``-ffp-contract=off``: no fused multiply-adds, so no rounding the interpreter does not do).
A library is looked up, in order, in

1. the directories of ``MICRORAPTOR_SOLVER_PATH`` (``os.pathsep``-separated, read-only),
2. ``_compiled/`` inside this package (the FMU build fills it, so an FMU runs its
   libraries where no C compiler exists),
3. the user cache ``MICRORAPTOR_CACHE_DIR`` (default ``$XDG_CACHE_HOME/microraptor`` or
   ``~/.cache/microraptor``), where it is compiled on first use with ``$CC`` (default ``cc``).

Each library is named by a content hash (of its C source, or of this package's sources
and data and the CasADi version), so a library never serves other code than its own.
``MICRORAPTOR_CODEGEN`` (``auto``, ``always``, ``never``) sets the default for the plant.

``python -m microraptor.compile_all --out DIR`` compiles the default libraries into DIR.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import shlex
import subprocess
import tempfile
from collections.abc import Callable, Iterator
from functools import lru_cache
from pathlib import Path
from typing import Any

CFLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-DCASADI_MAX_NUM_THREADS=4")
MODES = ("auto", "always", "never")
PACKAGE = Path(__file__).resolve().parent

_log = logging.getLogger(__name__)


class CodegenUnavailable(RuntimeError):
    """The compiled function cannot be made or loaded here (the reason is the message)."""


def cache_dir() -> Path:
    """Directory where libraries compiled on first use are kept."""
    env = os.environ.get("MICRORAPTOR_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "microraptor"


def bundled_dir() -> Path:
    """``_compiled/`` inside the package (filled by the FMU build)."""
    return PACKAGE / "_compiled"


def search_dirs() -> list[Path]:
    extra = [Path(p) for p in os.environ.get("MICRORAPTOR_SOLVER_PATH", "").split(os.pathsep) if p]
    return [*extra, bundled_dir(), cache_dir()]


def default_mode() -> str:
    """``MICRORAPTOR_CODEGEN`` or ``auto``."""
    mode = os.environ.get("MICRORAPTOR_CODEGEN", "auto")
    if mode not in MODES:
        raise CodegenUnavailable(f"MICRORAPTOR_CODEGEN = '{mode}': expected one of {MODES}")
    return mode


def compiler() -> list[str]:
    return shlex.split(os.environ.get("CC", "cc"))


@lru_cache(maxsize=1)
def package_fingerprint() -> str:
    """Hash of this package's Python sources and data files, the CasADi version and the flags."""
    import casadi as ca

    h = hashlib.sha256()
    for p in sorted(PACKAGE.rglob("*")):
        rel = p.relative_to(PACKAGE)
        if (p.is_file() and p.suffix in (".py", ".toml") and "_compiled" not in rel.parts
                and "__pycache__" not in rel.parts):
            h.update(str(rel).encode())
            h.update(p.read_bytes())
    h.update(str(getattr(ca, "__version__", "?")).encode())
    h.update(" ".join(CFLAGS).encode())
    return h.hexdigest()


def library_name(stem: str, key: str) -> str:
    """File name of the library of ``stem`` with content key ``key`` (any string)."""
    return f"{stem}_{hashlib.sha256((key + ' '.join(CFLAGS)).encode()).hexdigest()[:16]}.so"


def compile_c(src: str, target: Path) -> None:
    """Compile ``src`` into ``target`` (written under a temporary name, then moved: never half-written)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        c = Path(tmp, target.stem + ".c")
        c.write_text(src)
        so = Path(tmp, target.name)
        cmd = [*compiler(), *CFLAGS, str(c), "-o", str(so), "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CodegenUnavailable(f"C compiler '{cmd[0]}' did not run: {exc}") from exc
        if proc.returncode != 0:
            raise CodegenUnavailable(f"compiling {target.name} with '{cmd[0]}' failed:\n{proc.stderr[-2000:]}")
        os.replace(so, target)


def generate_c(fn: Any) -> str:
    """C source of the CasADi Function ``fn`` (no header, no main)."""
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        try:  # generate() writes into the working directory
            os.chdir(tmp)
            fn.generate(f"{fn.name()}.c", {"with_header": False})
            return Path(tmp, f"{fn.name()}.c").read_text()
        finally:
            os.chdir(cwd)


def find_or_compile(lib: str, source: Callable[[], str], compile_into: Path | None = None,
                    name: str | None = None) -> Path:
    """The library file ``lib``: found in :func:`search_dirs`, else compiled from ``source()``.

    With ``name`` (the function's name), a library found but not loadable here (another
    platform's, or damaged) is passed over, and the one in the cache compiled anew.  With
    ``compile_into`` it is compiled there (unless present), whatever the other directories
    hold: the FMU build uses it to bundle the libraries.
    """
    if compile_into is not None:
        path = compile_into / lib
        if not path.exists():
            compile_c(source(), path)
        return path
    for d in search_dirs():
        path = d / lib
        if path.exists():
            if name is None:
                return path
            try:
                load(name, path)
                return path
            except CodegenUnavailable as exc:
                _log.warning("%s", exc)
    path = cache_dir() / lib
    compile_c(source(), path)
    return path


def bind(f: Any) -> tuple[list[Any], list[Any], Any, Any]:
    """Arrays bound once to every input and output of the CasADi Function ``f``, through its buffer.

    Returns ``(inputs, outputs, buffer, trigger)``: a call is the copies into ``inputs``,
    ``trigger()`` and reading ``outputs`` (no conversion on either side).
    """
    import numpy as np

    inputs = [np.zeros(f.size1_in(i)) for i in range(f.n_in())]
    outputs = [np.zeros(f.size1_out(i)) for i in range(f.n_out())]
    buf, trigger = f.buffer()
    for i, a in enumerate(inputs):
        buf.set_arg(i, memoryview(a))  # type: ignore[arg-type]
    for i, a in enumerate(outputs):
        buf.set_res(i, memoryview(a))  # type: ignore[arg-type]
    return inputs, outputs, buf, trigger


def load(name: str, path: Path) -> Any:
    """``casadi.external(name, ...)`` on a private copy of the library ``path``.

    Generated solvers keep their working memory in static variables of the library
    (a few slots, checked out per caller), and a process maps one file once however
    often it is opened: every caller of one file would share that memory, and what
    one run leaves in it would be read by the next.  Each load therefore maps its own
    copy (a temporary file, removed once mapped), so no two callers, instances or
    runs share a byte of it; the copy is unmapped when the returned function and its
    users are gone.
    """
    import casadi as ca

    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise CodegenUnavailable(f"cannot read {path}: {exc}") from exc
    with _private_file(Path(path).name, data) as private:
        try:
            return ca.external(name, private)
        except RuntimeError as exc:
            raise CodegenUnavailable(f"cannot load {path}: {exc}") from exc


@contextlib.contextmanager
def _private_file(name: str, data: bytes) -> Iterator[str]:
    """A path to a new file ``name`` holding ``data``, removed when the block ends.

    Removing a mapped library leaves the mapping intact (POSIX); where the system refuses
    (Windows), the copy stays in the temporary folder.
    """
    folder = tempfile.mkdtemp(prefix="mr_lib_")
    path = os.path.join(folder, name)
    try:
        with open(path, "wb") as f:
            f.write(data)
        yield path
    finally:
        with contextlib.suppress(OSError):
            os.remove(path)
            os.rmdir(folder)


def compiled_or_none(mode: str, what: str, make: Callable[[], Any]) -> Any:
    """``make()`` under ``mode``: its result, or None (interpreted) where it cannot be made.

    ``never`` gives None; ``auto`` logs why and gives None; ``always`` raises.
    """
    if mode not in MODES:
        raise CodegenUnavailable(f"{what}: codegen mode '{mode}' is not one of {MODES}")
    if mode == "never":
        return None
    try:
        return make()
    except CodegenUnavailable as exc:
        if mode == "always":
            raise
        _log.warning("%s: compiled code unavailable, interpreting instead: %s", what, exc)
        return None
