"""Crash-safe files: write a file whole or not at all, and make renames durable.

:func:`atomic_write` writes ``.<name>.<random>.tmp`` next to the target, flushes and
fsyncs it, renames it over the target with :func:`os.replace` (atomic on POSIX) and, when
``durable``, fsyncs the folder so that the rename survives a power cut. On any error the
temporary file is removed and the old target, if any, is left untouched. Readers never see
a partial file. Used by the weights checkpoints and by the SIL target's pty-name file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write", "fsync_dir"]


def fsync_dir(folder: str | os.PathLike[str]) -> None:
    """fsync a directory so that renames in it are durable (no-op where unsupported)."""
    flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0)
    try:
        fd = os.open(folder, flags)
    except OSError:
        return  # e.g. Windows, where directories cannot be opened
    try:
        with contextlib.suppress(OSError):  # some file systems refuse fsync on directories
            os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike[str], data: bytes, *, mode: int = 0o644,
                 durable: bool = True) -> None:
    """Replace ``path`` with ``data`` atomically (see the module doc); the folder must exist.

    Raises:
        OSError: the file could not be written; the old target is unchanged.
    """
    target = Path(path)
    folder = target.parent
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            if hasattr(os, "fchmod"):
                os.fchmod(fh.fileno(), mode)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp_name, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp_name)
        raise
    if durable:
        fsync_dir(folder)
