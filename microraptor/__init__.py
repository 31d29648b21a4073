"""Microraptor thrust-vectored VTOL UAV: the pure core (physics and algorithms).

Nothing in this package imports pythonfmu or fmpy.  ``BUILD_ID`` identifies
this copy of the core; every FMU records the build id it was packed with and
refuses to run beside a different build in the same process.
"""

from ._build import BUILD_ID

__version__ = "0.1.0"
__all__ = ["BUILD_ID", "__version__"]
