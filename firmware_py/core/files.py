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
import stat
import tempfile
from pathlib import Path

__all__ = ["FileRefused", "atomic_write", "fsync_dir", "read_bounded"]


class FileRefused(OSError):
    """A path that is not a regular file, or one larger than allowed."""


def read_bounded(path: str | os.PathLike[str], limit: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them.

    Opened without blocking (a FIFO or a device is refused, never waited on or read
    forever) and checked before a byte is read; a file that grows past ``limit`` while
    being read is refused too.

    Raises:
        FileRefused: not a regular file, or larger than ``limit`` bytes.
        OSError: it cannot be opened or read (ValueError for a NUL byte in the path is
            turned into FileRefused too).
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except ValueError as exc:  # embedded NUL
        raise FileRefused(f"{os.fspath(path)!r}: invalid path: {exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FileRefused(f"{os.fspath(path)}: not a regular file (a FIFO, device or "
                              "folder)")
        if st.st_size > limit:
            raise FileRefused(f"{os.fspath(path)}: {st.st_size} bytes; at most {limit}")
        chunks, size = [], 0
        while chunk := os.read(fd, 65536):
            size += len(chunk)
            if size > limit:
                raise FileRefused(f"{os.fspath(path)}: larger than {limit} bytes")
            chunks.append(chunk)
        return b"".join(chunks)
    finally:
        os.close(fd)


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
