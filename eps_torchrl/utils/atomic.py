"""Atomic file writes: a temporary file in the same folder, fsync, then rename into place.

A write killed half-way leaves the previous file whole and no temporary behind. The file gets
the permissions a plain ``open(path, "w")`` would give it (``mkstemp`` makes its temporary
owner-only, which left every eval.json and checkpoint unreadable to a team sharing a folder),
and a file it replaces keeps its own. A write that fails because the disk is full raises
:class:`AtomicWriteError`, one line that says so (torch's own message for it is "unexpected pos").
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

FULL_BELOW_BYTES = 1 << 20  # after a failed write, less free space than this means the disk filled


class AtomicWriteError(OSError):
    """A file could not be written (the disk is full); the previous file is as it was."""


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Calls ``write(f)`` on a temporary binary file, then atomically replaces ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = path.stat().st_mode & 0o777 if path.exists() else 0o666 & ~_umask()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        full = isinstance(err, Exception) and _disk_full(err, path.parent)
        Path(tmp).unlink(missing_ok=True)
        if full:
            message = (f"could not write {path}: no space left on the device; the previous "
                       f"{path.name} is unchanged (free some space and resume)")
            raise AtomicWriteError(errno.ENOSPC, message) from err
        raise
    return path


def _disk_full(err: BaseException, folder: Path) -> bool:
    """Whether ``err`` came from a full disk: ENOSPC anywhere in its chain, or (for libraries
    that hide the errno, as torch.save does) almost no space left where the file was going."""
    cause: BaseException | None = err
    while cause is not None:
        if getattr(cause, "errno", None) == errno.ENOSPC:
            return True
        cause = cause.__cause__ or cause.__context__
    try:
        return shutil.disk_usage(folder).free < FULL_BELOW_BYTES
    except OSError:
        return False


def _umask() -> int:
    """The process's umask (read by setting it and putting it back: the only way POSIX offers)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
