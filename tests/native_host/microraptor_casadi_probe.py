"""CasADi probe FMU (tests only): the pattern that crashed native hosts, on the project's base class.

It builds a ``casadi.Function`` in ``__init__`` (per instance) and keeps a
second one in a module-level cache shared by every instance, in a module of
its own that stays in ``sys.modules`` (as the core's allocation problems do in
``microraptor.allocation``), evaluates both in every step, and logs a message
with ``%`` signs every ``log_every`` steps.  Output ``y = 2 sin(u) + u**2``.
"""

from __future__ import annotations

import sys
import types

import casadi as ca

from .microraptor.signals import Signal
from .microraptor_fmi.base import MicroraptorSlave as Fmi2Slave
from .microraptor_fmi.base import ParamSpec

PERCENT_MESSAGE = "progress 100% done, %s %d %n %%"
_CACHE_MODULE = "microraptor_casadi_probe_cache"


def _shared_square() -> ca.Function:
    cache = sys.modules.get(_CACHE_MODULE)
    if cache is None:
        cache = types.ModuleType(_CACHE_MODULE, "CasADi functions shared by every probe instance")
        cache.FUNCTIONS = {}
        sys.modules[_CACHE_MODULE] = cache
    fn = cache.FUNCTIONS.get("square")
    if fn is None:
        x = ca.SX.sym("x")
        fn = cache.FUNCTIONS["square"] = ca.Function("square", [x], [x * x])
    return fn


class CasadiProbe(Fmi2Slave):
    """Evaluates one per-instance and one shared CasADi function per step."""

    fmu_name = "CasadiProbe"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        x = ca.SX.sym("x")
        self.twice_sin = ca.Function("twice_sin", [x], [2 * ca.sin(x)])
        self.square = _shared_square()
        self.register_signals([Signal("u", "1", "probe input")], "input")
        self.register_signals([Signal("y", "1", "2 sin(u) + u^2")], "output")
        self.register_parameters([ParamSpec("log_every", 100, "1", "steps between two log messages",
                                            type="Integer", min=1)])
        self._k = 0

    def step(self, t: float, h: float) -> None:
        u = self.value("u")
        self.set_outputs(["y"], [float(self.twice_sin(u)) + float(self.square(u))])
        self._k += 1
        if self._k % self.value("log_every") == 0:
            self.log(PERCENT_MESSAGE)

    def release(self) -> None:
        self.twice_sin = None
