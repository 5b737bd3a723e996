"""The runtime folder of one user's rbfbot processes, and the bus they announce there.

``$XDG_RUNTIME_DIR/rbfbot`` (or ``/tmp/rbfbot-<uid>``) holds the daemon's sockets and
``bus-channel``: ``rbfbot sim --start-bus-server`` hosts its CAN bus on a free port and
writes the URL there, and a bus file with ``channel: auto`` reads it, so no fixed port is
shared with other work on the machine.
"""

from __future__ import annotations

import os
from pathlib import Path

from firmware_py.core.files import atomic_write

__all__ = ["AUTO", "announce_channel", "announced_channel", "channel_file", "runtime_dir"]

#: The channel value that means "the announced one".
AUTO = "auto"


def runtime_dir() -> Path:
    """``$XDG_RUNTIME_DIR/rbfbot`` or ``/tmp/rbfbot-<uid>``."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime:
        return Path(runtime) / "rbfbot"
    return Path("/tmp") / f"rbfbot-{os.getuid()}"


def channel_file() -> Path:
    return runtime_dir() / "bus-channel"


def announce_channel(url: str) -> Path:
    """Write ``url`` as the announced bus (mode 0600, atomically); returns the file."""
    folder = runtime_dir()
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    path = channel_file()
    atomic_write(path, (url + "\n").encode(), mode=0o600, durable=False)
    return path


def announced_channel() -> str | None:
    """The announced bus URL, or None when nothing announced one."""
    try:
        text = channel_file().read_text(encoding="utf-8").strip()
    except OSError:
        return None
    return text or None


def withdraw_channel(url: str) -> None:
    """Remove the announcement if it is still ``url`` (another server may have replaced it)."""
    if announced_channel() == url:
        try:
            channel_file().unlink()
        except OSError:
            pass
