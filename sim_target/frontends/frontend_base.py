"""What the CAN and serial front-ends of the SIL target share: how simulated time moves.

Lockstep: simulated time moves one control period (``period_s``) per sync message of the
host (CAN SYNC frame, ASCII ``y``), then the faults that became due are applied. With
``auto_lockstep`` (a bare ``rbfbot sim``) a front-end runs in real time until the first
sync message and in lockstep from it on. Real time: :class:`Deadlines` on the wall clock,
one period per deadline passed (catching up step by step when late); sync messages are
ignored (counted).

:class:`TargetFrontEnd` also carries the injected faults (:attr:`TargetFrontEnd.faults`,
:mod:`sim_target.frontends.faults`), the one-master rule (:attr:`TargetFrontEnd.masters`,
:mod:`sim_target.frontends.master_guard`), the axis-command wrapper that counts refused
values, and the stop flag. Units: seconds.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

from sim_target.frontends.faults import EPS_S, DriveFaults
from sim_target.frontends.master_guard import MasterGuard, MasterRule
from sim_target.odrive.axis import OdriveAxis
from sim_target.target_core import TargetCore

__all__ = ["POLL_S", "STOP_HOST_DISCONNECTED", "STOP_MAX_SECONDS", "STOP_REQUESTED",
           "Deadlines", "TargetFrontEnd"]

log = logging.getLogger(__name__)

STOP_REQUESTED = "stopped"
""":meth:`TargetFrontEnd.run` result: :meth:`TargetFrontEnd.request_stop` was called."""
STOP_MAX_SECONDS = "max_seconds"
""":meth:`TargetFrontEnd.run` result: the simulated-time limit was reached."""
STOP_HOST_DISCONNECTED = "host_disconnected"
""":meth:`TargetFrontEnd.run` result: the host closed the link (serial only)."""

POLL_S = 0.1
"""Longest blocking wait [s] of a serving loop, so that a stop request is seen promptly."""
_SEQ_MASK = 0xFFFF_FFFF



# --------------------------------------------------------------------------- wall clock


class Deadlines:
    """Absolute wall-clock deadlines ``t0 + k * period_s`` for the real-time mode.

    :meth:`take_due` returns how many periods have ended since the last call, so the caller
    advances the simulation one period per deadline and catches up after a late wake-up.
    When more than ``max_catchup_s`` of periods are overdue (the process was stopped or
    starved) the excess is skipped and counted in :attr:`skipped`: the simulation then
    runs slower than the wall clock instead of bursting through seconds of steps.
    """

    def __init__(self, period_s: float, clock: Callable[[], float] = time.monotonic,
                 max_catchup_s: float = 1.0) -> None:
        """``period_s`` > 0 [s]; ``clock`` returns seconds; ``max_catchup_s`` >= 0 [s]."""
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be finite and > 0, got {period_s!r}")
        self.period_s = float(period_s)
        self._clock = clock
        self._t0 = clock()
        self._k = 0
        self._max_steps = max(1, math.ceil(max_catchup_s / self.period_s))
        self.skipped = 0

    @property
    def next_deadline(self) -> float:
        """Clock time [s] at which the next period ends."""
        return self._t0 + (self._k + 1) * self.period_s

    def timeout(self) -> float:
        """Seconds until the next deadline (0 if it has passed)."""
        return max(0.0, self.next_deadline - self._clock())

    def take_due(self) -> int:
        """Number of periods that ended since the previous call (0 if none)."""
        elapsed = math.floor((self._clock() - self._t0) / self.period_s)
        n = elapsed - self._k
        if n <= 0:
            return 0
        if n > self._max_steps:
            extra = n - self._max_steps
            self.skipped += extra
            self._t0 += extra * self.period_s
            n = self._max_steps
        self._k += n
        return n



class TargetFrontEnd:
    """The serving state a front-end needs besides its wire format: time, faults, the
    one-master rule, the stop flag.

    Attributes:
        core: The emulated drives and plant.
        period_s: Control period [s]: one sync message (lockstep) or one deadline (real time).
        lockstep: True: time moves only on sync messages; False: on the wall clock.
        auto_lockstep: In real time, switch to lockstep for good at the first sync message.
        max_seconds: Stop :meth:`run` once this much simulated time [s] has passed
            (None = no limit).
        faults: The injected faults of the two drives.
        masters: The one-master rule (see :mod:`sim_target.frontends.master_guard`).
        deadlines: The wall-clock deadlines of a real-time run (None before it starts).
        rejected_commands: Decoded commands the axis refused (unknown state or mode...).
        syncs: Sync messages that advanced time.
        ignored_syncs: Sync messages received in real-time mode (ignored).
        sync_gaps: Syncs whose sequence number was not the previous one + 1 (mod 2**32).
    """

    def __init__(self, core: TargetCore, period_s: float, lockstep: bool, *,
                 clock: Callable[[], float] = time.monotonic,
                 auto_lockstep: bool = False) -> None:
        """``clock``: the wall clock [s] of the real-time mode (tests may pass a fake one)."""
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be finite and > 0, got {period_s!r}")
        self.core = core
        self.period_s = float(period_s)
        self.lockstep = bool(lockstep)
        self.auto_lockstep = bool(auto_lockstep)
        self._clock = clock
        self.max_seconds: float | None = None
        self.faults = DriveFaults(core)
        self.masters = MasterRule(core, self.period_s)
        self.deadlines: Deadlines | None = None
        self.rejected_commands = 0
        self.ignored_syncs = 0
        self.syncs = 0
        self.sync_gaps = 0
        self._last_seq: int | None = None
        self._stop = False

    @property
    def master_guard(self) -> MasterGuard | None:
        """The single-master check (None when the bus file's ``target`` says
        ``single_master: false``)."""
        return self.masters.guard

    @property
    def second_master_trips(self) -> int:
        """How often a second master disarmed both drives."""
        return self.masters.trips

    @property
    def second_master_refused(self) -> int:
        """Setpoints dropped while the drives wait for a clear."""
        return self.masters.refused

    # ----------------------------------------------------------------- stop / limits

    def request_stop(self) -> None:
        """Ask :meth:`run` to return soon (safe to call from a signal handler)."""
        self._stop = True

    @property
    def stop_requested(self) -> bool:
        """True once :meth:`request_stop` was called."""
        return self._stop

    def _time_up(self) -> bool:
        return self.max_seconds is not None and self.core.t_s + EPS_S >= self.max_seconds

    def stats(self) -> dict[str, object]:
        """Counters and the simulated time, for logging."""
        return {
            "t_s": round(self.core.t_s, 6), "syncs": self.syncs, "sync_gaps": self.sync_gaps,
            **self._link_stats(),
            "rejected_commands": self.rejected_commands, "ignored_syncs": self.ignored_syncs,
            "skipped_periods": self.deadlines.skipped if self.deadlines else 0,
            "second_master_trips": self.second_master_trips,
            "second_master_refused": self.second_master_refused,
        }

    def _link_stats(self) -> dict[str, object]:
        """The counters of the front-end's own link, for :meth:`stats`."""
        return {}

    # ----------------------------------------------------------------- stepping

    def _step(self) -> None:
        """Advance one control period, then apply the faults that became due."""
        self.core.advance(self.period_s)
        self.faults.apply_due()

    def _step_due(self, dl: Deadlines) -> int:
        """Real time: advance one period per deadline passed since the last call (stopping
        at ``max_seconds``); returns the number of periods stepped."""
        steps = 0
        for _ in range(dl.take_due()):
            if self._time_up():
                break
            self._step()
            steps += 1
        return steps

    def _on_sync(self, seq: int, name: str) -> bool:
        """Handle sync message ``seq`` (``name``: how the log calls it): in lockstep count it
        with the one-master rule and advance one period. In real time with
        ``auto_lockstep`` the first one switches to lockstep for good (then
        :meth:`_entered_lockstep`); otherwise it is ignored. True if time advanced."""
        if not self.lockstep:
            if not self.auto_lockstep:
                self.ignored_syncs += 1
                return False
            self.lockstep = True
            self.auto_lockstep = False
            self._entered_lockstep()
            log.info("rbfbot sim: %s received at t=%.4f s: lockstep from now on",
                     name, self.core.t_s)
        if self._last_seq is not None and seq != (self._last_seq + 1) & _SEQ_MASK:
            self.sync_gaps += 1
        self._last_seq = seq
        self.syncs += 1
        self.masters.sync_seen(seq)
        self._step()
        return True

    def _entered_lockstep(self) -> None:
        """Called when ``auto_lockstep`` switched to lockstep (before the first step)."""

    # ----------------------------------------------------------------- axis commands

    def command(self, idx: int, what: str, fn: Callable[[OdriveAxis, float], object]) -> None:
        """Run ``fn(axis, now_s)`` on axis index ``idx`` after the transport delay; a value
        the axis refuses (``ValueError``) is counted in ``rejected_commands``, never raised.

        ``what`` names the command in the debug log.
        """
        def run(axis: OdriveAxis, now_s: float) -> None:
            try:
                fn(axis, now_s)
            except ValueError as exc:
                self.rejected_commands += 1
                log.debug("%s refused: %s", what, exc)

        self.core.command(idx, run)

    def clear_errors(self, indices: tuple[int, ...], what: str) -> None:
        """An explicit clear of the errors of axes ``indices`` (Clear_Errors, ``sc``): the
        one-master rule starts over, and each axis clears its errors."""
        self.masters.cleared()
        for i in indices:
            self.command(i, what, lambda ax, now: ax.clear_errors(now))
