"""Helpers shared by the test rigs (the HAL fake drives, the SIL daemon rig).

Only protocol-neutral pieces live here: the leak check every HAL test runs (no thread and no
child process may outlive a test) and the shutdown of a fake drive's thread. The fake drives
and rigs themselves stay in their test modules because they speak different protocols.

The test modules import from here directly (``from rig_common import ...``); to get the
leak check they import the :func:`no_leftovers` fixture, which is autouse, into their module
namespace.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator

import pytest

__all__ = ["live_children", "no_leftovers", "stop_thread"]


def live_children() -> set[int]:
    """Pids of this process's live children (Linux /proc)."""
    out: set[int] = set()
    for task in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{task}/children") as f:
                out |= {int(x) for x in f.read().split()}
        except FileNotFoundError:
            pass
    return out


@pytest.fixture(autouse=True)
def no_leftovers() -> Iterator[None]:
    """Every test must end with no extra thread and no child process."""
    threads, children = set(threading.enumerate()), live_children()
    yield
    assert set(threading.enumerate()) <= threads
    assert live_children() <= children


def stop_thread(stop: threading.Event, thread: threading.Thread,
                timeout_s: float = 5.0) -> None:
    """Set ``stop``, join ``thread`` (if it was started) and assert that it has ended."""
    stop.set()
    if thread.is_alive():
        thread.join(timeout_s)
    assert not thread.is_alive()
