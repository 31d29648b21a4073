"""What a run depends on: mapped libraries, BLAS threads, code and package versions, host; their differences."""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import json
import os
import platform
import socket
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..slave import FmuSlave
from .records import REPLAY_ENVIRONMENT, THREAD_ENVIRONMENT, VERSIONED_PACKAGES

# --------------------------------------------------------------------------- what a run depends on
_LIBRARY_SUFFIXES = (".so", ".dylib", ".dll")
_BUNDLED: dict[str, frozenset[str]] = {}
_LIBRARY_OWNERS: dict[str, set[str]] = {}
"""Mapped solver library (path) -> the elements during whose calls this process loaded it.

Kept for the process: a library loaded once stays loaded for later runs of the same FMU
wherever the FMU's code caches it, and is then still that element's."""


def _is_library(name: str) -> bool:
    return name.endswith(_LIBRARY_SUFFIXES) or ".so." in name


def _base_name(path: str) -> str:
    name = path.rsplit("/", 1)[-1]
    return name[len("memfd:"):] if name.startswith("memfd:") else name


def _bundled_libraries(folder: str) -> frozenset[str]:
    """File names of the shared libraries an FMU carries in ``resources/`` (its solvers; not its FMI binary)."""
    if folder not in _BUNDLED:
        res = Path(folder, "resources")
        _BUNDLED[folder] = frozenset(p.name for p in res.rglob("*") if _is_library(p.name)) if res.is_dir() \
            else frozenset()
    return _BUNDLED[folder]


def _mapped_files() -> list[str] | None:
    """Paths of the files mapped into this process, in map order (Linux); ``None`` where unknown."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    out: dict[str, None] = {}
    for ln in lines:
        parts = ln.split(None, 5)
        if len(parts) == 6 and parts[5].strip():
            path = parts[5].strip()
            out[path[:-len(" (deleted)")] if path.endswith(" (deleted)") else path] = None
    return list(out)


@functools.lru_cache(maxsize=1)
def _foreign_prefixes() -> tuple[str, ...]:
    """Folders whose libraries are no FMU's solver: the Python installation and the system's."""
    import site
    import sysconfig

    dirs = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix,
            *(sysconfig.get_paths().get(k, "") for k in ("purelib", "platlib", "stdlib")),
            *getattr(site, "getsitepackages", lambda: [])(), "/usr", "/lib", "/lib32", "/lib64", "/etc"}
    return tuple(str(Path(d).resolve()) + os.sep for d in dirs if d)


def _solver_libraries(folders: Sequence[str]) -> set[str] | None:
    """The mapped libraries that may be an FMU's solver libraries (``None``: the maps cannot be read).

    A library is one if an FMU of ``folders`` carries its file name in ``resources/``
    (wherever it was loaded from: the FMU's extraction, another FMU's copy of the same
    code, a private copy), or if it is loaded from outside the Python installation, the
    system and the FMUs' FMI binaries (``binaries/``): a library compiled on first use
    into a cache, or loaded from memory.  :class:`_LibraryWatch` gives a library to the
    element during whose call it was loaded.
    """
    mapped = _mapped_files()
    if mapped is None:
        return None
    names = frozenset().union(*(_bundled_libraries(f) for f in folders))
    binaries = tuple(str(Path(f, "binaries").resolve()) + os.sep for f in folders)
    foreign = _foreign_prefixes()
    out = set()
    for p in mapped:
        name = _base_name(p)
        if p.startswith("/memfd:") or name in names or (
                _is_library(name) and p.startswith("/") and not p.startswith(binaries + foreign)):
            out.add(p)
    return out


class _LibraryWatch:
    """Notes which solver libraries each element's calls load, and which it has when it ends."""

    def __init__(self, folders: Mapping[str, str]) -> None:
        self.folders = dict(folders)
        self.final: dict[str, list[str] | None] = {}
        self._depth = 0

    @contextlib.contextmanager
    def call(self, element: str) -> Iterator[None]:
        if self._depth:  # a call made from a watched call (setup -> instantiate)
            yield
            return
        self._depth += 1
        before = _solver_libraries(list(self.folders.values()))
        try:
            yield
        finally:
            self._depth -= 1
            after = _solver_libraries(list(self.folders.values()))
            if before is not None and after is not None:
                for p in after - before:
                    _LIBRARY_OWNERS.setdefault(p, set()).add(element)

    def libraries(self, element: str) -> list[str] | None:
        """File names of the solver libraries ``element`` loaded that are still loaded (None: unknown)."""
        mapped = _solver_libraries(list(self.folders.values()))
        if mapped is None:
            return None
        for p in [p for p in _LIBRARY_OWNERS if p not in mapped]:  # unloaded since: no one's any more
            del _LIBRARY_OWNERS[p]
        return sorted({_base_name(p) for p in mapped if element in _LIBRARY_OWNERS.get(p, ())})

    def close(self, element: str) -> None:
        """The instance ends (before it can release its libraries): note what it has."""
        if element not in self.final:
            self.final[element] = self.libraries(element)


class _WatchedSlave(FmuSlave):
    """An :class:`~orchestration.slave.FmuSlave` whose loading calls the run's :class:`_LibraryWatch` sees."""

    def __init__(self, name: str, path: str, watch: _LibraryWatch) -> None:
        super().__init__(name, path)
        self._watch = watch
        self._stepped = False

    def setup(self, *args: Any, **kwargs: Any) -> None:
        with self._watch.call(self.name):
            super().setup(*args, **kwargs)

    def instantiate(self) -> None:
        with self._watch.call(self.name):
            super().instantiate()

    def enter_initialization(self) -> None:
        with self._watch.call(self.name):
            super().enter_initialization()

    def exit_initialization(self) -> None:
        with self._watch.call(self.name):
            super().exit_initialization()

    def do_step(self, t: float, h: float) -> None:
        if self._stepped:
            super().do_step(t, h)
            return
        self._stepped = True  # code loaded on first use (the plant's step) loads in the first step
        with self._watch.call(self.name):
            super().do_step(t, h)

    def terminate(self) -> None:
        self._watch.close(self.name)
        super().terminate()

    def free(self) -> None:
        self._watch.close(self.name)
        super().free()


_BLAS_THREAD_GETTERS = (
    ("openblas", ("openblas_get_num_threads", "openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
                  "scipy_openblas_get_num_threads64_")),
    ("mkl_rt", ("MKL_Get_Max_Threads",)),
    ("blis", ("bli_thread_get_num_threads",)),
    ("gomp", ("omp_get_max_threads",)),
    ("libomp", ("omp_get_max_threads",)),
    ("iomp", ("omp_get_max_threads",)),
)


def _blas_threads() -> dict[str, int | None]:
    """The thread count of every BLAS and OpenMP runtime loaded in this process, by library file name."""
    out: dict[str, int | None] = {}
    mode = getattr(os, "RTLD_NOLOAD", 0) | getattr(os, "RTLD_LAZY", 0)
    for path in _mapped_files() or ():
        name = _base_name(path)
        getters = next((g for key, g in _BLAS_THREAD_GETTERS if key in name.lower()), None)
        if getters is None or not _is_library(name) or name in out:
            continue
        out[name] = None
        try:
            lib = ctypes.CDLL(path, mode=mode)  # already loaded: this loads nothing
        except OSError:
            continue
        for sym in getters:
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn.restype, fn.argtypes = ctypes.c_int, []
                out[name] = int(fn())
                break
    return out


_CODE_HASHES: dict[str, str] = {}


def _code_fingerprint() -> dict[str, str]:
    """This package's code that ran here: SHA-256 (16 hex digits) of the sources of its loaded modules.

    Each module's source is hashed the first time it is seen loaded (a worker runs the code
    it imported, whatever the files hold later)."""
    pkg = __name__.split(".")[0]
    h = hashlib.sha256()
    for name in sorted(m for m in list(sys.modules) if m == pkg or m.startswith(pkg + ".")):
        if name not in _CODE_HASHES:
            file = getattr(sys.modules.get(name), "__file__", None)
            try:
                _CODE_HASHES[name] = hashlib.sha256(Path(file).read_bytes()).hexdigest() if file else ""
            except OSError:
                _CODE_HASHES[name] = ""
        h.update(f"{name} {_CODE_HASHES[name]}\n".encode())
    return {pkg: h.hexdigest()[:16]}


def _versions() -> dict[str, str | None]:
    """Versions of :data:`VERSIONED_PACKAGES`: of the module loaded here, else of the one installed."""
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in VERSIONED_PACKAGES:
        mod = sys.modules.get(name)
        version = getattr(mod, "__version__", None) if mod is not None else None
        if version is None:
            try:
                version = metadata.version(name)
            except metadata.PackageNotFoundError:
                version = None
        out[name] = None if version is None else str(version)
    return out


def _cpus() -> int | None:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count()


def _guid(folder: str) -> str | None:
    import xml.etree.ElementTree as ET

    try:
        for _, elem in ET.iterparse(str(Path(folder, "modelDescription.xml")), events=("start",)):
            return elem.get("guid")
    except (OSError, ET.ParseError):
        return None
    return None


def _host_environment() -> dict[str, Any]:
    """What this process's results depend on, that is known before anything runs."""
    return {"host": socket.gethostname(), "platform": f"{platform.system()} {platform.machine()}",
            "python": platform.python_version(), "cpus": _cpus(), "versions": _versions(),
            "environ": {k: os.environ.get(k) for k in REPLAY_ENVIRONMENT}}


def run_environment(folders: Mapping[str, str] | None = None,
                    libraries: Mapping[str, Sequence[str] | None] | None = None) -> dict[str, Any]:
    """What a run's result depends on besides its specification, as seen by this process.

    ``host``, ``platform``, ``python``, ``cpus``; ``versions`` of :data:`VERSIONED_PACKAGES`;
    ``code``: a hash of the sources of this package's modules that ran (the master);
    ``environ``: each of :data:`REPLAY_ENVIRONMENT` (``None``: unset); ``blas_threads``: the
    thread count of each BLAS / OpenMP runtime loaded (by library file name; read from the
    library); and per element of the run (``folders``: element -> FMU folder): ``fmus`` (the
    FMU's GUID), ``libraries`` (the solver libraries it loaded that were still loaded when it
    ended, by file name: the names carry a hash of their content) and ``backends``:
    ``"compiled"`` (it loaded a solver library), ``"interpreted"`` (it carries solver libraries
    and loaded none), ``"none"`` (it carries none) or ``"unknown"`` (the loaded libraries cannot
    be read here: Linux only).  Where the FMUs' code keeps a library loaded across runs, the
    libraries of a row are those its element's runs in the worker loaded so far.
    """
    env = _host_environment()
    env["code"] = _code_fingerprint()
    env["blas_threads"] = _blas_threads()
    folders = dict(folders or {})
    libraries = dict(libraries or {})
    env["fmus"] = {e: _guid(f) for e, f in sorted(folders.items())}
    env["libraries"], env["backends"] = {}, {}
    for e, f in sorted(folders.items()):
        libs = libraries.get(e)
        env["libraries"][e] = None if libs is None else list(libs)
        env["backends"][e] = ("unknown" if libs is None else "compiled" if libs
                              else "interpreted" if _bundled_libraries(f) else "none")
    return env


def _summaries(env: Mapping[str, Any]) -> dict[str, str]:
    """The readable columns ``backends``, ``versions`` and ``threads`` of a row's environment."""
    backends = ", ".join(f"{e} {b}" for e, b in sorted((env.get("backends") or {}).items()))
    versions = ", ".join([f"python {env.get('python')}",
                          *(f"{k} {v}" for k, v in (env.get("versions") or {}).items())])
    variables = " ".join(f"{k}={v}" for k, v in (env.get("environ") or {}).items()
                         if k in THREAD_ENVIRONMENT and v is not None) or "no thread variables set"
    loaded = ", ".join(f"{k} {v}" for k, v in sorted((env.get("blas_threads") or {}).items()))
    threads = f"{variables}; {loaded or 'no BLAS loaded'}; {env.get('cpus')} CPUs"
    return {"backends": backends, "versions": versions, "threads": threads}


def recorded_environment(row: Mapping[str, Any]) -> dict[str, Any] | None:
    """The environment a row recorded (:func:`run_environment`); ``None`` for a row without one."""
    text = row.get("environment")
    if not text:
        return None
    try:
        env = json.loads(text)
    except (TypeError, ValueError):
        return None
    return env if isinstance(env, dict) else None


def environment_differences(recorded: Mapping[str, Any], here: Mapping[str, Any]) -> list[str]:
    """What differs between a run's recorded environment and another's (keys absent from ``here``
    are not compared), one readable line each."""
    out = []
    for key, what in (("host", "host"), ("platform", "platform"), ("python", "Python"), ("cpus", "CPUs")):
        if key in here and recorded.get(key) != here.get(key):
            out.append(f"{what}: {recorded.get(key)} in the run, {here.get(key)} here")
    for key, what in (("versions", "version of {}"), ("code", "sources of {}"), ("environ", "{}"),
                      ("blas_threads", "threads of {}"),
                      ("fmus", "FMU {} (GUID)"), ("backends", "back end of {}"),
                      ("libraries", "solver libraries of {}")):
        if key not in here:
            continue
        a, b = recorded.get(key) or {}, here.get(key) or {}
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                x, y = (("unset" if v is None else v) if key == "environ" else v for v in (a.get(k), b.get(k)))
                out.append(f"{what.format(k)}: {x} in the run, {y} here")
    return out
