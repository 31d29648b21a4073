"""SIGINT and SIGTERM during a run: noted, and acted on at the next communication point.

A signal's default action would strike wherever the main thread is, and while a step
runs that is inside an FMU: pythonfmu's Python code turns a ``KeyboardInterrupt`` into a
step failure or swallows it, and no exception may cross the FMI boundary anyway.  So
while a run is under :func:`held`, the handlers only note the signal; the master
checks the note at every communication point (:attr:`Signals.received`), stops there,
terminates and frees every FMU, and the run ends as interrupted, with what it recorded.
A second signal of the same kind while one is pending takes the default action (a run
that no longer reaches a communication point can still be stopped).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

from .errors import SimulationError

HELD = (signal.SIGINT, signal.SIGTERM)


class Interrupted(SimulationError):
    """The run was stopped by a signal at a communication point."""

    def __init__(self, signum: int, time: float) -> None:
        self.signum = signum
        self.time = time
        super().__init__(f"interrupted by {signal.Signals(signum).name} at t = {time:.9g} s")

    @property
    def exit_status(self) -> int:
        """128 + the signal number, as a shell reports a process the signal ended (130, 143)."""
        return 128 + self.signum


class Signals:
    """The first SIGINT or SIGTERM received while held (None: none)."""

    def __init__(self) -> None:
        self.received: int | None = None


_held: Signals | None = None


@contextlib.contextmanager
def held() -> Iterator[Signals]:
    """Note SIGINT and SIGTERM instead of acting on them, inside the block (main thread only).

    A block inside another shares its note (a command holds them from its start, the run
    it makes holds them again: a signal during the loading stops the run at its first
    communication point).  Outside the main thread (signals are delivered to it alone)
    nothing is installed and ``received`` stays None.
    """
    global _held
    if threading.current_thread() is not threading.main_thread():
        yield Signals()
        return
    if _held is not None:
        yield _held
        return
    state = _held = Signals()

    def note(signum: int, frame: FrameType | None) -> None:
        if state.received == signum:  # asked twice: the default action after all
            signal.signal(signum, signal.SIG_DFL)
            signal.raise_signal(signum)
        state.received = state.received or signum

    previous = {s: signal.signal(s, note) for s in HELD}
    try:
        yield state
    finally:
        _held = None
        for s, h in previous.items():
            signal.signal(s, h)
