"""The FMU wrapper classes in-process, loaded as an FMU loads them (no build, no zip).

A wrapper imports its copy of the core, the FMI glue and pythonfmu relatively, from
the FMU's ``resources/`` folder (see ``fmus/microraptor_fmu_loader_1.py``).  Here
the build's own staging lays out such a folder from the checkout, and the FMU's
entry module imports it, once per process and wrapper, under a package name of its
own; the folder goes when the process ends.
"""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

from fmus.build import REGISTRY, FmuSource, stage_resources
from fmus.microraptor_fmu_loader_1 import load_slave_class


def load_wrapper(src: FmuSource) -> type:
    """Stage ``src`` as an FMU's resources folder and import its slave class from there."""
    stage = Path(tempfile.mkdtemp(prefix="mr_wrapper_"))
    atexit.register(shutil.rmtree, stage, True)
    stage_resources(src, "dev", stage, with_pythonfmu=True)
    return load_slave_class(stage)[1]


@functools.cache
def wrapper_class(name: str) -> type:
    """The slave class of the project's FMU ``name`` (Plant, Scenario, Controller, Allocator)."""
    return load_wrapper(next(s for s in REGISTRY if s.name == name))
