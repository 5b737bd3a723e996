"""Optional real-time set-up of the daemon process, each step degrading to a warning.

* :func:`set_fifo` - ``os.sched_setscheduler(0, SCHED_FIFO, priority)``;
* :func:`set_affinity` - ``os.sched_setaffinity(0, cpus)``;
* :func:`lock_memory` - ``mlockall(MCL_CURRENT | MCL_FUTURE)`` through ctypes;
* :func:`freeze_gc` - after start-up, ``gc.collect()``, ``gc.freeze()`` (everything alive
  now is moved to a permanent generation the collector never scans) and ``gc.disable()``;
  :meth:`GcInSlack.collect_in_slack` then runs ``gc.collect(0)`` only in a cycle's slack.

Every step logs what it did on the ``rbfbot.realtime`` logger; a step the system refuses
(no permission, not Linux, no libc) is logged as a warning and skipped - the daemon runs
on, without that guarantee. :func:`apply_realtime` runs the steps chosen in the config and
returns what happened.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

from firmware_py.daemon.daemon_config import RealtimeOptions

__all__ = ["GcInSlack", "RealtimeReport", "apply_realtime", "collect_in_slack", "freeze_gc",
           "lock_memory", "set_affinity", "set_fifo", "unfreeze_gc"]

log = logging.getLogger("rbfbot.realtime")

#: From <sys/mman.h> (Linux).
MCL_CURRENT = 1
MCL_FUTURE = 2


@dataclass
class RealtimeReport:
    """Outcome of :func:`apply_realtime`: ``applied`` and ``refused`` step descriptions."""

    applied: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, list[str]]:
        return {"applied": list(self.applied), "refused": list(self.refused)}


def set_fifo(priority: int) -> str | None:
    """SCHED_FIFO at ``priority`` (1..99) for this process; None when done, else why not."""
    policy = getattr(os, "SCHED_FIFO", None)
    setter = getattr(os, "sched_setscheduler", None)
    if policy is None or setter is None:
        return "SCHED_FIFO is not available on this platform"
    try:
        setter(0, policy, os.sched_param(priority))
    except (OSError, ValueError) as exc:
        return f"sched_setscheduler(SCHED_FIFO, {priority}) refused: {exc}"
    return None


def set_affinity(cpus: Sequence[int]) -> str | None:
    """Pin this process to ``cpus``; None when done, else why not."""
    setter = getattr(os, "sched_setaffinity", None)
    if setter is None:
        return "sched_setaffinity is not available on this platform"
    try:
        setter(0, set(cpus))
    except (OSError, ValueError) as exc:
        return f"sched_setaffinity({sorted(cpus)}) refused: {exc}"
    return None


def lock_memory() -> str | None:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``; None when done, else why not."""
    name = ctypes.util.find_library("c")
    if name is None:
        return "libc not found; cannot mlockall"
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        fn = libc.mlockall
    except (OSError, AttributeError) as exc:
        return f"mlockall not available: {exc}"
    fn.argtypes = [ctypes.c_int]
    fn.restype = ctypes.c_int
    if fn(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return f"mlockall refused: {os.strerror(err)} (errno {err})"
    return None


def freeze_gc() -> None:
    """Collect everything once, freeze the survivors and disable automatic collection."""
    gc.collect()
    gc.freeze()
    gc.disable()


def unfreeze_gc() -> None:
    """Undo :func:`freeze_gc` (at shutdown, and for tests)."""
    gc.unfreeze()
    gc.enable()


def collect_in_slack(slack_s: float, budget_s: float) -> bool:
    """``gc.collect(0)`` if the cycle's slack (s) is at least ``budget_s`` (s); True if run."""
    if slack_s < budget_s:
        return False
    gc.collect(0)
    return True


class GcInSlack:
    """Young-generation collections only when a cycle has at least ``budget_s`` of slack.

    Attributes:
        collections: ``gc.collect(0)`` calls made.
        skipped: calls that found too little slack.
    """

    __slots__ = ("budget_s", "enabled", "collections", "skipped")

    def __init__(self, budget_s: float, enabled: bool = True) -> None:
        self.budget_s = budget_s
        self.enabled = enabled
        self.collections = 0
        self.skipped = 0

    def collect_in_slack(self, slack_s: float) -> bool:
        """Run ``gc.collect(0)`` if enabled and ``slack_s`` >= the budget; True if it ran."""
        if not self.enabled:
            return False
        if not collect_in_slack(slack_s, self.budget_s):
            self.skipped += 1
            return False
        self.collections += 1
        return True


def apply_realtime(opts: RealtimeOptions) -> RealtimeReport:
    """Apply the scheduling, affinity and memory-locking steps chosen in ``opts``.

    (The gc freeze is separate - :func:`freeze_gc` - because it must come after start-up.)
    """
    report = RealtimeReport()
    steps: list[tuple[str, str | None]] = []
    if opts.cpu_affinity:
        steps.append((f"cpu affinity {list(opts.cpu_affinity)}", set_affinity(opts.cpu_affinity)))
    if opts.mlockall:
        steps.append(("mlockall(MCL_CURRENT|MCL_FUTURE)", lock_memory()))
    if opts.sched_fifo_priority > 0:
        steps.append((f"SCHED_FIFO priority {opts.sched_fifo_priority}",
                      set_fifo(opts.sched_fifo_priority)))
    for what, refused in steps:
        if refused is None:
            log.info("realtime: %s", what)
            report.applied.append(what)
        else:
            log.warning("realtime: %s skipped: %s", what, refused)
            report.refused.append(f"{what}: {refused}")
    return report
