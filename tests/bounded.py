"""The command line in a child process with its memory, file sizes and time bounded by the harness.

A hostile input is refused when the tool says so in one line *and* spends little
doing it; a test asserts the second by the limits it runs under, not by timing
itself: ``RLIMIT_AS`` (address space), ``RLIMIT_FSIZE`` (the largest file it may
write; CPython ignores SIGXFSZ, so a write past it fails with EFBIG) and a
timeout.  ``TMPDIR`` points into the test's own folder, so what the run leaves
behind there can be counted.
"""

from __future__ import annotations

import resource
import subprocess
import sys
import warnings
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from fmu_driver import fresh_env

MiB, GiB = 1024**2, 1024**3


@dataclass(frozen=True)
class Bounds:
    memory: int = 2 * GiB
    """Address space of the process (bytes)."""
    file_size: int = 64 * MiB
    """Largest file it may write (bytes)."""
    seconds: float = 300.0

    def apply(self) -> None:
        """In the child, before it starts: the limits on memory and file size."""
        resource.setrlimit(resource.RLIMIT_AS, (self.memory, self.memory))
        resource.setrlimit(resource.RLIMIT_FSIZE, (self.file_size, self.file_size))


def cli(args: Sequence[str], cwd: Path, bounds: Bounds = Bounds(), env: dict[str, str] | None = None,
        tmpdir: Path | None = None) -> subprocess.CompletedProcess[str]:
    """``microraptor ARGS`` under ``bounds``; ``TMPDIR`` is ``tmpdir`` (default ``cwd/tmp``, made)."""
    tmp = tmpdir or cwd / "tmp"
    tmp.mkdir(parents=True, exist_ok=True)
    child_env = {**fresh_env(), "TMPDIR": str(tmp), **(env or {})}

    return subprocess.run([sys.executable, "-m", "orchestration.cli", *args], cwd=cwd, env=child_env,
                          capture_output=True, text=True, timeout=bounds.seconds, preexec_fn=bounds.apply)


def python(code: str, cwd: Path, bounds: Bounds = Bounds()) -> subprocess.CompletedProcess[str]:
    """``python -c CODE`` under ``bounds``."""
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=fresh_env(), capture_output=True,
                          text=True, timeout=bounds.seconds, preexec_fn=bounds.apply)


def files_under(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.is_file() or p.is_symlink()] if folder.exists() else []


def declare_size(archive: Path, member: str, size: int) -> None:
    """Make ``archive`` lie: its local and central headers say ``member`` unpacks to ``size`` bytes."""
    data = bytearray(archive.read_bytes())
    name = member.encode()
    for signature, name_len_at, name_at, size_at in ((b"PK\x01\x02", 28, 46, 24), (b"PK\x03\x04", 26, 30, 22)):
        i = data.find(signature)
        while i >= 0:
            n = int.from_bytes(data[i + name_len_at:i + name_len_at + 2], "little")
            if data[i + name_at:i + name_at + n] == name:
                data[i + size_at:i + size_at + 4] = size.to_bytes(4, "little")
            i = data.find(signature, i + 4)
    archive.write_bytes(bytes(data))


def rezip(source: Path, target: Path, replace: dict[str, bytes] | None = None,
          add: Sequence[tuple[str, bytes]] = (), compress: int = zipfile.ZIP_DEFLATED) -> Path:
    """A copy of the zip ``source`` with members replaced and added (``add`` may repeat a name)."""
    replace = replace or {}
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w", compress) as out:
        for info in src.infolist():
            data = replace.get(info.filename, src.read(info))
            kind = zipfile.ZIP_STORED if info.filename.endswith(".fmu") else compress
            out.writestr(info.filename, data, compress_type=kind)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a duplicate name is the point of some archives here
            for name, data in add:
                out.writestr(name, data)
    return target


def one_error_line(proc: subprocess.CompletedProcess[str]) -> str:
    """The one ``microraptor: error:`` line of a run that failed with status 1 (and no traceback)."""
    assert proc.returncode == 1, (proc.returncode, proc.stderr[-3000:])
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("microraptor: error: "), proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr
    return lines[0]


