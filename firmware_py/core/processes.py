"""Child processes that die with their parent, even when the parent is SIGKILLed.

:func:`die_with_parent` is a ``preexec_fn`` for :class:`subprocess.Popen`: in the child,
before it runs the program, it asks the kernel (``prctl(PR_SET_PDEATHSIG)``, Linux) to send
it SIGTERM when the parent dies, and exits at once if the parent is already gone. Used for
the python-can-remote bus server, the SIL target and every child ``rbfbot sil`` starts, so
that a killed parent leaves nothing running. Elsewhere than Linux it does nothing.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from collections.abc import Callable

__all__ = ["die_with_parent", "tie_to_parent"]

_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> Callable[[], None] | None:
    """A ``preexec_fn`` that ties the child's life to this process (None off Linux)."""
    if not sys.platform.startswith("linux"):
        return None
    parent = os.getpid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):
        return None

    def preexec() -> None:
        _arm(prctl, parent, sig)

    return preexec


def _arm(prctl: Callable[..., int], parent_pid: int, sig: int) -> None:
    prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before the prctl took effect
        os._exit(1)


def tie_to_parent(parent_pid: int, sig: int = signal.SIGTERM) -> None:
    """Called in a child that this process did not exec (a multiprocessing worker): the
    same as :func:`die_with_parent`'s preexec, for the parent ``parent_pid``."""
    if not sys.platform.startswith("linux"):
        return
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return
    _arm(prctl, parent_pid, sig)
