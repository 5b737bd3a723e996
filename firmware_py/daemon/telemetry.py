"""Telemetry of the control daemon: JSON-line status snapshots on a Unix stream socket.

The daemon builds a snapshot (a plain dict: state, rate, jitter, overruns, drive states,
pose and reference, errors, torques, weight norm, RMS error trend, checkpoint age, bus
statistics; see :mod:`firmware_py.daemon.snapshot`) at
``telemetry_rate_hz`` and :class:`TelemetryPublisher` sends it to every attached reader as
one JSON line (UTF-8, ``\\n``-terminated; non-finite numbers become ``null``).

Any number of readers attach and leave when they like; a new reader gets the latest
snapshot at once. The loop never blocks on a reader: sockets are non-blocking, and a reader
whose socket buffer is full - it stopped reading - is dropped and counted
(``dropped_slow``). A reader that went away is removed (``left``). The socket is created
with mode 0600 (or 0660 and the configured group); nothing listens on a network address.

This module also holds the Unix-socket helpers shared with the command socket and
:class:`TelemetryReader`, the client used by ``rbfbot monitor``.
"""

from __future__ import annotations

import contextlib
import errno
import grp
import json
import logging
import os
import socket
import stat
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from firmware_py.core.jsonable import jsonable

__all__ = ["TelemetryPublisher", "TelemetryReader", "bind_unix_listener", "encode_line",
           "jsonable", "remove_socket_file"]

log = logging.getLogger("rbfbot.telemetry")

_SEND_FLAGS = getattr(socket, "MSG_NOSIGNAL", 0) | getattr(socket, "MSG_DONTWAIT", 0)


# --------------------------------------------------------------------------- helpers


def encode_line(snapshot: dict[str, Any]) -> bytes:
    """One snapshot as a compact JSON line (bytes, ending in ``\\n``). Plain data goes
    straight to ``json``; only a snapshot holding non-finite floats or numpy values takes
    the slower :func:`jsonable` pass."""
    try:
        text = json.dumps(snapshot, separators=(",", ":"), allow_nan=False)
    except (ValueError, TypeError):
        text = json.dumps(jsonable(snapshot), separators=(",", ":"), allow_nan=False)
    return (text + "\n").encode("utf-8")


def _is_socket(path: Path) -> bool:
    try:
        return stat.S_ISSOCK(os.lstat(path).st_mode)
    except FileNotFoundError:
        return False


def remove_socket_file(path: Path) -> None:
    """Unlink ``path`` if it is a socket file (never anything else)."""
    if _is_socket(path):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)


def group_id(group: str) -> int:
    """The gid of group ``group`` (a name, or a number); ValueError if there is none."""
    try:
        return grp.getgrnam(group).gr_gid
    except KeyError:
        if group.isdigit():
            return int(group)
        raise ValueError(f"no such group {group!r}") from None


def _check_parent(parent: Path) -> None:
    """Refuse a socket folder someone else controls: owned by another user (not root), or
    writable by others without the sticky bit."""
    st = os.stat(parent)
    if st.st_uid not in (os.getuid(), 0):
        raise PermissionError(errno.EPERM, f"socket folder {parent} belongs to uid "
                                           f"{st.st_uid}, not to this user")
    if st.st_mode & stat.S_IWOTH and not st.st_mode & stat.S_ISVTX:
        raise PermissionError(errno.EPERM, f"socket folder {parent} is writable by anyone")


def bind_unix_listener(path: Path, group: str = "", backlog: int = 16) -> socket.socket:
    """A non-blocking listening Unix stream socket at ``path``, mode 0600 (0660 + chgrp
    when ``group`` is given).

    The parent folder is created (mode 0700, or 0750 with the group) if missing; an
    existing one must belong to this user or root and not be writable by others (unless
    sticky, like /tmp). A stale
    socket file left by a dead process is replaced; a live one (something accepts a
    connection on it) is an error, as is a non-socket file at ``path``.

    Raises:
        OSError: the socket cannot be created (for example another daemon is running).
        ValueError: the group does not exist.
    """
    path = Path(path)
    gid = group_id(group) if group else -1
    parent = path.parent
    if not parent.exists():
        parent.mkdir(parents=True, mode=0o700, exist_ok=True)
        if gid >= 0:
            os.chown(parent, -1, gid)
            os.chmod(parent, 0o750)
    else:
        _check_parent(parent)
    if os.path.lexists(path):
        if not _is_socket(path):
            raise OSError(errno.EEXIST, f"{path} exists and is not a socket")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.settimeout(0.2)
            probe.connect(str(path))
        except OSError:
            remove_socket_file(path)  # stale: nobody listens
        else:
            raise OSError(errno.EADDRINUSE, f"{path} is in use by a running process")
        finally:
            probe.close()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    old_umask = os.umask(0o177)  # the socket file is born 0600: no window with wider mode
    try:
        sock.bind(str(path))
    except BaseException:
        sock.close()
        raise
    finally:
        os.umask(old_umask)
    try:
        if gid >= 0:
            os.chown(path, -1, gid)
            os.chmod(path, 0o660)
        else:
            os.chmod(path, 0o600)
        sock.listen(backlog)
        sock.setblocking(False)
    except BaseException:
        sock.close()
        remove_socket_file(path)
        raise
    return sock


# --------------------------------------------------------------------------- publisher


class _Reader:
    __slots__ = ("sock", "pending")

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.pending = b""


class TelemetryPublisher:
    """Publishes snapshot lines to any number of readers without ever blocking.

    Args:
        path: socket path.
        group: optional group for mode 0660.
        max_readers: further readers are refused (closed at once, counted).
        sndbuf_bytes: SO_SNDBUF of each reader's socket (None = system default); the
            smaller, the sooner a stalled reader is dropped.

    Attributes (counters): ``attached``, ``left``, ``dropped_slow``, ``refused``,
    ``published`` (snapshots), ``lines_sent``.
    """

    def __init__(self, path: Path | str, group: str = "", max_readers: int = 16,
                 sndbuf_bytes: int | None = None) -> None:
        self.path = Path(path)
        self.group = group
        self.max_readers = max_readers
        self.sndbuf_bytes = sndbuf_bytes
        self._listener: socket.socket | None = None
        self._readers: list[_Reader] = []
        self._last = b""
        self.attached = 0
        self.left = 0
        self.dropped_slow = 0
        self.refused = 0
        self.published = 0
        self.lines_sent = 0

    @property
    def readers(self) -> int:
        """Readers attached now."""
        return len(self._readers)

    def stats(self) -> dict[str, int]:
        return {"readers": self.readers, "attached": self.attached, "left": self.left,
                "dropped_slow": self.dropped_slow, "refused": self.refused,
                "published": self.published}

    def open(self) -> None:
        """Create the listening socket (see :func:`bind_unix_listener`)."""
        if self._listener is None:
            self._listener = bind_unix_listener(self.path, self.group)
            log.info("telemetry on %s", self.path)

    def close(self) -> None:
        """Close every reader and the listener, and remove the socket file."""
        for r in self._readers:
            with contextlib.suppress(OSError):
                r.sock.close()
        self._readers.clear()
        if self._listener is not None:
            with contextlib.suppress(OSError):
                self._listener.close()
            self._listener = None
            remove_socket_file(self.path)

    def __enter__(self) -> TelemetryPublisher:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def accept(self) -> int:
        """Take every pending connection (non-blocking); returns how many attached."""
        if self._listener is None:
            return 0
        n = 0
        while True:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return n
            except OSError as exc:
                log.warning("telemetry accept failed: %s", exc)
                return n
            if len(self._readers) >= self.max_readers:
                self.refused += 1
                sock.close()
                continue
            sock.setblocking(False)
            if self.sndbuf_bytes:
                with contextlib.suppress(OSError):
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.sndbuf_bytes)
            reader = _Reader(sock)
            self._readers.append(reader)
            self.attached += 1
            n += 1
            if self._last:
                reader.pending = self._last
                self._flush(reader)

    def _flush(self, r: _Reader) -> bool:
        """Send what ``r`` has pending; False when the reader is gone (and removed)."""
        try:
            sent = r.sock.send(r.pending, _SEND_FLAGS)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError:  # EPIPE, ECONNRESET: the reader left
            self._remove(r)
            self.left += 1
            return False
        r.pending = r.pending[sent:]
        return True

    def _remove(self, r: _Reader) -> None:
        with contextlib.suppress(ValueError):
            self._readers.remove(r)
        with contextlib.suppress(OSError):
            r.sock.close()

    def publish(self, snapshot: dict[str, Any] | bytes) -> int:
        """Send one snapshot (a dict, or an already encoded line) to every reader.

        A reader still holding part of the previous line (its buffer was full) gets that
        remainder first; if even that does not go out, the reader is stalled and dropped.
        Returns the number of readers the line was handed to completely.
        """
        self.accept()
        line = snapshot if isinstance(snapshot, bytes) else encode_line(snapshot)
        self._last = line
        self.published += 1
        done = 0
        for r in list(self._readers):
            if r.pending:
                if not self._flush(r):
                    continue
                if r.pending:
                    self._remove(r)
                    self.dropped_slow += 1
                    log.warning("telemetry reader dropped: not reading (buffer full)")
                    continue
            r.pending = line
            if not self._flush(r):
                continue
            if not r.pending:
                done += 1
                self.lines_sent += 1
        return done


# --------------------------------------------------------------------------- reader


class TelemetryReader:
    """Client side: connect to the telemetry socket and read snapshots (dicts).

    Raises ``OSError`` (``FileNotFoundError``, ``ConnectionRefusedError``) from
    :meth:`connect` when no daemon is there.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self._sock: socket.socket | None = None
        self._buf = b""

    def connect(self, timeout_s: float = 1.0) -> None:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(timeout_s)
        try:
            sock.connect(str(self.path))
        except BaseException:
            sock.close()
            raise
        self._sock = sock
        self._buf = b""

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def close(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None

    def __enter__(self) -> TelemetryReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def read(self, timeout_s: float) -> dict[str, Any] | None:
        """The next snapshot, or None when none arrived within ``timeout_s``.

        Raises:
            ConnectionError: the daemon closed the connection.
        """
        if self._sock is None:
            raise ConnectionError("not connected")
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0.0:
                return None
            self._sock.settimeout(left)
            try:
                chunk = self._sock.recv(65536)
            except TimeoutError:
                return None
            if not chunk:
                self.close()
                raise ConnectionError("the daemon closed the telemetry connection")
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        doc = json.loads(line.decode("utf-8"))
        if not isinstance(doc, dict):
            raise ValueError("telemetry line is not a JSON object")
        return doc

    def latest(self, timeout_s: float) -> dict[str, Any] | None:
        """Read what is buffered and return the newest complete snapshot (or wait for one)."""
        newest = self.read(timeout_s)
        if newest is None:
            return None
        while b"\n" in self._buf:
            nxt = self.read(0.0)
            if nxt is None:
                break
            newest = nxt
        return newest

    def __iter__(self) -> Iterator[dict[str, Any]]:
        while True:
            snap = self.read(3600.0)
            if snap is not None:
                yield snap
