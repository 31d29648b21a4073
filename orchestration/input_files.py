"""Reading the files a user gives us, bounded: documents and zip archives (SSP and FMU).

A hostile input is one that costs more than it says: an ``.ssp`` of a few
megabytes whose FMU inflates to gigabytes (a decompression bomb), a member
whose header lies about its size, two members of one name (which of them a
tool reads is the tool's choice), an SSV that is a link to ``/dev/zero``.  So:

- a **document** (SSD, SSV, SSM, ``modelDescription.xml``) is read only from a
  regular file, and only up to :data:`MAX_DOCUMENT_BYTES`;
- an **archive** is checked from its central directory before anything is
  written: member count, total uncompressed size, compression ratio of every
  large member, duplicate names, names that would leave the extraction folder,
  links; then each member is streamed with a running byte count, so a member
  that inflates past what its header declares stops there.

The limits (:class:`ArchiveLimits`) default to 2 GiB in all, 20,000 members and
200:1 for any member over 1 MiB; ``microraptor --max-unpacked 8GiB ...`` and its
siblings raise them (:func:`archive_limits`).
"""

from __future__ import annotations

import os
import re
import stat
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from orchestration.errors import SspError

MAX_DOCUMENT_BYTES = 64 * 1024**2
"""Largest XML document read (SSD, SSV, SSM, modelDescription.xml), in bytes."""

_CHUNK = 1024**2


@dataclass(frozen=True)
class ArchiveLimits:
    """What one archive may unpack to."""

    total_bytes: int = 2 * 1024**3
    """Uncompressed size of all members together."""
    members: int = 20_000
    ratio: float = 200.0
    """Largest uncompressed : compressed ratio of a member over ``ratio_from_bytes``."""
    ratio_from_bytes: int = 1024**2


LIMIT_VARIABLES = {"total_bytes": "MICRORAPTOR_MAX_UNPACKED", "members": "MICRORAPTOR_MAX_MEMBERS",
                   "ratio": "MICRORAPTOR_MAX_RATIO"}
"""The environment variables that raise the limits; the command line's ``--max-unpacked``,
``--max-members`` and ``--max-ratio`` set them, so the processes a run starts (campaign
workers, the paper's runs) keep them."""


def archive_limits() -> ArchiveLimits:
    """The limits in force: the defaults, or what :data:`LIMIT_VARIABLES` say."""
    given: dict[str, float] = {}
    for field_name, variable in LIMIT_VARIABLES.items():
        text = os.environ.get(variable)
        if text:
            try:
                given[field_name] = parse_size(text) if field_name == "total_bytes" else float(text)
            except ValueError as exc:
                raise SspError(f"{variable}={text!r}: {exc}") from None
            if not given[field_name] >= 1:
                raise SspError(f"{variable}={text!r}: must be at least 1")
    if "members" in given:
        given["members"] = int(given["members"])
    return ArchiveLimits(**given)  # type: ignore[arg-type]


def parse_size(text: str) -> int:
    """Bytes from ``"2GiB"``, ``"500 MB"``, ``"1e9"`` (binary and decimal suffixes); ValueError otherwise."""
    m = re.fullmatch(r"\s*([0-9.eE+]+)\s*([KMGT]i?B|B)?\s*", text)
    if not m:
        raise ValueError(f"{text!r} is not a size (for example 4GiB, 500MB, 1e9)")
    scale = {None: 1, "B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "TB": 10**12,
             "KiB": 2**10, "MiB": 2**20, "GiB": 2**30, "TiB": 2**40}[m.group(2)]
    value = float(m.group(1)) * scale
    if not value >= 1:
        raise ValueError(f"{text!r}: a size must be at least one byte")
    return int(value)


def read_document(path: str | Path, what: str, limit: int = MAX_DOCUMENT_BYTES) -> bytes:
    """The bytes of the regular file ``path``, refused (naming ``what`` and the file) over ``limit``.

    ``what`` says which document it is (``"SSV"``, ``"Component 'Plant': modelDescription.xml"``).
    A folder, a device, a FIFO or a link to one is refused before a byte is read.
    """
    p = Path(path)
    try:
        with open(p, "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise SspError(f"{p}: the {what} is not a regular file")
            data = f.read(limit + 1)
    except OSError as exc:
        raise SspError(f"{p}: cannot read the {what}: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise SspError(f"{p}: the {what} is larger than {limit} bytes (the limit for a document)")
    return data


def _member_path(archive: Path, name: str) -> PurePosixPath:
    p = PurePosixPath(name.replace("\\", "/"))
    if p.is_absolute() or ".." in p.parts or re.match(r"^[A-Za-z]:", name) or "\0" in name:
        raise SspError(f"{archive}: member {name!r} escapes the archive folder")
    return p


def check_members(zf: zipfile.ZipFile, archive: Path, limits: ArchiveLimits | None = None) -> None:
    """Refuse the archive from its central directory alone, before anything is unpacked.

    Too many members, too large in all, a large member compressed beyond the ratio, two
    members of one name, a name that leaves the archive's folder, a link.  The message
    names the archive, the member where there is one, and the limit.
    """
    lim = limits or archive_limits()
    infos = zf.infolist()
    if len(infos) > lim.members:
        raise SspError(f"{archive}: {len(infos)} members; the limit is {lim.members} "
                       f"(microraptor --max-members raises it)")
    seen: set[str] = set()
    total = 0
    for info in infos:
        p = _member_path(archive, info.filename)
        key = str(p).rstrip("/")
        if key in seen:
            raise SspError(f"{archive}: two members named {info.filename!r}")
        seen.add(key)
        if stat.S_ISLNK(info.external_attr >> 16):
            raise SspError(f"{archive}: member {info.filename!r} is a symbolic link")
        total += info.file_size
        if total > lim.total_bytes:
            raise SspError(f"{archive}: unpacks to more than {lim.total_bytes} bytes, the limit "
                           f"(microraptor --max-unpacked raises it)")
        if info.file_size > lim.ratio_from_bytes and info.file_size > lim.ratio * max(info.compress_size, 1):
            raise SspError(f"{archive}: member {info.filename!r} unpacks to {info.file_size} bytes from "
                           f"{info.compress_size}, a ratio over {lim.ratio:g}:1, the limit "
                           f"(microraptor --max-ratio raises it)")


@contextmanager
def open_archive(path: str | Path, what: str = "archive") -> Iterator[zipfile.ZipFile]:
    """The zip archive at ``path``, its central directory checked (:func:`check_members`)."""
    p = Path(path)
    try:
        zf = zipfile.ZipFile(p)
    except (OSError, zipfile.BadZipFile) as exc:
        raise SspError(f"{p} is not an {what} (not a zip archive: {exc})") from None
    with zf:
        check_members(zf, p)
        yield zf


def _copy(zf: zipfile.ZipFile, info: zipfile.ZipInfo, target: Path, archive: Path) -> None:
    """Stream one member to ``target`` with a running count that stops at its declared size.

    The declared sizes were checked against the archive's limit (:func:`check_members`), so
    a member held to its own declared size keeps the whole archive within the limit too.
    """
    written = 0
    try:
        with zf.open(info) as src, open(target, "xb") as out:
            while chunk := src.read(_CHUNK):
                written += len(chunk)
                if written > info.file_size:
                    raise SspError(f"{archive}: member {info.filename!r} unpacks to more than the "
                                   f"{info.file_size} bytes its header declares")
                out.write(chunk)
    except (zipfile.BadZipFile, EOFError, zlib.error) as exc:
        raise SspError(f"{archive}: member {info.filename!r} is corrupt: {exc}") from None


def read_member(zf: zipfile.ZipFile, name: str, archive: Path, limit: int = MAX_DOCUMENT_BYTES) -> bytes:
    """The bytes of member ``name``, read with a running count up to ``limit``."""
    info = zf.getinfo(name)
    if info.file_size > limit:
        raise SspError(f"{archive}: {name} is larger than {limit} bytes (the limit for a document)")
    try:
        with zf.open(info) as src:
            data = src.read(limit + 1)
    except (zipfile.BadZipFile, EOFError, zlib.error) as exc:
        raise SspError(f"{archive}: member {name!r} is corrupt: {exc}") from None
    if len(data) > limit:
        raise SspError(f"{archive}: {name} is larger than {limit} bytes (the limit for a document)")
    return data


def extract_archive(path: str | Path, dest: str | Path, what: str = "archive") -> Path:
    """Unpack the archive at ``path`` into the folder ``dest`` within the limits; returns ``dest``.

    Every member lands inside ``dest`` (checked after resolving the path) as a new file: a
    member can neither leave the folder nor write through a link an earlier one made.
    """
    archive, root = Path(path), Path(dest)
    root.mkdir(parents=True, exist_ok=True)
    resolved = root.resolve()
    with open_archive(archive, what) as zf:
        for info in zf.infolist():
            target = (resolved / _member_path(archive, info.filename)).resolve()
            if target != resolved and resolved not in target.parents:
                raise SspError(f"{archive}: member {info.filename!r} escapes the archive folder")
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                _copy(zf, info, target, archive)
            except OSError as exc:
                raise SspError(f"{archive}: cannot unpack {info.filename!r} into {root}: "
                               f"{exc.strerror or exc}") from None
    return root
