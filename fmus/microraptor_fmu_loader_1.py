"""Entry point of every Microraptor FMU: each instance runs its own copy of its FMU's code.

pythonfmu imports the module that ``resources/slavemodule.txt`` names through
``sys.modules``: the first FMU a process loads imports it from its own
``resources/`` folder, and every later FMU, of any build, gets that same module
back.  So this module holds no model code and never changes: it is the same file
in every FMU of every build (a change of this contract gets a new module name,
``..._2``).  Its one class, instantiated by pythonfmu with an FMU's ``resources``
folder, imports that folder's code (the FMU's wrapper, its copy of the core and of
pythonfmu) as a package of the instance's own, under a name no other instance
uses, and returns the FMU's real slave.  The wrapper and the core import each
other only relatively, so nothing resolves to another FMU's modules; the core
loads its compiled libraries from its own folder, each as a private copy with
its own static memory (``microraptor.codegen.load``).  When the instance is
freed its package leaves ``sys.modules`` and its modules, loggers and libraries
go with it.  pythonfmu also puts the folder first on ``sys.path``; it is moved to
the end at once (so that no other import in the process finds its modules before
their own) and taken off when the instance is freed (the folder may be deleted then).

``resources/microraptor_entry.txt`` names the FMU's own slave as ``module:Class``.
"""

from __future__ import annotations

import atexit
import ctypes
import gc
import importlib
import importlib.machinery
import importlib.util
import logging
import os
import sys
import uuid
import weakref
from typing import Any

from pythonfmu import Fmi2Slave  # what pythonfmu's builder looks for; instances are never of this class

ENTRY_FILE = "microraptor_entry.txt"
PACKAGE_PREFIX = "_microraptor_fmu_"


def _entry(resources: str) -> tuple[str, str]:
    path = os.path.join(resources, ENTRY_FILE)
    try:
        with open(path, encoding="utf-8") as f:
            module, _, cls = f.read().strip().partition(":")
    except OSError as exc:
        raise RuntimeError(f"this FMU's resources folder has no readable {ENTRY_FILE}: {exc}") from exc
    if not module.isidentifier() or not cls.isidentifier():
        raise RuntimeError(f"{path}: expected 'module:Class', found {module}:{cls}")
    return module, cls


def load_slave_class(resources: str | os.PathLike[str]) -> tuple[str, type]:
    """Import the FMU code of ``resources`` as a new package; return its name and the slave class."""
    resources = os.fspath(resources)
    module, cls = _entry(resources)
    # unique in the process even across several copies of this module (a host may import the
    # checkout's and an FMU's): a random part, not a counter
    package = f"{PACKAGE_PREFIX}{uuid.uuid4().hex}"
    spec = importlib.machinery.ModuleSpec(package, None, is_package=True)
    spec.submodule_search_locations = [resources]
    pkg = importlib.util.module_from_spec(spec)
    sys.modules[package] = pkg
    try:
        return package, getattr(importlib.import_module(f"{package}.{module}"), cls)
    except BaseException:
        unload(package)
        raise


def unload(package: str) -> None:
    """Drop every module and logger of ``package`` (its objects go when nothing refers to them)."""
    for name in [n for n in sys.modules if n == package or n.startswith(package + ".")]:
        sys.modules.pop(name, None)
    loggers = logging.Logger.manager.loggerDict
    for name in [n for n in loggers if n == package or n.startswith(package + ".")]:
        loggers.pop(name, None)


def _off_sys_path(resources: str) -> None:
    while resources in sys.path:
        sys.path.remove(resources)
    # the finders of the folder and of every package in it (the package imports cached them)
    for entry in [p for p in sys.path_importer_cache if p == resources or p.startswith(resources + os.sep)]:
        sys.path_importer_cache.pop(entry, None)


def _to_end_of_sys_path(resources: str) -> None:
    if resources in sys.path:
        _off_sys_path(resources)
        sys.path.append(resources)


def _release(package: str, resources: str) -> None:
    unload(package)
    _off_sys_path(resources)


class Model(Fmi2Slave):
    """Stands in for the FMU's slave class: instantiating it returns the FMU's own slave."""

    def __new__(cls, **kwargs: Any) -> Any:  # type: ignore[misc]
        resources = kwargs.get("resources")
        if not resources:
            raise RuntimeError("the host passed no resources folder: cannot load the FMU's code")
        _to_end_of_sys_path(resources)
        package, slave_class = load_slave_class(resources)
        # The slave derives from the FMU's own copy of pythonfmu: tools that check it against
        # the pythonfmu they imported (pythonfmu's builder does) are told it is one.
        Fmi2Slave.register(slave_class)
        try:
            slave = slave_class(**kwargs)
        except BaseException:
            unload(package)
            raise
        weakref.finalize(slave, _release, package, resources)
        _guard_library_exit(resources)
        return slave

    def do_step(self, current_time: float, step_size: float) -> bool:  # pragma: no cover - never an instance
        raise NotImplementedError


# ---------------------------------------------------------------------------- native hosts
# When a native (C/C++/Java) host loads the FMU, pythonfmu starts the interpreter itself
# and finalises it from its library destructor at process exit, after libcasadi's static
# C++ objects are gone: destroying a CasADi object still alive then (a cache, an instance
# the host never freed) would crash the host.  The atexit handler runs first in
# Py_FinalizeEx and keeps them alive; the process is ending and the memory goes with it.
# Installed once per process, here, because this module is imported once per process.
_PYTHON_HOST = bool(getattr(sys, "orig_argv", [""]))  # the interpreter a native host started has no command line
_NATIVE_MODULES = ("casadi",)
_KEPT_AT_TEARDOWN: list[Any] = []


def _keep_native_objects_at_teardown() -> None:
    keep = [obj for obj in gc.get_objects()
            if str(getattr(type(obj), "__module__", "")).split(".", 1)[0] in _NATIVE_MODULES]
    if keep:
        _KEPT_AT_TEARDOWN.append(keep)
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(keep))


if not _PYTHON_HOST:
    atexit.register(_keep_native_objects_at_teardown)


# ---------------------------------------------------------------------------- process exit
# pythonfmu 0.7.0's library keeps its interpreter state in a function-local static
# ``std::shared_ptr`` (``pyState()``) and resets it again from its library destructor
# (``finalizePythonInterpreter``, an ``__attribute__((destructor))``).  A library that is
# unloaded (dlclose) runs that destructor first, then destroys the static: no harm.  One
# still loaded when the process exits meets the other order: glibc first runs the exit
# handlers, which destroy the static (freeing the state when it held the last reference),
# and only then the library destructors, whose reset writes into the freed block
# ("corrupted double-linked list" and the like, now and then).  So the static is emptied
# before then, while it is whole, by calling the library's own finalizePythonInterpreter:
#
# - in a Python host, from this interpreter's atexit, which runs before the process's exit
#   handlers: for each library that made an instance here and is still loaded, looked up by
#   the name the host loaded it under (its file may be gone by then), without holding it in
#   between.  Some always are: the first of these libraries a process loads provides the
#   C++ symbols of GNU "unique" binding to the later ones, and glibc never unloads it;
# - in a native host, the interpreter is pythonfmu's own and is finalised by those very exit
#   handlers, so the function is registered as a C exit handler of its own (registered
#   later, it runs earlier); the library is held loaded for it (a native host keeps it to
#   the end anyway).
_LIBRARIES: set[str] = set()
_GUARDED: set[int] = set()


def _fmu_libraries(resources: str) -> list[str]:
    binaries = os.path.join(os.path.dirname(os.path.normpath(resources)), "binaries", "linux64")
    try:
        return [os.path.join(binaries, n) for n in os.listdir(binaries) if n.endswith(".so")]
    except OSError:
        return []


def _loaded(path: str) -> ctypes.CDLL | None:
    """The library at ``path`` if this process has it loaded (RTLD_NOLOAD: never loads it)."""
    try:
        return ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
    except OSError:
        return None


class _LinkMap(ctypes.Structure):
    _fields_ = (("l_addr", ctypes.c_void_p), ("l_name", ctypes.c_char_p))  # the first two of glibc's


_RTLD_DI_LINKMAP = 2


def _loaded_name(path: str) -> str | None:
    """The name under which this process loaded the library at ``path`` (its ``l_name``), if it did."""
    lib = _loaded(path)
    if lib is None:
        return None
    entry = ctypes.POINTER(_LinkMap)()
    try:
        found = ctypes.CDLL(None).dlinfo(ctypes.c_void_p(lib._handle), _RTLD_DI_LINKMAP, ctypes.byref(entry)) == 0
    except AttributeError:  # no dlinfo: not glibc
        found = False
    name = entry.contents.l_name if found and entry else None
    _dlclose(lib._handle)  # the lookup took a reference: given back, the host alone decides
    return os.fsdecode(name) if name else None


def _dlclose(handle: int) -> None:
    from _ctypes import dlclose  # POSIX builds of CPython

    dlclose(handle)


def _guard_library_exit(resources: str) -> None:
    if not sys.platform.startswith("linux"):
        return
    if _PYTHON_HOST:
        _LIBRARIES.update(n for n in map(_loaded_name, _fmu_libraries(resources)) if n)
        return
    try:
        cxa_atexit = ctypes.CDLL(None).__cxa_atexit
    except (OSError, AttributeError):
        return
    cxa_atexit.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
    for path in _fmu_libraries(resources):
        lib = _loaded(path)
        fn = getattr(lib, "finalizePythonInterpreter", None) if lib is not None else None
        address = ctypes.cast(fn, ctypes.c_void_p).value if fn is not None else None
        if address and address not in _GUARDED:
            _GUARDED.add(address)
            _KEPT_AT_TEARDOWN.append(lib)  # held: the handler must find its code mapped
            cxa_atexit(address, None, None)


def _empty_library_states() -> None:
    for path in sorted(_LIBRARIES):
        lib = _loaded(path)
        fn = getattr(lib, "finalizePythonInterpreter", None) if lib is not None else None
        if fn is not None:
            fn()  # ctypes lets go of the GIL for the call: pythonfmu's thread may take it


if _PYTHON_HOST:  # once per process: this module is imported once per process
    atexit.register(_empty_library_states)
