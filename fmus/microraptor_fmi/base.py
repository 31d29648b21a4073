"""The base class of every FMU of the project, over ``pythonfmu.Fmi2Slave``.

What it adds to pythonfmu 0.7.0 (which every FMU needs and none should repeat):

* signals registered from the one signal table (:mod:`microraptor.signals`)
  and parameters from records, each with a real ``unit`` attribute, a
  ``UnitDefinitions`` section and the unit and frame in the description;
* a legal variability for every Integer/Boolean variable and a complete
  ``ModelStructure`` (``Outputs`` and ``InitialUnknowns``), so ``fmpy validate``
  reports no problems;
* no exception ever escapes into the pythonfmu C++ layer (which would turn it
  into ``fmi2Fatal`` with the instance destroyed and the log lost): a failing
  step is logged with its traceback at ``fmi2Error`` level and reported as
  ``fmi2Discard`` (the only non-fatal error status pythonfmu 0.7.0 lets Python
  code return from ``fmi2DoStep``);
* non-finite inputs, and inputs beyond their unit's plausible magnitude, are
  refused with a message naming the variable; the step is refused (``fmi2Discard``)
  until the host sets a valid value again;
* a check, when the FMU's code is imported (inside ``fmi2Instantiate``), that
  the host's Python has the packages the FMU needs; the message names the
  missing package;
* the reason of every refusal reaches the host's log: pythonfmu 0.7.0 drops the
  messages queued by a call that raises (and reports "unknown error"), so a bad
  parameter is logged when it is set, and initialisation is tried once on
  entering initialisation mode, where a failure is logged and the call still
  returns; ``fmi2ExitInitializationMode`` then refuses with ``fmi2Fatal``;
* safe behaviour in native (C/C++/Java) hosts (see "Native hosts" below).

Each instance runs its own copy of this package, the core and pythonfmu,
imported by the FMU's entry module (``microraptor_fmu_loader_1``) from the
instance's ``resources`` folder under a package name of its own; this module
therefore imports the core and pythonfmu relatively.

Native hosts
------------
pythonfmu 0.7.0 hands every log message to the host's ``fmi2CallbackLogger``
as the *format* argument, and FMI 2.0 loggers (every native tool's) expand it
with ``printf``: a ``%`` in a message (a traceback, a CasADi or IPOPT text,
"100 %") then reads arguments that were never passed and crashes the host
inside ``PySlaveInstance::clearLogBuffer``, on whichever FMI call comes next.
:meth:`MicroraptorSlave.log` therefore escapes ``%`` as ``%%``.

When pythonfmu has started the interpreter (a native host), it finalises it
from its library destructor at process exit, on its own thread, after the C++
static objects of ``libcasadi`` are destroyed.  The base class holds no
reference cycle to the instance (getters and setters refer to it weakly), so
``fmi2FreeInstance`` destroys the instance and its CasADi objects at once, while
CasADi is intact; :meth:`terminate` calls the :meth:`release` hook; and the
entry module keeps whatever CasADi objects are still alive at teardown from
being destroyed after their library.

Subclasses implement :meth:`initialize` (parameters known; run on entering
initialisation mode as a trial, and at its end for real) and :meth:`step` (one
communication step).  A subclass whose outputs at initialisation depend on its
parameters alone sets ``publish_on_enter`` so that a master propagating initial
values sees them.
"""

from __future__ import annotations

import gc
import importlib
import math
import sys
import traceback
import weakref
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any
from xml.etree.ElementTree import Element, SubElement

from ..microraptor.errors import ParameterError
from ..pythonfmu import Fmi2Slave
from ..pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability
from ..pythonfmu.variables import Boolean, Integer, Real, ScalarVariable
from ._build import BUILD_ID as FMI_BUILD_ID
from .host_logger import HostLogger
from .units import unit_definitions

REQUIRED_PACKAGES: tuple[str, ...] = ("numpy", "scipy", "casadi")


class FmuSetupError(RuntimeError):
    """The FMU cannot run in this process (missing package, bad parameter)."""


def exact_real(x: float) -> str:
    """``x`` as pythonfmu writes a Real (16 significant digits), or with 17 where 16 do not read back as ``x``."""
    text = f"{x:.16g}"
    return text if float(text) == x else f"{x:.17g}"


@dataclass(frozen=True)
class ParamSpec:
    """One FMU parameter: name, start value (SI), unit, description, type and range."""

    name: str
    start: float | int | bool
    unit: str
    description: str
    type: str = "Real"
    min: float | None = None
    max: float | None = None


def _host_python() -> str:
    """The interpreter the FMU runs on, as a user needs to know it (version and installation)."""
    impl = f"{sys.implementation.name} {sys.version.split()[0]}"
    embedded = not getattr(sys, "orig_argv", [""])
    return f"{impl}, prefix {sys.prefix}" + (" (embedded in a native host)" if embedded else "")


def missing_packages(packages: Iterable[str]) -> list[str]:
    """The packages of ``packages`` that this interpreter cannot import, each with the reason."""
    missing = []
    for pkg in packages:
        try:
            importlib.import_module(pkg)
        except Exception as exc:  # ImportError, or a broken binary extension
            missing.append(f"{pkg} ({type(exc).__name__}: {exc})")
    return missing


def check_packages(packages: Iterable[str], fmu_name: str) -> None:
    """Raise :class:`FmuSetupError` naming every package of ``packages`` that cannot be imported.

    The message also goes to ``stderr``: pythonfmu passes it to the host's
    logger only when the host instantiated with ``loggingOn``.
    """
    missing = missing_packages(packages)
    if missing:
        msg = (f"{fmu_name}: the host's Python ({_host_python()}) cannot import required package(s): "
               f"{', '.join(missing)}. Install them into the Python that the FMU host uses, or set "
               f"PYTHONPATH to a site-packages that has them (see 'Using the FMUs in other tools' in "
               f"the FMU's documentation).")
        try:
            print(msg, file=sys.stderr, flush=True)
        except Exception:  # no usable stderr in some hosts
            pass
        raise FmuSetupError(msg)


_MAX_PLANS = 64  # reference lists remembered per instance (a host that varies them is served uncached)
_BIG = sys.float_info.max  # no bound: inf and NaN still fail -_BIG <= v <= _BIG


# The FMU script imports this module before any part of the core: a missing package is
# reported here, inside fmi2Instantiate, with its name, instead of as an ImportError deep in
# the core (or, for a lazily imported package, as a failure in the middle of a run).
check_packages(REQUIRED_PACKAGES, "Microraptor FMU")


class MicroraptorSlave(Fmi2Slave):
    """Base class: see the module docstring.  Subclasses set ``fmu_name``."""

    fmu_name = "Microraptor"
    build_id = FMI_BUILD_ID
    required_packages: tuple[str, ...] = REQUIRED_PACKAGES
    publish_on_enter = False  # True: the outputs of the trial initialisation are published (parameters only)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        check_packages(self.required_packages, self.fmu_name)
        self._host_logger = HostLogger(kwargs.get("logger"), self.instance_name)
        self._values: dict[str, Any] = {}
        self._units: dict[str, str] = {}
        self._inputs: list[str] = []
        self._outputs: list[str] = []
        self._params: dict[str, ParamSpec] = {}
        self._input_faults: dict[str, str] = {}
        self._real_names: dict[int, str] = {}
        self._plans: dict[tuple[int, ...], tuple[tuple[str, ...], tuple[float, ...], tuple[float, ...]]] = {}
        self._limits: dict[str, float] = {}
        self._set_by_host: set[str] = set()
        self._initialized = False
        self.time = 0.0

    # ------------------------------------------------------------------ registration
    def _register(self, var: ScalarVariable, name: str, unit: str) -> None:
        # No reference back to self: an instance without cycles is destroyed, with every CasADi
        # object it owns, inside fmi2FreeInstance (see the module docstring).
        me = weakref.ref(self)
        var.getter = lambda n=name, vals=self._values: vals[n]  # type: ignore[misc]
        var.setter = lambda v, n=name: me()._set_value(n, v)  # type: ignore[misc, union-attr]
        self._units[name] = unit
        self.register_variable(var, nested=False)
        if isinstance(var, Real):
            self._real_names[var.value_reference] = name

    # ------------------------------------------------------------------ fast Real access
    # pythonfmu calls one getter/setter closure per variable; the closed loop exchanges about a
    # hundred Reals per step, so the Real calls read and write the value table directly (the same
    # checks as _set_value: a non-finite or implausible value is refused and logged).
    # A host asks for the same lists of references step after step: each list's names (and, for
    # setting, the bounds a value passes without a closer look) are looked up once and kept.
    def _real_plan(self, vrs: list[int]) -> tuple[tuple[str, ...], tuple[float, ...], tuple[float, ...], bool]:
        key = tuple(vrs)
        plan = self._plans.get(key)
        if plan is None:
            names = self._real_names
            bad = [vr for vr in key if vr not in names]
            if bad:
                raise TypeError(f"{self.fmu_name}: valueReference(s) {bad} are not Real variables")
            ns = tuple(names[vr] for vr in key)
            bounds = [self._bounds(n) for n in ns]
            plan = (ns, tuple(lo for lo, _ in bounds), tuple(hi for _, hi in bounds),
                    any(n in self._params for n in ns))
            if len(self._plans) < _MAX_PLANS:
                self._plans[key] = plan
        return plan

    def _bounds(self, name: str) -> tuple[float, float]:
        """What a Real may be set to without a closer look: its plausible magnitude, or its range."""
        if name in self._limits:
            return -self._limits[name], self._limits[name]
        p = self._params.get(name)
        lo = p.min if p is not None and p.min is not None else -_BIG
        hi = p.max if p is not None and p.max is not None else _BIG
        return lo, hi

    def get_real(self, vrs: list[int]) -> list[float]:
        vals = self._values
        return [float(vals[n]) for n in self._real_plan(vrs)[0]]

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        names, lows, highs, has_params = self._real_plan(vrs)
        self._set_by_host.update(names)
        vals = self._values
        if not self._input_faults and not (has_params and self._initialized):
            for name, lo, hi, value in zip(names, lows, highs, values, strict=True):
                if lo <= value <= hi:
                    vals[name] = float(value)
                else:
                    self._set_value(name, float(value))
        else:
            for name, value in zip(names, values, strict=True):
                self._set_value(name, float(value))

    def _set_value(self, name: str, value: Any) -> None:
        """Set a variable, refusing (and logging, now: see the module docstring) a value it cannot take."""
        self._set_by_host.add(name)
        if self._initialized and name in self._params:
            # FMI 2.0 section 4.2.4: a fixed parameter is set only before initialisation ends.
            # Ignoring it would leave the host believing it applied, so the steps are refused.
            msg = f"{self.fmu_name}: parameter '{name}' cannot be set after initialisation (t = {self.time:.6g} s)"
            self._input_faults[name] = msg
            self.log(msg, Fmi2Status.error)
            return
        why = self._refusal(name, value)
        if why is not None:
            kind = "parameter" if name in self._params else "input"
            msg = f"{self.fmu_name}: {kind} '{name}' = {value} {why}"
            if kind == "input":
                msg += f" at t = {self.time:.6g} s"
            self._input_faults[name] = msg
            self.log(msg, Fmi2Status.error)
            return
        self._input_faults.pop(name, None)  # a valid value again: the fault is over
        self._values[name] = value

    def _refusal(self, name: str, value: Any) -> str | None:
        if isinstance(value, float) and not math.isfinite(value):
            return "is not finite"
        limit = self._limits.get(name)
        if limit is not None and abs(value) > limit:
            return f"exceeds the plausible magnitude {limit:g}"
        p = self._params.get(name)
        if p is not None and p.type != "Boolean":
            if p.min is not None and value < p.min:
                return f"is below its minimum {p.min:g}"
            if p.max is not None and value > p.max:
                return f"is above its maximum {p.max:g}"
        return None

    def set_by_host(self, name: str) -> bool:
        """Whether the host has set ``name`` (an input never set holds what the FMU chooses)."""
        return name in self._set_by_host

    @staticmethod
    def _describe(desc: str, unit: str) -> str:
        return f"{desc} [{unit}]" if unit and unit != "1" else desc

    def register_signals(self, signals: Sequence[Any], causality: str) -> None:
        """Register inputs or outputs from a signal table (``microraptor.signals``).

        A Real input beyond its unit's plausible magnitude (``signals.PLAUSIBLE_MAGNITUDE``)
        is refused like a non-finite one.
        """
        from ..microraptor.signals import plausible_magnitude  # this FMU's copy of the core

        caus = Fmi2Causality.input if causality == "input" else Fmi2Causality.output
        for s in signals:
            desc = self._describe(s.description, s.unit)
            if s.type == "Real":
                var: ScalarVariable = Real(s.name, causality=caus, description=desc,
                                           variability=Fmi2Variability.continuous,
                                           **({"start": float(s.start)} if caus == Fmi2Causality.input else {}))
                self._values[s.name] = float(s.start)
            elif s.type == "Boolean":
                var = Boolean(s.name, causality=caus, description=desc,
                              variability=Fmi2Variability.discrete,
                              **({"start": bool(s.start)} if caus == Fmi2Causality.input else {}))
                self._values[s.name] = bool(s.start)
            else:
                var = Integer(s.name, causality=caus, description=desc,
                              variability=Fmi2Variability.discrete,
                              **({"start": int(s.start)} if caus == Fmi2Causality.input else {}))
                self._values[s.name] = int(s.start)
            self._register(var, s.name, s.unit)
            (self._inputs if caus == Fmi2Causality.input else self._outputs).append(s.name)
            limit = plausible_magnitude(s) if caus == Fmi2Causality.input else None
            if limit is not None and s.type == "Real":
                self._limits[s.name] = limit

    def register_parameters(self, specs: Iterable[ParamSpec]) -> None:
        """Register fixed parameters (set before initialisation, e.g. from an SSV file)."""
        for p in specs:
            desc = self._describe(p.description, p.unit)
            kw = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                      description=desc)
            if p.type == "Real":
                var: ScalarVariable = Real(p.name, start=float(p.start), **kw)
                self._values[p.name] = float(p.start)
            elif p.type == "Boolean":
                var = Boolean(p.name, start=bool(p.start), **kw)
                self._values[p.name] = bool(p.start)
            else:
                var = Integer(p.name, start=int(p.start), **kw)
                self._values[p.name] = int(p.start)
            self._params[p.name] = p
            self._register(var, p.name, p.unit)

    # ------------------------------------------------------------------ values
    def value(self, name: str) -> Any:
        return self._values[name]

    def values(self, names: Iterable[str]) -> list[Any]:
        v = self._values
        return [v[n] for n in names]

    def set_outputs(self, names: Sequence[str], vals: Sequence[Any]) -> None:
        v = self._values
        for n, x in zip(names, vals, strict=False):
            v[n] = x

    def check_parameters(self) -> None:
        """Reject non-finite or out-of-range parameters, naming them."""
        for name, msg in self._input_faults.items():
            if name in self._params:  # refused when it was set: initialisation must fail too
                raise FmuSetupError(msg)
        for name in self._params:
            why = self._refusal(name, self._values[name])
            if why is not None:
                raise FmuSetupError(f"{self.fmu_name}: parameter '{name}' = {self._values[name]} {why}")

    # ------------------------------------------------------------------ logging
    def log(self, msg: str, status: Fmi2Status = Fmi2Status.ok, category: str | None = None,
            debug: Any = None) -> None:
        """Queue a message for the host's FMI logger, with ``%`` escaped.

        pythonfmu 0.7.0 passes the text as the logger's printf *format*; an
        unescaped ``%`` crashes a native host (see the module docstring).
        """
        text = str(msg).replace("%", "%%")
        super().log(text, status, category)
        if status >= Fmi2Status.warning and not self._host_logger.host_logging_on():
            self._host_logger.send(status, category or f"logStatus{status.name.capitalize()}", text)

    def _log_before_raise(self, msg: str, status: Fmi2Status = Fmi2Status.fatal) -> None:
        """Log a message that must survive the call raising (pythonfmu drops the call's queue then)."""
        text = str(msg).replace("%", "%%")
        self._host_logger.send(status, f"logStatus{status.name.capitalize()}", text)

    # ------------------------------------------------------------------ FMI calls
    def _failure(self, what: str, exc: Exception) -> str:
        """One line naming the FMU and the reason (a refusal of ours already names the FMU)."""
        return str(exc) if isinstance(exc, FmuSetupError) else f"{self.fmu_name}: {what} failed: {exc}"

    def _initialize_checked(self) -> None:
        self.check_parameters()
        self.initialize()

    def enter_initialization_mode(self) -> None:
        # Parameters are set by now (the host sets them before or in initialisation mode).
        # Initialisation is tried here, where a failure can still be logged (a call that raises
        # loses its messages: see the module docstring); it runs for real at the end of the mode.
        # Outputs that depend on parameters only are published here (publish_on_enter), so a
        # master that propagates initial values sees the real initial outputs.
        kept = None if self.publish_on_enter else {n: self._values[n] for n in self._outputs}
        try:
            self._initialize_checked()
        except Exception as exc:
            why = "" if isinstance(exc, (FmuSetupError, ParameterError)) else f"\n{traceback.format_exc()}"
            self.log(self._failure("initialisation", exc) + why, Fmi2Status.error)
        finally:
            if kept is not None:
                self._values.update(kept)

    def exit_initialization_mode(self) -> None:
        # An error here must stop the host: raising gives fmi2Fatal (its reason was logged on entry).
        try:
            self._initialize_checked()
        except Exception as exc:
            msg = self._failure("initialisation", exc)
            self._log_before_raise(msg)
            raise FmuSetupError(msg) from exc
        self._initialized = True

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self.time = float(start_time)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._input_faults:
            for msg in self._input_faults.values():
                self.log(msg + "; step refused", Fmi2Status.error)
            return False
        try:
            self.time = float(current_time)
            self.step(float(current_time), float(step_size))
            self.time = float(current_time) + float(step_size)
            return True
        except Exception as exc:
            self.log(f"{self.fmu_name}: step at t = {current_time:.6g} s (h = {step_size:.6g} s) failed: "
                     f"{exc}\n{traceback.format_exc()}", Fmi2Status.error)
            return False

    def terminate(self) -> None:
        """``fmi2Terminate``: drop native resources (CasADi functions, solvers) while CasADi is intact."""
        try:
            self.release()
        except Exception as exc:
            self.log(f"{self.fmu_name}: release at terminate failed: {exc}\n{traceback.format_exc()}",
                     Fmi2Status.warning)
        gc.collect()

    # ------------------------------------------------------------------ subclass API
    def release(self) -> None:
        """Called from :meth:`terminate`: drop compiled functions and solvers (default: nothing)."""

    def initialize(self) -> None:
        """Called on entering initialisation mode and at its end (parameters are set); idempotent."""

    def step(self, t: float, h: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    # ------------------------------------------------------------------ modelDescription
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        root = super().to_xml(model_options or {})
        # Units on every Real variable, and the UnitDefinitions they refer to.
        used = set()
        for sv in root.iter("ScalarVariable"):
            name = sv.get("name", "")
            real = sv.find("Real")
            unit = self._units.get(name, "")
            if real is not None and unit:
                real.set("unit", unit)
                used.add(unit)
            if real is not None and real.get("start") is not None:
                # pythonfmu writes 16 significant digits, which not every double survives (120 deg/s in
                # rad/s does not): a host applying the start values would set another value than the
                # FMU's own.  17 digits where 16 do not read back.
                real.set("start", exact_real(float(self._values[name])))
            # a parameter's admitted range, as check_parameters enforces it, declared for the host
            p = self._params.get(name)
            kind = sv.find("Real") if real is not None else sv.find("Integer")
            if p is not None and kind is not None:
                fmt = (lambda x: exact_real(float(x))) if real is not None else (lambda x: str(int(x)))
                for attr in ("min", "max"):
                    if getattr(p, attr) is not None:
                        kind.set(attr, fmt(getattr(p, attr)))
        cosim = root.find("CoSimulation")
        root.insert(list(root).index(cosim) + 1 if cosim is not None else 0, unit_definitions(sorted(used)))
        # ModelStructure: outputs change only in fmi2DoStep, so none depends directly on an input.
        structure = root.find("ModelStructure")
        assert structure is not None
        for child in list(structure):
            structure.remove(child)
        order = {v.name: i + 1 for i, v in enumerate(self.vars.values())}
        if self._outputs:
            outs = SubElement(structure, "Outputs")
            for n in self._outputs:
                SubElement(outs, "Unknown", index=str(order[n]), dependencies="")
            init = SubElement(structure, "InitialUnknowns")
            for n in self._outputs:
                SubElement(init, "Unknown", index=str(order[n]))
        return root
