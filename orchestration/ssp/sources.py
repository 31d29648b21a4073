"""Where an SSD and the files it names are: folders, ``.ssd`` files and archives, relative URIs, search folders."""

from __future__ import annotations

import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

from orchestration.errors import SspError

from ..input_files import extract_archive
from .records import DEFAULT_SSD_NAME, Location


# --------------------------------------------------------------------------- input
def _find_ssd(folder: Path) -> Path:
    default = folder / DEFAULT_SSD_NAME
    if default.is_file():
        return default
    found = sorted(folder.glob("*.ssd"))
    if len(found) == 1:
        return found[0]
    if not found:
        raise SspError(f"{folder}: no .ssd file in this folder")
    names = ", ".join(f.name for f in found)
    raise SspError(f"{folder}: several .ssd files ({names}); name one")


def resolve_input(path: str | Path, extract_dir: str | Path | None = None) -> tuple[Path, Any, bool]:
    """Find the SSD for a directory, ``.ssd`` file or ``.ssp`` archive.

    Returns ``(ssd_path, keepalive, from_archive)``; ``keepalive`` owns a
    temporary extraction folder (if any) and must live as long as the files are used.
    """
    p = Path(path)
    if not p.exists():
        raise SspError(f"{p}: no such file or folder")
    if p.is_dir():
        return _find_ssd(p), None, False
    if p.suffix.lower() == ".ssd":
        return p, None, False
    if p.suffix.lower() == ".ssp" or zipfile.is_zipfile(p):
        keep: Any = None
        if extract_dir is None:
            keep = tempfile.TemporaryDirectory(prefix="ssp_")
            dest = Path(keep.name)
        else:
            dest = Path(extract_dir)
            dest.mkdir(parents=True, exist_ok=True)
        extract_archive(p, dest, "SSP")
        ssd = dest / DEFAULT_SSD_NAME
        if not ssd.is_file():
            raise SspError(f"{p}: archive has no {DEFAULT_SSD_NAME} at its root")
        return ssd, keep, True
    raise SspError(f"{p}: not an SSD folder, .ssd file or .ssp archive")


def _resolve_uri(uri: str, base: Path, root: Path | None, where: Location, what: str) -> Path:
    parsed = urlparse(uri)
    if parsed.scheme in ("", "file"):
        rel = unquote(parsed.path)
    else:
        raise SspError(f"{where}: {what} {uri!r}: only relative or file: URIs are supported (no network)")
    p = Path(rel) if Path(rel).is_absolute() else base / rel
    if root is not None:
        rp, rr = p.resolve(), root.resolve()
        if rp != rr and rr not in rp.parents:
            raise SspError(f"{where}: {what} {uri!r} points outside the SSP archive")
    return p


def _look_up(p: Path, search_dirs: Sequence[Path]) -> Path:
    """``p`` if it exists, else the first file of that name in ``search_dirs``, else ``p``."""
    if not search_dirs or p.exists():
        return p
    for d in search_dirs:
        cand = Path(d) / p.name
        if cand.exists():
            return cand
    return p
