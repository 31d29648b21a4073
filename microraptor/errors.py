"""The project's own exception classes."""


class MicroraptorError(Exception):
    """Base class of every error raised by the core."""


class ParameterError(MicroraptorError, ValueError):
    """A parameter value is unknown, missing, non-finite or out of range."""


class InputError(MicroraptorError, ValueError):
    """An input signal is non-finite or out of its declared range."""


class AllocationError(MicroraptorError):
    """An allocation problem could not be set up (not raised for a failed solve)."""


class OrchestrationError(MicroraptorError):
    """Base class of the errors raised by the co-simulation orchestration."""


class SspError(OrchestrationError, ValueError):
    """An SSD, SSV, SSM or SSP archive is malformed, schema-invalid or inconsistent.

    The message names the file and the element (with its line where known).
    """


class SimulationError(OrchestrationError, RuntimeError):
    """A co-simulation failed: an FMI call returned an error, a value diverged, ...

    The message names the component, the FMI function or variable and the time.
    """
