"""File and folder names derived from the names users give (SSD elements, variants, campaigns).

SSP lets an element be called anything (quotes, ``%``, ``/``, ``..``, any script,
hundreds of characters), so such a name never becomes part of a path as it is:
:func:`file_stem` keeps its plain ASCII letters, digits, ``-`` and ``_`` (enough to
recognise it in a listing), cut short, and adds a hash of the whole name
whenever that changed anything, so two names never meet in one folder.
"""

from __future__ import annotations

import hashlib
import re

MAX_STEM = 40


def file_stem(name: str, max_chars: int = MAX_STEM) -> str:
    """A file-name-safe stem for ``name``: the name itself when it is plain and short, else
    its plain characters (at most ``max_chars``) and an 8-character hash of the whole name.

    >>> file_stem("Plant"), file_stem("x/../../escaped"), file_stem("ä")
    ('Plant', 'x_escaped_b32831bf', 'u_33e6d73f')
    """
    plain = re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_")
    if plain == name and 0 < len(name) <= max_chars:
        return name
    digest = hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    return f"{plain[:max_chars] or 'u'}_{digest}"
