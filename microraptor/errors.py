"""The project's own exception classes."""


class MicroraptorError(Exception):
    """Base class of every error raised by the core."""


class ParameterError(MicroraptorError, ValueError):
    """A parameter value is unknown, missing, non-finite or out of range."""


class InputError(MicroraptorError, ValueError):
    """An input signal is non-finite or out of its declared range."""


class AllocationError(MicroraptorError):
    """An allocation problem could not be set up (not raised for a failed solve)."""

