"""How results reach their file: checked before the run, written aside, renamed whole at the end.

The contract every writer of results keeps (a run's time series, a campaign's table):

- the output path is checked **before** anything runs (:func:`check_output`): not a
  folder, not a device, not one of the run's own input files, and in a folder that
  exists or can be made and that we may write in;
- a run writes into a **partial file of its own** beside the output
  (:func:`claim_partial`: ``<name>.<unique>.partial``, created exclusively), so two
  runs given one output never write into one file: each writes its own, and the last
  to end replaces the output whole (:func:`commit`, an atomic rename);
- a process that dies (a crash, SIGKILL) leaves its partial file, which says what it is
  by its name; a run that ends in any other way leaves the output and no partial file,
  and says how much of the run the output holds.
"""

from __future__ import annotations

import os
import secrets
import stat
from collections.abc import Iterable
from pathlib import Path

from orchestration.errors import OutputError


def check_output(path: str | Path, inputs: Iterable[str | Path] = ()) -> Path:
    """``path`` if results can be written there, else an error naming it and why; nothing is created.

    ``inputs`` are the run's own files (its SSD or SSP archive, FMUs, parameter files):
    the output may not be one of them.
    """
    out = Path(path)
    try:
        st = out.stat()
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(f"{out}: cannot write the results here: {exc.strerror or exc}") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise OutputError(f"{out}: the output is a folder; give a file name (.csv or .parquet)")
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(f"{out}: the output exists and is not a regular file")
    for given in inputs:
        try:
            if st is not None and os.path.samefile(out, given):
                raise OutputError(f"{out}: the output is one of the run's input files")
        except OSError:
            continue
    folder = out.parent
    while not folder.exists():  # the first folder that exists must be one we may create folders in
        if folder.is_symlink():
            raise OutputError(f"{out}: cannot write the results here: {folder} is a broken link")
        folder = folder.parent
    if not folder.is_dir():
        raise OutputError(f"{out}: cannot write the results here: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{out}: cannot write the results here: no permission to write in {folder}")
    return out


def claim_partial(output: Path) -> Path:
    """A new, empty partial file of this run's own beside ``output`` (the folder made if needed)."""
    try:
        output.parent.mkdir(parents=True, exist_ok=True)
        while True:
            name = output.with_name(f"{output.name}.{secrets.token_hex(4)}.partial")
            try:  # O_EXCL: a name no other run holds; mode 0o666 less the umask, as any new file
                os.close(os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
                return name
            except FileExistsError:
                continue
    except OSError as exc:
        raise OutputError(f"{output}: cannot write the results here: {exc.strerror or exc}") from None


def commit(partial: Path, output: Path) -> None:
    """Replace ``output`` by ``partial`` whole (one rename: a reader sees the old file or the new)."""
    try:
        partial.replace(output)
    except OSError as exc:
        raise OutputError(f"{output}: cannot put the results in place (they are in {partial}): "
                                 f"{exc.strerror or exc}") from None


def discard(partial: Path | None) -> None:
    """Remove a partial file that holds nothing worth keeping."""
    if partial is not None:
        try:
            partial.unlink()
        except FileNotFoundError:
            pass


def table_partial(table: Path) -> Path:
    """Where a campaign writes its table until it ends: ``<table>.partial`` (rewritten whole as rows come)."""
    return table.with_name(table.name + ".partial")
