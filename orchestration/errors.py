"""The orchestration's exception classes.

They are deliberately not defined in (or derived from) the pure core
``microraptor``: the master loads the project's pythonfmu FMUs into its own
Python process, and each FMU refuses to run next to a different build of the
core, so the master must not import the checkout's core at all.
"""


class OrchestrationError(Exception):
    """Base class of the errors raised by the co-simulation orchestration."""


class SspError(OrchestrationError, ValueError):
    """An SSD, SSV, SSM or SSP archive is malformed, schema-invalid or inconsistent.

    The message names the file and the element (with its line where known).
    """


class SimulationError(OrchestrationError, RuntimeError):
    """A co-simulation failed: an FMI call returned an error, a value diverged, ...

    The message names the component, the FMI function or variable and the time.
    """


class OutputError(OrchestrationError):
    """Results cannot be written where asked: a folder, an input file, no permission, a full disk.

    The message names the file and says what, if anything, of the run it holds.
    """
