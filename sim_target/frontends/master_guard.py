"""One master per bus, seen from the drive: a command pattern no single master produces.

CAN Simple frames carry no source address, and a python-can-remote server does not tell
its clients which connection a frame came from (each connection is one more client of the
same virtual channel), so the emulated drive cannot name "the first master" and refuse the
others. What it can see is a command stream that one master cannot have sent. A master
sends one setpoint (Set_Input_Torque / Set_Input_Vel / Set_Input_Pos, ASCII ``c``/``v``/
``p``/``q``/``t``) per axis and control period, and one sequence of SYNC (ASCII ``y``)
numbers. :class:`MasterGuard` trips on either of:

* **setpoints beyond the rate** (``"setpoint_rate"``). In lockstep: more setpoints for one
  axis in the last :data:`WINDOW_PERIODS` SYNC periods than periods, plus
  :data:`SLACK` (frames a link delays or reorders move between periods but do not add
  up). In real time: more than :data:`REALTIME_FACTOR` (1.5) times one per period over
  the last :data:`WINDOW_PERIODS` periods of wall time (the frames' receive stamps, so a
  stalled target does not count its queue as a burst), plus :data:`SLACK`, and that for
  :data:`SUSTAIN` (1.5) windows in a row (a stalled bus server stamps its queue at once,
  a burst that leaves the window within one); a second master at the control rate
  doubles the stream for as long as it runs. A setpoint equal to the axis' previous
  one is a repeat (a link that duplicates frames) and is not counted. A second master
  that only repeats the first one's values, or sends far below the control rate, cannot
  be told apart.
* **two interleaved SYNC sequences** (``"sync_interleave"``): after a break in the
  sequence, both the old and the new sequence went on by :data:`CHAIN_RUN` numbers each,
  as two lockstep masters do. A lost SYNC (the sequence jumps and goes on), a reordered
  one (the old sequence goes on once) or a restarted master (a new sequence, the old one
  stops) does not trip it.

:class:`MasterGuard` is pure logic: no I/O; time comes in as arguments.
:class:`MasterRule` is what a front-end does with it: when the guard trips it latches the
line's ``second_master`` error on both axes (they disarm to IDLE with zero torque, and
setpoints are dropped) until an explicit clear (Clear_Errors / ``sc``) resets the guard.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass, field

from sim_target.odrive.errors import ERROR_BITS
from sim_target.target_core import TargetCore

__all__ = ["CHAIN_RUN", "REALTIME_FACTOR", "SLACK", "SUSTAIN", "WINDOW_PERIODS",
           "MasterGuard", "MasterRule"]

log = logging.getLogger(__name__)

WINDOW_PERIODS = 100
"""Control periods the setpoint count looks back over."""
SLACK = 5
"""Setpoints per axis a window may hold beyond the expected count."""
REALTIME_FACTOR = 1.5
"""Real time: a window trips beyond this many setpoints per period (plus :data:`SLACK`)."""
SUSTAIN = 1.5
"""Real time: windows the count must stay over the limit for (a burst after a stall is
over it for less than one)."""
CHAIN_RUN = 4
"""SYNC numbers each of two interleaved sequences must continue by to trip."""
_MAX_CHAINS = 4
_CHAIN_TTL = 32  # syncs after which a sequence that did not go on is forgotten
_U32 = 0xFFFF_FFFF


@dataclass(slots=True)
class _Chain:
    head: int
    run: int = 0       # numbers continued since the last break
    last: int = 0      # sync count at its last number


@dataclass(slots=True)
class _Axis:
    marks: deque[float] = field(default_factory=deque)
    last_key: object = None
    over_since: float | None = None  # real time: receive time the count went over
    lockstep: bool | None = None     # the clock the marks are on: SYNC periods or wall s


class MasterGuard:
    """Counts the command pattern of one master on two axes; see the module text.

    Attributes:
        tripped: The guard has tripped and waits for :meth:`reset`.
        trips: How often it tripped.
        repeats: Setpoints not counted because they repeated the previous one.
        reason: Why it last tripped (``""`` before).
    """

    def __init__(self, period_s: float, *, window_periods: int = WINDOW_PERIODS,
                 slack: int = SLACK, realtime_factor: float = REALTIME_FACTOR,
                 chain_run: int = CHAIN_RUN) -> None:
        if not period_s > 0.0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        self.period_s = float(period_s)
        self.window = int(window_periods)
        self.slack = int(slack)
        self.realtime_factor = float(realtime_factor)
        self.chain_run = int(chain_run)
        self.tripped = False
        self.trips = 0
        self.repeats = 0
        self.reason = ""
        self._axes = (_Axis(), _Axis())
        self._periods = 0          # lockstep periods (SYNCs) seen since the last reset
        self._syncs = 0
        self._chains: list[_Chain] = []

    def reset(self) -> None:
        """Forget the history (an explicit clear by the master); counters are kept."""
        self.tripped = False
        self._axes = (_Axis(), _Axis())
        self._periods = 0
        self._syncs = 0
        self._chains = []

    def _trip(self, reason: str) -> str:
        self.tripped = True
        self.trips += 1
        self.reason = reason
        return reason

    def setpoint(self, axis: int, key: object, *, lockstep: bool, wall_s: float) -> str | None:
        """Count one setpoint ``key`` (any comparable value: message type and fields) for
        axis index ``axis``; ``wall_s`` is its receive time [s] (real time only). Returns
        the reason when this setpoint trips the guard, else None."""
        if self.tripped:
            return None
        a = self._axes[axis]
        if key == a.last_key:
            self.repeats += 1
            return None
        a.last_key = key
        marks = a.marks
        if a.lockstep is not lockstep:  # the target went lockstep at its first SYNC: the
            marks.clear()               # marks so far are wall seconds, not periods
            a.over_since = None
            a.lockstep = lockstep
        if lockstep:
            now = float(self._periods)
            marks.append(now)
            while marks and marks[0] <= now - self.window:
                marks.popleft()
            covered = min(self.window, self._periods + 1)
            limit = covered + self.slack
            if len(marks) > limit:
                return self._trip(
                    f"setpoint_rate: {len(marks)} different setpoints for axis {axis} in "
                    f"{covered} SYNC periods (one master sends at most {covered})")
            return None
        marks.append(wall_s)
        span = self.window * self.period_s
        while marks and marks[0] <= wall_s - span:
            marks.popleft()
        limit = self.realtime_factor * self.window + self.slack
        if len(marks) <= limit:
            a.over_since = None
            return None
        # Over the limit: a queue delivered at once after a stall (of the bus server, say)
        # is over it too, but only while the burst is in the window. A second master keeps
        # it over: trip when it has been over for SUSTAIN windows.
        if a.over_since is None:
            a.over_since = wall_s
        if wall_s - a.over_since < SUSTAIN * span:
            return None
        return self._trip(
            f"setpoint_rate: {len(marks)} different setpoints for axis {axis} in "
            f"{span:g} s for {wall_s - a.over_since:.3f} s (one master at the control rate "
            f"sends {self.window})")

    def sync(self, seq: int) -> str | None:
        """Count one lockstep SYNC with sequence number ``seq`` (ends a period). Returns the
        reason when it trips the guard, else None."""
        self._periods += 1
        self._syncs += 1
        if self.tripped:
            return None
        n = self._syncs
        chains = [c for c in self._chains if n - c.last <= _CHAIN_TTL]
        self._chains = chains
        for c in chains:
            if c.head == seq:  # a duplicated SYNC: no new sequence
                c.last = n
                return None
        for c in chains:
            if (c.head + 1) & _U32 == seq:
                c.head = seq
                c.run += 1
                c.last = n
                break
        else:
            for c in chains:  # a break: every sequence counts again from here
                c.run = 0
            chains.append(_Chain(seq, 0, n))
            if len(chains) > _MAX_CHAINS:
                chains.sort(key=lambda c: c.last)
                del chains[0]
        live = [c for c in chains if c.run >= self.chain_run]
        if len(live) >= 2:
            heads = ", ".join(str(c.head) for c in live)
            return self._trip(f"sync_interleave: {len(live)} SYNC sequences run side by "
                              f"side (now at {heads})")
        return None


class MasterRule:
    """The one-master rule of a front-end: the guard (None when the bus file's ``target``
    says ``single_master: false``) and what its tripping does to the drives of ``core``.

    Attributes:
        guard: The :class:`MasterGuard`, or None when the rule is off.
        trips: How often a second master disarmed both drives.
        refused: Setpoints dropped while the drives wait for a clear.
    """

    def __init__(self, core: TargetCore, period_s: float) -> None:
        self.core = core
        self.guard = MasterGuard(period_s) if core.spec.single_master else None
        self.trips = 0
        self.refused = 0

    def setpoint_allowed(self, idx: int, key: object, *, lockstep: bool,
                         wall_s: float) -> bool:
        """Count setpoint ``key`` for axis index ``idx``; False when it must be dropped
        (the guard tripped now, or earlier and no clear came)."""
        g = self.guard
        if g is None:
            return True
        if g.tripped:
            self.refused += 1
            return False
        reason = g.setpoint(idx, key, lockstep=lockstep, wall_s=wall_s)
        if reason is None:
            return True
        self._second_master(reason)
        self.refused += 1
        return False

    def sync_seen(self, seq: int) -> None:
        """Count a lockstep sync message with sequence number ``seq``."""
        g = self.guard
        if g is not None:
            reason = g.sync(seq)
            if reason is not None:
                self._second_master(reason)

    def cleared(self) -> None:
        """An explicit clear (Clear_Errors / ``sc``): the guard starts over."""
        if self.guard is not None and self.guard.tripped:
            self.guard.reset()
            log.warning("rbfbot sim: errors cleared: commands accepted again at t=%.4f s",
                        self.core.t_s)

    def _second_master(self, reason: str) -> None:
        """Disarm both drives with the line's ``second_master`` error bit (latched until
        Clear_Errors / ``sc``) and say so once."""
        bits = ERROR_BITS[self.core.fw]["second_master"]
        for ax in self.core.axes:
            ax.inject_error(bits, self.core.t_s)
        self.trips += 1
        log.warning("rbfbot sim: a second master is commanding the drives (%s) at t=%.4f s: "
                    "both drives disarmed to IDLE with error 0x%X until Clear_Errors",
                    reason, self.core.t_s, bits)
