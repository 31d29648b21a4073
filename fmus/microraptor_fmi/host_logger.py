"""A direct line to the host's ``fmi2CallbackLogger``, for the messages pythonfmu 0.7.0 drops.

pythonfmu 0.7.0 passes a message to the host only when the host instantiated with
``loggingOn`` (FMI 2.0 makes that switch about debug logging; errors and warnings are
to reach the host whatever it is, as Reference-FMUs do), and drops every message
queued by a call that raises.  So an FMU instantiated by ``fmpy simulate`` without
``--debug-logging``, or one whose initialisation fails, would never say why.

pythonfmu hands the slave the address of its C++ logger object (``logger``
keyword).  Its layout in the 0.7.0 binary that every one of our FMUs bundles is: the
virtual table, ``bool debugLogging_`` at byte 8, ``std::string instanceName_`` at 16
(data pointer, then length), the category vector, and at 72 the host's
``fmi2CallbackFunctions*``, whose first field is the logger and whose fifth is the
component environment.  The line is opened only when the object reads back as that
layout (the instance name where it must be, non-null pointers); otherwise, for a
binary of another layout, those messages go to ``stderr``.
"""

from __future__ import annotations

import ctypes
import sys

_LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                           ctypes.c_char_p)
_DEBUG_ON, _NAME, _CALLBACKS = 8, 16, 72  # byte offsets in pythonfmu 0.7.0's Fmi2Logger
_ENVIRONMENT = 4 * ctypes.sizeof(ctypes.c_void_p)  # fmi2CallbackFunctions.componentEnvironment


class HostLogger:
    """Sends a message to the host's logger directly; ``open`` is False where that cannot be done."""

    def __init__(self, address: int | None, instance_name: str) -> None:
        self.name = instance_name.encode("utf-8", "replace")
        self.open = False
        self._to_stderr = bool(address)  # a host whose logger we cannot reach (an in-process slave has none)
        if not address or sys.platform == "win32" or ctypes.sizeof(ctypes.c_void_p) != 8:
            return
        self._address = int(address)
        name_ptr, name_len = (ctypes.c_uint64 * 2).from_address(self._address + _NAME)
        if name_len != len(self.name) or not name_ptr or ctypes.string_at(name_ptr, name_len) != self.name:
            return
        callbacks = ctypes.c_void_p.from_address(self._address + _CALLBACKS).value
        fn = ctypes.c_void_p.from_address(callbacks).value if callbacks else None
        if not fn:
            return
        self._env = ctypes.c_void_p.from_address(callbacks + _ENVIRONMENT).value
        self._fn = _LOGGER(fn)
        self.open = True

    def host_logging_on(self) -> bool:
        """Whether pythonfmu passes queued messages on (the host's ``loggingOn``)."""
        return bool(self.open and ctypes.c_bool.from_address(self._address + _DEBUG_ON).value)

    def send(self, status: int, category: str, text: str) -> None:
        """``text`` to the host now (``%`` already escaped: the host expands it as a format)."""
        if self.open:
            self._fn(self._env, self.name, int(status), category.encode(), text.encode("utf-8", "replace"))
        elif self._to_stderr:
            try:
                print(text.replace("%%", "%"), file=sys.stderr, flush=True)
            except Exception:  # no usable stderr in some hosts
                pass
