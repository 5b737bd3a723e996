"""The fault detectors the safety supervisor asks in ``SafetySupervisor.check``, once per
cycle while RUNNING: each looks at one thing and appends the :class:`Fault` records it finds
to the cycle's list (it never changes the supervisor's state: that is the supervisor's
decision).

* :class:`HeartbeatDetector`: ``drive_error``, ``axis_state``, ``heartbeat_timeout``;
* :class:`FeedbackLivenessDetector`: ``feedback_stale``, ``feedback_frozen``;
* :class:`LoopTimingDetector`: ``overruns`` (real time only);
* :class:`NonfiniteStateDetector`: ``nonfinite_state``;
* :class:`TransportCountersDetector`: ``foreign_master``, ``bus_error``.

Ages count from the start of RUNNING at the earliest (``since``, loop clock s): what arrived
while connecting and arming may carry the stamp of an earlier clock reading. No detector
allocates on a cycle that finds nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from firmware_py.daemon.safety_types import (
    WHEEL_NAMES,
    Fault,
    FaultKind,
    LoopFigures,
    SafetyConfig,
)
from hal.interface import DriveSet, DriveStats

__all__ = ["FeedbackLivenessDetector", "HeartbeatDetector", "LoopTimingDetector",
           "NonfiniteStateDetector", "TransportCountersDetector"]

_WHEEL = WHEEL_NAMES


class HeartbeatDetector:
    """What each drive's heartbeat says and how old it is.

    * ``drive_error``: the heartbeat carries error bits, or any heartbeat since the last
      clear did (``latched_error``: a later heartbeat without them, e.g. a spoofed one,
      does not hide them);
    * ``axis_state``: the drive left closed-loop control (``require_closed_loop``);
    * ``heartbeat_timeout``: the last heartbeat is older than ``heartbeat_timeout_s``.
    """

    __slots__ = ("cfg",)

    def __init__(self, cfg: SafetyConfig) -> None:
        self.cfg = cfg

    def check(self, t_s: float, drives: DriveSet, since: float, found: list[Fault]) -> None:
        cfg = self.cfg
        for i in (0, 1):
            st = drives.status[i]
            err = st.axis_error | st.latched_error
            if err:
                found.append(Fault(FaultKind.DRIVE_ERROR, i, {"axis_error": err,
                                                              "axis_state": st.axis_state},
                                   t_s, f"{_WHEEL[i]} drive reports error 0x{err:x}"))
            elif cfg.require_closed_loop and st.axis_state != cfg.closed_loop_state:
                found.append(Fault(FaultKind.AXIS_STATE, i, {"axis_state": st.axis_state},
                                   t_s, f"{_WHEEL[i]} drive left closed loop (state "
                                        f"{st.axis_state})"))
            stamp = st.stamp_s
            hb_age = t_s - (since if since > stamp else stamp)  # max(stamp, since)
            if hb_age > cfg.heartbeat_timeout_s:
                found.append(Fault(FaultKind.HEARTBEAT_TIMEOUT, i,
                                   {"age_s": hb_age, "limit_s": cfg.heartbeat_timeout_s}, t_s,
                                   f"{_WHEEL[i]} drive heartbeat is {hb_age:.3f} s old"))


class FeedbackLivenessDetector:
    """Whether each wheel's encoder feedback is alive: arriving, and changing.

    * ``feedback_stale``: the feedback is older than ``feedback_stale_periods`` periods;
    * ``feedback_frozen``: ``feedback_frozen_count`` new encoder messages in a row carry the
      bit-identical position and velocity while the wheel was commanded at least
      ``feedback_frozen_min_torque_nm``: a stuck feedback path (or a stalled wheel); a
      quantised, noisy estimate of a wheel under torque is never bit-identical for long.

    The two are checked wheel by wheel (stale then frozen, right then left): the order the
    faults are recorded in.
    """

    __slots__ = ("cfg", "_last_stamp", "_last_pos", "_last_vel", "_last_seq", "same")

    def __init__(self, cfg: SafetyConfig) -> None:
        self.cfg = cfg
        # per wheel: stamp, values and ``seq`` of the last encoder message seen (a new
        # message may carry an equal stamp: receive times are clamped monotonic)
        self._last_stamp = [math.nan, math.nan]
        self._last_pos = [math.nan, math.nan]
        self._last_vel = [math.nan, math.nan]
        self._last_seq = [-1, -1]
        #: Per wheel: new messages in a row that repeated the previous one under torque.
        self.same = [0, 0]

    def reset(self) -> None:
        """At arming: the repeat counts start again."""
        self.same = [0, 0]

    def check(self, t_s: float, drives: DriveSet, since: float, loop: LoopFigures,
              found: list[Fault]) -> None:
        cfg = self.cfg
        limit = cfg.feedback_stale_periods * loop.period_s
        frozen_count = cfg.feedback_frozen_count
        for i in (0, 1):
            stamp = drives.feedback[i].stamp_s
            age = t_s - (since if since > stamp else stamp)
            if age > limit:
                found.append(Fault(FaultKind.FEEDBACK_STALE, i,
                                   {"age_s": age, "limit_s": limit}, t_s,
                                   f"{_WHEEL[i]} feedback is {age:.4f} s old"))
            if frozen_count and self._frozen(i, drives, loop):
                fb = drives.feedback[i]
                found.append(Fault(FaultKind.FEEDBACK_FROZEN, i,
                                   {"messages": self.same[i],
                                    "pos_turns": fb.pos_turns, "vel_turns_s": fb.vel_turns_s,
                                    "tau_nm": loop.last_tau_nm[i]}, t_s,
                                   f"{_WHEEL[i]} feedback unchanged in {self.same[i]} "
                                   f"messages under {loop.last_tau_nm[i]:.3f} Nm"))

    def _frozen(self, i: int, drives: DriveSet, loop: LoopFigures) -> bool:
        """Count wheel ``i``'s new encoder messages that repeat the previous one exactly
        while the wheel was under torque; True once ``feedback_frozen_count`` is reached."""
        fb = drives.feedback[i]
        stamp, pos, vel = fb.stamp_s, fb.pos_turns, fb.vel_turns_s
        if stamp == self._last_stamp[i] and fb.seq == self._last_seq[i]:
            return False  # no new message this cycle
        self._last_seq[i] = fb.seq
        if (pos == self._last_pos[i] and vel == self._last_vel[i]
                and abs(loop.last_tau_nm[i]) >= self.cfg.feedback_frozen_min_torque_nm):
            self.same[i] += 1
        else:
            self.same[i] = 0
        self._last_stamp[i], self._last_pos[i], self._last_vel[i] = stamp, pos, vel
        return self.same[i] >= self.cfg.feedback_frozen_count


class LoopTimingDetector:
    """``overruns`` (asked in real time only): more than ``max_consecutive_overruns``
    overruns in a row, more than ``max_missed_deadlines`` deadlines missed by one late
    cycle, or a period longer than ``max_period_s``. In lockstep a late wall-clock cycle
    harms nothing (the plant waits for the SYNC); the lockstep timeout is the fault there."""

    __slots__ = ("cfg",)

    def __init__(self, cfg: SafetyConfig) -> None:
        self.cfg = cfg

    def check(self, t_s: float, loop: LoopFigures, found: list[Fault]) -> None:
        cfg = self.cfg
        if loop.consecutive_overruns > cfg.max_consecutive_overruns:
            found.append(Fault(FaultKind.OVERRUNS, None,
                               {"consecutive": loop.consecutive_overruns,
                                "limit": cfg.max_consecutive_overruns}, t_s,
                               f"{loop.consecutive_overruns} overruns in a row"))
        if cfg.max_missed_deadlines and loop.missed_deadlines > cfg.max_missed_deadlines:
            found.append(Fault(FaultKind.OVERRUNS, None,
                               {"missed": loop.missed_deadlines,
                                "limit": cfg.max_missed_deadlines}, t_s,
                               f"one late cycle missed {loop.missed_deadlines} deadlines"))
        elif cfg.max_period_s and loop.measured_period_s > cfg.max_period_s:
            found.append(Fault(FaultKind.OVERRUNS, None,
                               {"period_s": loop.measured_period_s,
                                "limit_s": cfg.max_period_s}, t_s,
                               f"a period lasted {loop.measured_period_s * 1e3:.1f} ms"))


class NonfiniteStateDetector:
    """``nonfinite_state``: NaN or inf in the wheel feedback or in the loop's other state
    figures (pose, body speeds)."""

    __slots__ = ()

    def check(self, t_s: float, drives: DriveSet, values: Sequence[float],
              found: list[Fault]) -> None:
        # A sum is finite when every term is (and may overflow when they all are): one
        # test for the usual case, the terms one by one only when it fails.
        isfinite = math.isfinite
        f0, f1 = drives.feedback
        if not isfinite(f0.pos_turns + f0.vel_turns_s + f1.pos_turns + f1.vel_turns_s):
            for i in (0, 1):
                fb = drives.feedback[i]
                if not (isfinite(fb.pos_turns) and isfinite(fb.vel_turns_s)):
                    found.append(Fault(FaultKind.NONFINITE_STATE, i,
                                       {"pos_turns": fb.pos_turns,
                                        "vel_turns_s": fb.vel_turns_s},
                                       t_s, f"{_WHEEL[i]} feedback is not finite"))
        if not isfinite(sum(values)):
            for j, v in enumerate(values):
                if not isfinite(v):
                    found.append(Fault(FaultKind.NONFINITE_STATE, None,
                                       {"index": j, "value": v}, t_s,
                                       f"state value {j} is not finite ({v!r})"))
                    break


class TransportCountersDetector:
    """What the transport counted since arming:

    * ``foreign_master``: command frames to our drives that we did not send (another
      master on the bus, ``stats.foreign_commands``);
    * ``bus_error``: more than ``max_bus_errors`` bus errors.
    """

    __slots__ = ("cfg", "_foreign_base", "_bus_base")

    def __init__(self, cfg: SafetyConfig) -> None:
        self.cfg = cfg
        self._foreign_base: int | None = None
        self._bus_base: int | None = None

    def reset(self, bus_errors: int | None) -> None:
        """At arming: ``bus_errors`` is the transport's bus-error count now (None: the one
        at the next check); the foreign-command count is taken at the next check."""
        self._foreign_base = None
        self._bus_base = bus_errors

    def check(self, t_s: float, stats: DriveStats, found: list[Fault]) -> None:
        foreign = stats.foreign_commands
        if self._foreign_base is None:
            self._foreign_base = foreign
        if foreign > self._foreign_base:
            found.append(Fault(FaultKind.FOREIGN_MASTER, None,
                               {"frames": foreign - self._foreign_base}, t_s,
                               f"{foreign - self._foreign_base} command frame(s) to our drives "
                               "from another master on the bus"))
        bus_errors = stats.bus_errors
        if self._bus_base is None:
            self._bus_base = bus_errors
        new = bus_errors - self._bus_base
        if new > self.cfg.max_bus_errors:
            found.append(Fault(FaultKind.BUS_ERROR, None,
                               {"bus_errors": new, "limit": self.cfg.max_bus_errors}, t_s,
                               f"{new} bus errors since arming"))
