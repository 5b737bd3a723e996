"""The feedback screens the safety supervisor asks in ``SafetySupervisor.screen_feedback``,
before the odometry uses a cycle's feedback: each looks at one thing, appends the
:class:`Fault` records it finds to the list it is given and answers whether this cycle's
feedback may be used (it never changes the supervisor's state: that is the supervisor's
decision).

* :class:`SecondSourceDetector` (``second_source``, RUNNING only): frames of one of our
  nodes that another sender must have sent;
* :class:`ElectricalDetector` (``feedback_implausible``, RUNNING only): an electrical
  reading out of bounds;
* :class:`EncoderContinuityDetector` (``feedback_implausible``, ``encoder_jump``, any
  state): a physically impossible estimate, or a discontinuity; the odometry is then held
  (:attr:`EncoderContinuityDetector.held`) until a re-arm releases it.

Times in the loop's clock s; positions in turns, speeds in turns/s, currents in A.
"""

from __future__ import annotations

import math

from firmware_py.daemon.safety_types import (
    MAX_POSITION_TURNS,
    WHEEL_NAMES,
    Fault,
    FaultKind,
    SafetyConfig,
)
from hal.interface import DriveSet

__all__ = ["ElectricalDetector", "EncoderContinuityDetector", "SecondSourceDetector"]

_WHEEL = WHEEL_NAMES
#: The four second-source rate buckets, in the order their faults are recorded: (wheel,
#: kind), kind 0 = heartbeats, 1 = encoder estimates.
_BUCKETS = ((0, 0), (0, 1), (1, 0), (1, 1))
_BUCKET_NAMES = ("heartbeats", "encoder estimates")


class SecondSourceDetector:
    """``second_source``: frames of one of our nodes that another sender must have sent;
    that cycle's odometry is skipped. Two signs of a second sender on a node's ID:

    * frames that contradict each other within one cycle (the HAL's ``conflicts`` counts:
      two heartbeats with different states or error bits, an estimate stepping back
      further than the speeds explain);
    * heartbeats or encoder estimates arriving faster than the drive sends them
      (``DriveSet.heartbeat_period_s`` / ``feedback_period_s`` from the bus file, with
      ``frame_rate_margin`` over ``frame_rate_window_s`` and ``frame_rate_burst`` early).

    The rate check is one token bucket per wheel and kind (:data:`_BUCKETS`), capped at
    ``frame_rate_burst`` plus ``frame_rate_margin`` x ``frame_rate_window_s`` of messages
    and refilled at ``1 + frame_rate_margin`` messages per period of the drive, on the loop
    clock. A bucket is touched only on cycles that bring new messages of its kind
    (:meth:`_take_tokens`): on the others it cannot run dry, only refill up to its cap, and
    that refill is added when its next messages come, capped as of the cycle before them,
    which is what a per-cycle update gives.
    """

    __slots__ = ("cfg", "_conflicts_seen", "_seq", "_tokens", "_t", "_t_prev", "_full",
                 "_period", "_refill", "too_fast")

    def __init__(self, cfg: SafetyConfig) -> None:
        self.cfg = cfg
        # the conflict counts seen: heartbeats right, left, then encoder estimates right,
        # left; None: not yet seen since arming
        self._conflicts_seen: list[int] | None = None
        # per rate bucket: the frame count seen (-1: not yet seen since arming), the tokens
        # left and when they were counted; the time of the previous screened cycle
        self._seq = [-1, -1, -1, -1]
        self._tokens = [0.0, 0.0, 0.0, 0.0]
        self._t = [0.0, 0.0, 0.0, 0.0]
        self._t_prev = math.nan
        # ... and its cap, for the drive period it was worked out for; the refill rate
        self._full = [0.0, 0.0, 0.0, 0.0]
        self._period = [math.nan, math.nan, math.nan, math.nan]
        self._refill = 1.0 + cfg.frame_rate_margin
        #: Times a node's frames were found faster than its drive sends them.
        self.too_fast = 0

    def reset(self) -> None:
        """At arming: the conflict counts now are the baseline, and every rate bucket
        starts full at its next messages."""
        self._conflicts_seen = None
        self._seq = [-1, -1, -1, -1]

    def screen(self, t_s: float, drives: DriveSet, found: list[Fault]) -> bool:
        """False when a wheel's frames of this cycle came from a second sender (the faults
        appended to ``found``: the conflicts first, then the rates)."""
        s0, s1 = drives.status
        f0, f1 = drives.feedback
        ok = True
        seen = self._conflicts_seen
        if seen is None:
            self._conflicts_seen = [s0.conflicts, s1.conflicts, f0.conflicts, f1.conflicts]
        elif (s0.conflicts != seen[0] or s1.conflicts != seen[1] or f0.conflicts != seen[2]
              or f1.conflicts != seen[3]):
            ok = self._conflict_faults(t_s, drives, found)
        t_prev, self._t_prev = self._t_prev, t_s
        hb, fb = drives.heartbeat_period_s, drives.feedback_period_s
        rseq, tokens, full, times, periods = (self._seq, self._tokens, self._full, self._t,
                                              self._period)
        refill = (t_s - t_prev) * self._refill  # tokens x period refilled since t_prev
        for b, seq, period in ((0, s0.seq, hb), (2, s1.seq, hb), (1, f0.seq, fb),
                               (3, f1.seq, fb)):
            if period <= 0.0 or seq == rseq[b]:
                continue
            # The usual cycle: a full bucket, touched on the cycle before, refilled by at
            # least as many tokens as messages came, stays full (what _take_tokens works
            # out then, min(full, full + refill / period - new) = full, without the call).
            if (tokens[b] == full[b] and times[b] == t_prev and period == periods[b]
                    and refill / period - (seq - rseq[b]) >= 0.0):
                rseq[b] = seq
                times[b] = t_s
                continue
            ok = self._take_tokens(b, seq, period, t_s, t_prev, found) and ok
        return ok

    def _conflict_faults(self, t_s: float, drives: DriveSet, found: list[Fault]) -> bool:
        """The conflict counts changed since the previous cycle: a fault per wheel whose
        count grew; False when one did."""
        seen = [drives.status[0].conflicts, drives.status[1].conflicts,
                drives.feedback[0].conflicts, drives.feedback[1].conflicts]
        before, self._conflicts_seen = self._conflicts_seen, seen
        assert before is not None
        ok = True
        for i in (0, 1):
            hb, fb = seen[i] - before[i], seen[2 + i] - before[2 + i]
            if hb > 0 or fb > 0:
                ok = False
                what = (f"{hb} heartbeat(s) with another state or other error bits"
                        if hb else f"{fb} encoder estimate(s) no speed explains")
                found.append(Fault(FaultKind.SECOND_SOURCE, i,
                                   {"heartbeat_conflicts": hb, "feedback_conflicts": fb},
                                   t_s, f"{_WHEEL[i]} node: {what} in one cycle: a "
                                        "second sender on its ID"))
        return ok

    def _take_tokens(self, b: int, seq: int, period: float, t_s: float, t_prev: float,
                     found: list[Fault]) -> bool:
        """Rate bucket ``b`` on a cycle at ``t_s`` whose messages bring its count to
        ``seq`` (``t_prev``: the previous screened cycle); False when they came faster than
        the drive sends them (a fault appended to ``found``)."""
        if period != self._period[b]:  # the bucket's cap, for this drive period
            cfg = self.cfg
            self._period[b] = period
            self._full[b] = cfg.frame_rate_burst + cfg.frame_rate_margin * (
                cfg.frame_rate_window_s / period)
        full = self._full[b]
        seqs, times = self._seq, self._t
        seq0, tokens, t0 = seqs[b], self._tokens[b], times[b]
        seqs[b] = seq
        times[b] = t_s
        if seq0 < 0:  # the first cycle since arming: a full bucket
            self._tokens[b] = full
            return True
        rate = self._refill
        if t0 != t_prev:  # cycles without messages since t0: their refill, capped at t_prev
            gap = t_prev - t0
            tokens += (gap if gap > 0.0 else 0.0) * rate / period
            if tokens > full:
                tokens = full
            t0 = t_prev
        new = seq - seq0
        gap = t_s - t0
        tokens += (gap if gap > 0.0 else 0.0) * rate / period - new
        if not tokens < 0.0:
            self._tokens[b] = full if full < tokens else tokens
            return True
        self.too_fast += 1
        self._tokens[b] = full
        i, kind = _BUCKETS[b]
        cfg = self.cfg
        found.append(Fault(
            FaultKind.SECOND_SOURCE, i, {"messages": new, "period_s": period, "excess": -tokens},
            t_s, f"{_WHEEL[i]} node: {_BUCKET_NAMES[kind]} arrive faster than the drive sends "
                 f"them (one per {period * 1e3:g} ms, {cfg.frame_rate_margin:.0%} margin over "
                 f"{cfg.frame_rate_window_s:g} s, {cfg.frame_rate_burst} early): a second "
                 "sender on its ID"))
        return False


class ElectricalDetector:
    """``feedback_implausible`` from an electrical reading (polled at a low rate,
    ``DriveSet.electrical``) out of bounds while RUNNING: a bus voltage outside
    [``bus_voltage_min_v``, ``bus_voltage_max_v``], an Iq or bus current beyond
    :attr:`current_limit_a`, or a non-finite one (that cycle's odometry is skipped; it is
    not held)."""

    __slots__ = ("cfg", "current_limit_a", "_seen")

    def __init__(self, cfg: SafetyConfig, torque_limit_nm: float) -> None:
        self.cfg = cfg
        #: Largest plausible |Iq| and |bus current|: ``current_margin`` x the torque limit /
        #: ``torque_constant_nm_per_a``, A (inf: no torque limit given).
        self.current_limit_a = (cfg.current_margin * torque_limit_nm
                                / cfg.torque_constant_nm_per_a
                                if torque_limit_nm > 0.0 else math.inf)
        self._seen = [0, 0]  # per wheel: the ``seq`` of the last reading looked at

    def screen(self, t_s: float, drives: DriveSet, running: bool, found: list[Fault]
               ) -> bool:
        """False when a new reading is out of bounds (only while ``running``; outside,
        new readings are only marked seen)."""
        seen = self._seen
        e0, e1 = drives.electrical
        if e0.seq == seen[0] and e1.seq == seen[1]:
            return True  # nothing new (the readings are polled at a low rate)
        ok = True
        for i in (0, 1):
            el = drives.electrical[i]
            if el.seq == seen[i]:
                continue
            seen[i] = el.seq
            if not running:
                continue
            why = self._out_of_bounds(el.bus_voltage_v, el.iq_setpoint_a, el.iq_measured_a,
                                      el.bus_current_a)
            if why:
                ok = False
                found.append(Fault(FaultKind.FEEDBACK_IMPLAUSIBLE, i,
                                   {"bus_voltage_v": el.bus_voltage_v,
                                    "bus_current_a": el.bus_current_a,
                                    "iq_setpoint_a": el.iq_setpoint_a,
                                    "iq_measured_a": el.iq_measured_a,
                                    "current_limit_a": self.current_limit_a}, t_s,
                                   f"{_WHEEL[i]} drive: {why}"))
        return ok

    def _out_of_bounds(self, v: float, iq_setpoint_a: float, iq_measured_a: float,
                       bus_current_a: float) -> str:
        """Why one reading is implausible, or "" (NaN: not read yet, not judged)."""
        cfg = self.cfg
        if not math.isnan(v) and not cfg.bus_voltage_min_v <= v <= cfg.bus_voltage_max_v:
            return (f"bus voltage {v:.4g} V outside [{cfg.bus_voltage_min_v:g}, "
                    f"{cfg.bus_voltage_max_v:g}] V")
        for name, a in (("Iq setpoint", iq_setpoint_a), ("Iq measured", iq_measured_a),
                        ("bus current", bus_current_a)):
            if not math.isnan(a) and not (math.isfinite(a) and abs(a) <= self.current_limit_a):
                return (f"{name} {a:.4g} A beyond {self.current_limit_a:.4g} A "
                        f"({cfg.current_margin:g} x torque limit / torque constant)")
        return ""


class EncoderContinuityDetector:
    """A wheel's encoder messages, one after the other, in any state (off when
    ``max_wheel_speed_turns_s`` is 0):

    * ``feedback_implausible``: a finite but physically impossible estimate (a wheel speed
      beyond ``max_wheel_speed_turns_s``, a position beyond :data:`MAX_POSITION_TURNS`);
    * ``encoder_jump``: a position step between two messages of one wheel larger than
      ``max_wheel_speed_turns_s`` times their interval (plus one 10 ms message period and
      0.01 turns): a jump no wheel speed explains (a drive reboot, a new target, a
      corrupted value); or, outside RUNNING (inside, a silence is a ``feedback_stale``
      fault first), feedback resuming after a silence longer than ``heartbeat_timeout_s``:
      the source was lost (a rebooted drive, a new SIL target), so nothing it says next can
      be integrated onto the old pose.

    Either holds the odometry (:attr:`held`) until :meth:`release`; while it is held and
    not RUNNING, a further discontinuity is not recorded again (one record per
    discontinuity, not one per frame).
    """

    __slots__ = ("cfg", "held", "_stamp", "_pos", "_seq")

    def __init__(self, cfg: SafetyConfig) -> None:
        self.cfg = cfg
        #: A discontinuity was seen: the odometry is held until a re-arm.
        self.held = False
        # per wheel: stamp, position and ``seq`` of the last encoder message screened
        self._stamp = [math.nan, math.nan]
        self._pos = [math.nan, math.nan]
        self._seq = [-1, -1]

    def release(self) -> bool:
        """At a re-arm: True when the odometry was held and must be reset now."""
        held, self.held = self.held, False
        self._stamp = [math.nan, math.nan]
        self._pos = [math.nan, math.nan]
        return held

    def screen(self, t_s: float, drives: DriveSet, running: bool, gaps_count: bool,
               found: list[Fault]) -> bool:
        """False on a discontinuity (a fault appended to ``found``). ``gaps_count`` False
        turns the lost-source check off for a cycle (lockstep: a wall-clock gap with no
        missed SYNC answer is the host's own stall, not a loss)."""
        vmax = self.cfg.max_wheel_speed_turns_s
        if vmax <= 0.0:
            return True
        ok = True
        prev_stamp, prev_pos, prev_seq = self._stamp, self._pos, self._seq
        for i in (0, 1):
            fb = drives.feedback[i]
            stamp, pos = prev_stamp[i], prev_pos[i]
            new_stamp, new_pos = fb.stamp_s, fb.pos_turns
            if new_stamp == stamp and fb.seq == prev_seq[i]:
                continue
            prev_stamp[i], prev_pos[i] = new_stamp, new_pos
            prev_seq[i] = fb.seq
            if (abs(fb.vel_turns_s) > vmax or abs(new_pos) > MAX_POSITION_TURNS) and (
                    math.isfinite(fb.vel_turns_s) and math.isfinite(new_pos)):
                ok = False
                if self.held and not running:
                    continue
                self.held = True
                found.append(Fault(
                    FaultKind.FEEDBACK_IMPLAUSIBLE, i,
                    {"pos_turns": new_pos, "vel_turns_s": fb.vel_turns_s,
                     "limit_turns_s": vmax}, t_s,
                    f"{_WHEEL[i]} feedback is implausible (position {new_pos:.3g} turns, "
                    f"speed {fb.vel_turns_s:.3g} turns/s, limit {vmax:g}): odometry held "
                    "until re-arm"))
                continue
            if not (math.isfinite(stamp) and math.isfinite(pos) and math.isfinite(new_pos)):
                continue
            dt = new_stamp - stamp
            step = abs(new_pos - pos)
            limit = vmax * ((0.0 if dt < 0.0 else dt) + 0.01) + 0.01
            lost = gaps_count and not running and dt > self.cfg.heartbeat_timeout_s
            if not lost and not step > limit:
                continue
            self._jump(t_s, i, step, limit, dt, lost, running, found)
            ok = False
        return ok

    def _jump(self, t_s: float, i: int, step: float, limit: float, dt: float, lost: bool,
              running: bool, found: list[Fault]) -> None:
        """Wheel ``i``'s feedback is discontinuous (a jump, or ``lost`` and resumed): hold
        the odometry, and a fault (one per discontinuity while not RUNNING)."""
        if self.held and not running:
            return  # already held: one record per discontinuity, not one per frame
        self.held = True
        if lost:
            why = (f"{_WHEEL[i]} feedback resumed after a {dt:.2f} s gap (step "
                   f"{step:.3g} turns): odometry held until re-arm")
        else:
            why = (f"{_WHEEL[i]} encoder jumped {step:.3g} turns in {dt:.4f} s (at most "
                   f"{limit:.3g}): odometry held until re-arm")
        found.append(Fault(FaultKind.ENCODER_JUMP, i,
                           {"step_turns": step, "limit_turns": limit, "dt_s": dt}, t_s, why))
