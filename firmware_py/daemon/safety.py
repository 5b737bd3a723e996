"""Safety supervisor of the control daemon: a pure state machine (no I/O, no clock).

States::

    INIT -> CONNECTING -> ARMING -> RUNNING -> FAULT -> SAFE_STOP
                            ^                    |
                            +---- re-arm --------+     (recovery: rearm)

Every cycle the loop calls :meth:`SafetySupervisor.check` after reading the drives, with
the time, the drive state and the loop figures; it returns whether torque is allowed this
cycle. :meth:`SafetySupervisor.check_output` does the same for the controller's output.
Faults checked (each becomes a typed :class:`Fault` record):

* ``drive_error``: a drive's heartbeat carries error bits, or any heartbeat since the last
  clear did (``latched_error``: a later heartbeat without them, e.g. a spoofed one, does
  not hide them);
* ``foreign_master``: command frames to our drives that we did not send (another master on
  the bus, ``stats.foreign_commands``) since arming;
* ``axis_state``: a drive left closed-loop control while RUNNING (``require_closed_loop``);
* ``heartbeat_timeout``: a drive's last heartbeat is older than ``heartbeat_timeout_s``
  (ages here count from the start of RUNNING at the earliest);
* ``feedback_stale``: encoder feedback older than ``feedback_stale_periods`` periods;
* ``feedback_frozen``: ``feedback_frozen_count`` new encoder messages in a row carry the
  bit-identical position and velocity while the wheel was commanded at least
  ``feedback_frozen_min_torque_nm``: a stuck feedback path (or a stalled wheel); a
  quantised, noisy estimate of a wheel under torque is never bit-identical for long;
* ``nonfinite_state`` / ``nonfinite_output``: NaN or inf in the state or the torques;
* ``overruns`` (real time only): more than ``max_consecutive_overruns`` overruns in a row,
  more than ``max_missed_deadlines`` deadlines missed by one late cycle, or a period longer
  than ``max_period_s``. In lockstep a late wall-clock cycle harms nothing (the plant waits
  for the SYNC) and is only counted; the lockstep timeout is the fault there;
* ``feedback_implausible``: a finite but physically impossible estimate (a wheel speed
  beyond ``max_wheel_speed_turns_s``, a position beyond :data:`MAX_POSITION_TURNS`);
  like a jump, the odometry is held and adaptation stops with the torque. Also an
  electrical reading (polled at a low rate, ``DriveSet.electrical``) out of bounds: a bus
  voltage outside [``bus_voltage_min_v``, ``bus_voltage_max_v``], an Iq or bus current
  beyond ``current_margin`` x the torque limit / ``torque_constant_nm_per_a``, or a
  non-finite one (that cycle's odometry is skipped; it is not held);
* ``second_source``: frames of one of our nodes that another sender must have sent:
  heartbeats or encoder estimates arriving faster than the drive sends them
  (``DriveSet.heartbeat_period_s`` / ``feedback_period_s`` from the bus file, with
  ``frame_rate_margin`` over ``frame_rate_window_s`` and ``frame_rate_burst`` early: a
  token bucket on the loop clock), or contradicting each other within one cycle (the
  HAL's ``conflicts``: two heartbeats with different states or error bits, an estimate
  stepping back further than the speeds explain); that cycle's odometry is skipped;
* ``encoder_jump``: a wheel position moved further between two encoder messages than
  ``max_wheel_speed_turns_s`` allows (a drive reboot, a new target, a corrupted value);
  the loop then holds the odometry (:meth:`SafetySupervisor.screen_feedback`) until a
  re-arm resets it;
* ``bus_error``: the transport counted more than ``max_bus_errors`` bus errors since
  arming, or the loop reported a transport exception (:meth:`report`).

THE RULE: on any fault the next write is zero torque, then IDLE is requested, within the
same cycle. The supervisor enforces the first half (``check`` returns False and
:meth:`gate` zeroes the torques) and asks for the second (:attr:`idle_pending`); the loop
writes the zero torques, requests IDLE and acknowledges with :meth:`idle_requested`.
Then, per ``recovery``: ``none`` -> SAFE_STOP; ``rearm`` -> after ``rearm_delay_s``
:meth:`poll_recovery` says to re-arm (state ARMING), at most ``max_rearms`` times, after
which the next fault ends in SAFE_STOP. On command, :meth:`SafetySupervisor.request_rearm`
re-arms from FAULT or SAFE_STOP when the cause is gone (fresh heartbeats from both drives)
and :meth:`SafetySupervisor.disarm` stops from any armed state without a fault. All times
are passed in, in the loop's clock s.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from firmware_py.core.config import ConfigError, choice, rng
from hal.interface import DriveSet
from hal.odrive.firmware import AxisState

__all__ = ["Fault", "FaultKind", "LoopFigures", "SafetyConfig", "SafetyState",
           "SafetySupervisor"]


class SafetyState(StrEnum):
    INIT = "INIT"
    CONNECTING = "CONNECTING"
    ARMING = "ARMING"
    RUNNING = "RUNNING"
    FAULT = "FAULT"
    SAFE_STOP = "SAFE_STOP"


class FaultKind(StrEnum):
    DRIVE_ERROR = "drive_error"
    AXIS_STATE = "axis_state"
    HEARTBEAT_TIMEOUT = "heartbeat_timeout"
    FEEDBACK_STALE = "feedback_stale"
    FEEDBACK_FROZEN = "feedback_frozen"
    NONFINITE_STATE = "nonfinite_state"
    NONFINITE_OUTPUT = "nonfinite_output"
    OVERRUNS = "overruns"
    BUS_ERROR = "bus_error"
    CONNECT_FAILED = "connect_failed"
    ARM_FAILED = "arm_failed"
    ENCODER_JUMP = "encoder_jump"
    FEEDBACK_IMPLAUSIBLE = "feedback_implausible"
    FOREIGN_MASTER = "foreign_master"
    SECOND_SOURCE = "second_source"


# A member read through its enum class (``SafetyState.RUNNING``) goes through the enum
# metaclass: about 0.2 us in CPython 3.11, as much as a dozen plain comparisons. The
# per-cycle checks compare against these module constants instead.
_RUNNING = SafetyState.RUNNING
_FAULT = SafetyState.FAULT
#: The four second-source rate buckets, in the order their faults are recorded: (wheel,
#: kind), kind 0 = heartbeats, 1 = encoder estimates.
_BUCKETS = ((0, 0), (0, 1), (1, 0), (1, 1))
_BUCKET_NAMES = ("heartbeats", "encoder estimates")


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """Fault thresholds and the recovery policy (section ``safety`` of the daemon file)."""

    #: A drive whose last heartbeat is older than this is lost, s.
    heartbeat_timeout_s: float = field(default=0.25, metadata=rng(0.0, 60.0, lo_open=True))
    #: Feedback older than this many control periods is stale.
    feedback_stale_periods: int = field(default=5, metadata=rng(1, 1_000_000))
    #: Fault after this many new encoder messages in a row with bit-identical values while
    #: the wheel is under torque; 0 = off.
    feedback_frozen_count: int = field(default=50, metadata=rng(0, 1_000_000))
    #: The torque [Nm] from which a wheel counts as commanded for ``feedback_frozen_count``.
    feedback_frozen_min_torque_nm: float = field(default=0.02, metadata=rng(0.0, 1e3))
    #: Real time: fault when more overruns than this happen in a row.
    max_consecutive_overruns: int = field(default=5, metadata=rng(0, 1_000_000))
    #: Real time: fault when one late cycle made the loop skip more deadlines than this
    #: (a single long stall); 0 = off.
    max_missed_deadlines: int = field(default=25, metadata=rng(0, 1_000_000))
    #: Real time: fault when one period lasts longer than this, s; 0 = off.
    max_period_s: float = field(default=0.1, metadata=rng(0.0, 60.0))
    #: Fastest plausible wheel, turns/s: a larger position step between two encoder
    #: messages is a discontinuity (``encoder_jump``); 0 = off.
    max_wheel_speed_turns_s: float = field(default=50.0, metadata=rng(0.0, 1e6))
    #: Heartbeats and encoder estimates of a node may arrive this much faster than the
    #: drive sends them (0.5 = 50 %) before it is a ``second_source`` fault ...
    frame_rate_margin: float = field(default=0.5, metadata=rng(0.0, 100.0))
    #: ... plus this many messages early (jitter) ...
    frame_rate_burst: int = field(default=4, metadata=rng(1, 1_000_000))
    #: ... averaged over this long, s: a sender that stalled and catches up sends a burst
    #: (up to ``frame_rate_margin`` x this window of messages at once).
    frame_rate_window_s: float = field(default=0.5, metadata=rng(0.0, 60.0))
    #: Plausible DC bus voltage, V (ODrive: undervoltage trip 8 V, 56 V boards trip near
    #: 60 V); outside is ``feedback_implausible``.
    bus_voltage_min_v: float = field(default=8.0, metadata=rng(0.0, 1000.0))
    bus_voltage_max_v: float = field(default=60.0, metadata=rng(0.0, 1000.0))
    #: Motor torque constant, Nm/A (ODrive: 8.27 / KV; the SIL's 270 KV motor: 0.0306).
    torque_constant_nm_per_a: float = field(default=8.27 / 270.0,
                                            metadata=rng(0.0, 100.0, lo_open=True))
    #: |Iq| and |bus current| above this many times torque limit / torque constant are
    #: ``feedback_implausible``.
    current_margin: float = field(default=1.5, metadata=rng(1.0, 1000.0))
    #: Fault when the transport counted more bus errors than this since arming.
    max_bus_errors: int = field(default=0, metadata=rng(0, 1_000_000))
    #: Fault when a drive leaves closed-loop control while RUNNING.
    require_closed_loop: bool = True
    #: The axis state meaning closed-loop control (ODrive: 8).
    closed_loop_state: int = field(default=int(AxisState.CLOSED_LOOP_CONTROL), metadata=rng(0, 255))
    #: What to do after a fault: stay stopped (``none``) or re-arm (``rearm``).
    recovery: str = field(default="none", metadata=choice("none", "rearm"))
    #: Wait this long after requesting IDLE before re-arming, s.
    rearm_delay_s: float = field(default=1.0, metadata=rng(0.0, 3600.0))
    #: Re-arm at most this many times in the daemon's life.
    max_rearms: int = field(default=3, metadata=rng(0, 1_000_000))

    def validate(self, source: str, prefix: str) -> None:
        if not self.bus_voltage_min_v < self.bus_voltage_max_v:
            key = f"{prefix}.bus_voltage_min_v" if prefix else "bus_voltage_min_v"
            raise ConfigError(source, key, f"{self.bus_voltage_min_v:g} is not below "
                              f"bus_voltage_max_v ({self.bus_voltage_max_v:g}); allowed "
                              f"[0.0, bus_voltage_max_v)")


@dataclass(frozen=True, slots=True)
class Fault:
    """One detected fault.

    Attributes:
        kind: what went wrong.
        wheel: 0 right, 1 left, or None when not wheel-specific.
        figures: the numbers behind it (ages in s, counts, error bits ...).
        t_s: when it was detected, loop clock s.
        message: one readable line.
    """

    kind: FaultKind
    wheel: int | None
    figures: dict[str, float]
    t_s: float
    message: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (for telemetry and logs)."""
        return {"kind": self.kind.value, "wheel": self.wheel, "figures": dict(self.figures),
                "t_s": self.t_s, "message": self.message}


@dataclass(slots=True)
class LoopFigures:
    """What the loop tells the supervisor each cycle.

    Attributes:
        period_s: nominal control period, s.
        consecutive_overruns: overruns in a row up to this cycle.
        last_tau_nm: torques written in the previous cycle (right, left), Nm.
    """

    period_s: float
    consecutive_overruns: int = 0
    #: The torques written in the previous cycle (right, left), Nm.
    last_tau_nm: tuple[float, float] = (0.0, 0.0)
    #: The loop runs on the wall clock (False in lockstep: timing limits do not apply).
    realtime: bool = True
    #: Deadlines skipped just before this cycle.
    missed_deadlines: int = 0
    #: The measured length of the period that ended with this cycle, s.
    measured_period_s: float = 0.0


_WHEEL = ("right", "left")
#: No wheel turns this far in the daemon's life (a billion turns), turns.
MAX_POSITION_TURNS = 1e9


class SafetySupervisor:
    """See the module doc. Attributes of interest:

    Attributes:
        state: the current :class:`SafetyState`.
        torque_allowed: the verdict of the latest ``check`` / ``check_output``.
        idle_pending: the loop must write zero torque and then request IDLE.
        faults: the most recent faults (bounded), oldest first; ``fault_count`` counts all.
        rearms: re-arms done so far.
        stop_requested: :meth:`request_stop` was called.
        transitions: recent ``(t_s, from, to, reason)``.
    """

    # Slots: an instance with this many attributes would lose CPython's compact (shared
    # keys) instance dict, and every attribute read of the per-cycle checks would become a
    # dict lookup.
    __slots__ = ("cfg", "current_limit_a", "_rate_seq", "_rate_tokens", "_rate_t",
                 "_rate_t_prev", "_rate_full", "_rate_period", "_refill", "_conflicts_seen",
                 "_el_seen", "too_fast", "state", "torque_allowed", "idle_pending", "faults",
                 "fault_count", "rearms", "stop_requested", "transitions", "idle_at_s",
                 "running_since_s", "_bus_base", "_foreign_base", "_fb_last_stamp",
                 "_fb_last_pos", "_fb_last_vel", "_fb_same", "_fb_prev_stamp", "_fb_prev_pos",
                 "_fb_prev_seq", "_fb_last_seq", "_pending", "odometry_hold", "state_since_s")

    def __init__(self, cfg: SafetyConfig | None = None, history: int = 64, *,
                 torque_limit_nm: float = 0.0) -> None:
        self.cfg = cfg or SafetyConfig()
        #: Largest plausible |Iq| and |bus current|, A (inf: no torque limit given).
        self.current_limit_a = (self.cfg.current_margin * torque_limit_nm
                                / self.cfg.torque_constant_nm_per_a
                                if torque_limit_nm > 0.0 else math.inf)
        # The second-source rate check: per bucket (see _BUCKETS) the frame count seen
        # (-1: not yet seen while RUNNING), the tokens left and when they were counted;
        # the time of the previous screened cycle; the conflict counts seen (heartbeats
        # right, left, then encoder estimates right, left; None: not yet seen while
        # RUNNING); electrical readings seen.
        self._rate_seq = [-1, -1, -1, -1]
        self._rate_tokens = [0.0, 0.0, 0.0, 0.0]
        self._rate_t = [0.0, 0.0, 0.0, 0.0]
        self._rate_t_prev = math.nan
        # ... and its cap, for the drive period it was worked out for; the refill rate
        self._rate_full = [0.0, 0.0, 0.0, 0.0]
        self._rate_period = [math.nan, math.nan, math.nan, math.nan]
        self._refill = 1.0 + self.cfg.frame_rate_margin
        self._conflicts_seen: list[int] | None = None
        self._el_seen = [0, 0]
        #: Times a node's frames were found faster than its drive sends them (telemetry:
        #: ``faults.rate_violations``).
        self.too_fast = 0
        self.state = SafetyState.INIT
        self.torque_allowed = False
        self.idle_pending = False
        self.faults: deque[Fault] = deque(maxlen=history)
        self.fault_count = 0
        self.rearms = 0
        self.stop_requested = False
        self.transitions: deque[tuple[float, str, str, str]] = deque(maxlen=history)
        self.idle_at_s = math.nan
        self.running_since_s = math.nan
        self._bus_base: int | None = None
        self._foreign_base: int | None = None
        # per wheel: stamp and values of the last encoder message seen, identical repeats
        self._fb_last_stamp = [math.nan, math.nan]
        self._fb_last_pos = [math.nan, math.nan]
        self._fb_last_vel = [math.nan, math.nan]
        self._fb_same = [0, 0]
        # per wheel: stamp and position of the last encoder message screened
        self._fb_prev_stamp = [math.nan, math.nan]
        self._fb_prev_pos = [math.nan, math.nan]
        # per wheel: ``seq`` of the last encoder message screened / checked for freezing (a
        # new message may carry an equal stamp: receive times are clamped monotonic)
        self._fb_prev_seq = [-1, -1]
        self._fb_last_seq = [-1, -1]
        self._pending: list[Fault] = []
        #: An encoder discontinuity was seen: the odometry is held until a re-arm.
        self.odometry_hold = False
        #: Loop clock time of the latest state change, s.
        self.state_since_s = math.nan

    # ------------------------------------------------------------------ transitions

    def _go(self, t_s: float, to: SafetyState, reason: str) -> None:
        if to is not self.state:
            self.transitions.append((t_s, self.state.value, to.value, reason))
            self.state = to
            self.state_since_s = t_s

    @property
    def last_transition(self) -> tuple[float, str, str, str] | None:
        """``(t_s, from, to, reason)`` of the latest state change."""
        return self.transitions[-1] if self.transitions else None

    @property
    def last_fault(self) -> Fault | None:
        return self.faults[-1] if self.faults else None

    def _record(self, f: Fault) -> None:
        self.faults.append(f)
        self.fault_count += 1

    def _enter_fault(self, t_s: float, found: Sequence[Fault]) -> None:
        for f in found:
            self._record(f)
        self.torque_allowed = False
        self.idle_pending = True
        self.running_since_s = math.nan
        self._go(t_s, SafetyState.FAULT, found[0].kind.value)

    def begin_connect(self, t_s: float) -> None:
        """INIT -> CONNECTING."""
        self._require(SafetyState.INIT, SafetyState.SAFE_STOP)
        self.torque_allowed = False
        self._go(t_s, SafetyState.CONNECTING, "connect")

    def connected(self, t_s: float) -> None:
        """CONNECTING -> ARMING (both drives seen)."""
        self._require(SafetyState.CONNECTING)
        self._go(t_s, SafetyState.ARMING, "connected")

    def connect_failed(self, t_s: float, message: str) -> None:
        """CONNECTING -> SAFE_STOP with a ``connect_failed`` fault (nothing was armed)."""
        self._record(Fault(FaultKind.CONNECT_FAILED, None, {}, t_s, message))
        self.torque_allowed = False
        self._go(t_s, SafetyState.SAFE_STOP, FaultKind.CONNECT_FAILED.value)

    def armed(self, t_s: float, bus_errors: int | None = None) -> None:
        """ARMING -> RUNNING (both drives confirmed in closed loop); ``bus_errors`` is the
        transport's bus-error count now (the baseline; default: at the first check)."""
        self._require(SafetyState.ARMING)
        self._bus_base = bus_errors
        self._foreign_base = None
        self.running_since_s = t_s
        self._fb_same = [0, 0]
        self._pending.clear()
        self._rate_seq = [-1, -1, -1, -1]
        self._conflicts_seen = None
        self._go(t_s, SafetyState.RUNNING, "armed")

    def arm_failed(self, t_s: float, message: str) -> None:
        """ARMING -> FAULT with an ``arm_failed`` fault; IDLE is requested again."""
        self._require(SafetyState.ARMING)
        self._enter_fault(t_s, [Fault(FaultKind.ARM_FAILED, None, {}, t_s, message)])

    def _require(self, *states: SafetyState) -> None:
        if self.state not in states:
            allowed = ", ".join(s.value for s in states)
            raise RuntimeError(f"safety: not allowed in state {self.state.value} "
                               f"(needs {allowed})")

    def request_stop(self, t_s: float, reason: str = "stop requested") -> None:
        """Any state -> SAFE_STOP: zero torque from now on, IDLE requested if armed."""
        self.stop_requested = True
        self.torque_allowed = False
        if self.state in (SafetyState.ARMING, SafetyState.RUNNING, SafetyState.FAULT):
            self.idle_pending = True
        self._go(t_s, SafetyState.SAFE_STOP, reason)

    def report(self, t_s: float, kind: FaultKind, message: str, wheel: int | None = None,
               **figures: float) -> None:
        """A fault found by the loop itself (e.g. a transport exception): while RUNNING it
        enters FAULT at once (torque off, IDLE pending); in any other state the drives are
        not driven anyway and it is only recorded."""
        f = Fault(kind, wheel, dict(figures), t_s, message)
        if self.state is SafetyState.RUNNING:
            self._enter_fault(t_s, [f])
        else:
            self._record(f)

    def idle_requested(self, t_s: float) -> None:
        """The loop wrote zero torque and requested IDLE."""
        self.idle_pending = False
        self.idle_at_s = t_s
        if self.state is SafetyState.FAULT and not self._can_rearm():
            self._go(t_s, SafetyState.SAFE_STOP,
                     "no recovery" if self.cfg.recovery == "none" else "re-arms used up")

    def _can_rearm(self) -> bool:
        return (self.cfg.recovery == "rearm" and self.rearms < self.cfg.max_rearms
                and not self.stop_requested)

    def request_rearm(self, t_s: float, drives: DriveSet) -> str | None:
        """A re-arm on command: None (state ARMING; the loop clears errors and arms) when
        allowed, else the reason why not. Allowed from FAULT (after IDLE was requested)
        and SAFE_STOP, unless the daemon is stopping, when both drives' heartbeats are
        fresh (the cause of a lost drive is gone; latched drive errors are cleared by the
        arming itself)."""
        if self.stop_requested:
            return "the daemon is stopping"
        if self.state is SafetyState.RUNNING:
            return "already RUNNING"
        if self.state not in (SafetyState.FAULT, SafetyState.SAFE_STOP) or self.idle_pending:
            return f"state {self.state.value}: nothing to re-arm yet"
        for i in (0, 1):
            age = t_s - drives.status[i].stamp_s
            if not age <= self.cfg.heartbeat_timeout_s:
                return (f"{_WHEEL[i]} drive heartbeat is {age:.2f} s old (limit "
                        f"{self.cfg.heartbeat_timeout_s:g} s): the drive is not answering")
        self.rearms += 1
        self._go(t_s, SafetyState.ARMING, "re-arm on command")
        return None

    def disarm(self, t_s: float, reason: str = "disarm on command") -> bool:
        """Stop driving without a fault: zero torque, IDLE requested, SAFE_STOP (from which
        :meth:`request_rearm` arms again). False when nothing was armed."""
        if self.state not in (SafetyState.ARMING, SafetyState.RUNNING, SafetyState.FAULT):
            return False
        self.torque_allowed = False
        self.idle_pending = True
        self.running_since_s = math.nan
        self._go(t_s, SafetyState.SAFE_STOP, reason)
        return True

    def screen_feedback(self, t_s: float, drives: DriveSet, gaps_count: bool = True) -> bool:
        """Before the odometry uses this cycle's feedback: False on a discontinuity, in any
        state. The odometry is then held (:attr:`odometry_hold`) until a re-arm resets it;
        while RUNNING the discontinuity is an ``encoder_jump`` fault of this cycle's
        :meth:`check`. A discontinuity is

        * a position step between two messages of one wheel larger than
          ``max_wheel_speed_turns_s`` times their interval (plus one 10 ms message period
          and 0.01 turns): a jump no wheel speed explains;
        * outside RUNNING (inside, a silence is a ``feedback_stale`` fault first), feedback
          resuming after a silence longer than ``heartbeat_timeout_s``: the source was lost
          (a rebooted drive, a new SIL target), so nothing it says next can be integrated
          onto the old pose. ``gaps_count`` False turns this off for a cycle (lockstep: a
          wall-clock gap with no missed SYNC answer is the host's own stall, not a loss).
        """
        ok = self._screen_sources(t_s, drives) & self._screen_electrical(t_s, drives)
        vmax = self.cfg.max_wheel_speed_turns_s
        if vmax <= 0.0:
            return ok
        running = self.state is _RUNNING
        prev_stamp, prev_pos, prev_seq = self._fb_prev_stamp, self._fb_prev_pos, self._fb_prev_seq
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
                if self.odometry_hold and not running:
                    continue
                self.odometry_hold = True
                self._fault_now(Fault(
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
            self._encoder_jump(t_s, i, step, limit, dt, lost)
            ok = False
        return ok

    def _encoder_jump(self, t_s: float, i: int, step: float, limit: float, dt: float,
                      lost: bool) -> None:
        """Wheel ``i``'s feedback is discontinuous (a jump, or ``lost`` and resumed): hold
        the odometry, and a fault (one per discontinuity while not RUNNING)."""
        if self.odometry_hold and self.state is not _RUNNING:
            return  # already held: one record per discontinuity, not one per frame
        self.odometry_hold = True
        if lost:
            why = (f"{_WHEEL[i]} feedback resumed after a {dt:.2f} s gap (step "
                   f"{step:.3g} turns): odometry held until re-arm")
        else:
            why = (f"{_WHEEL[i]} encoder jumped {step:.3g} turns in {dt:.4f} s (at most "
                   f"{limit:.3g}): odometry held until re-arm")
        self._fault_now(Fault(FaultKind.ENCODER_JUMP, i,
                              {"step_turns": step, "limit_turns": limit, "dt_s": dt}, t_s,
                              why))

    def _fault_now(self, f: Fault) -> None:
        """A fault found while screening: this cycle's :meth:`check` enters FAULT."""
        (self._pending.append if self.state is _RUNNING else self._record)(f)

    def _screen_sources(self, t_s: float, drives: DriveSet) -> bool:
        """RUNNING only: one source per node (see ``second_source`` in the module doc).
        False when a wheel's frames of this cycle came from a second sender.

        The rate check is one token bucket per wheel and kind (:data:`_BUCKETS`), capped at
        ``frame_rate_burst`` plus ``frame_rate_margin`` x ``frame_rate_window_s`` of
        messages and refilled at ``1 + frame_rate_margin`` messages per period of the
        drive. A bucket is touched only on cycles that bring new messages of its kind
        (:meth:`_take_tokens`): on the others it cannot run dry, only refill up to its cap,
        and that refill is added when its next messages come, capped as of the cycle
        before them, which is what a per-cycle update gives.
        """
        if self.state is not _RUNNING:
            return True
        s0, s1 = drives.status
        f0, f1 = drives.feedback
        ok = True
        seen = self._conflicts_seen
        if seen is None:
            self._conflicts_seen = [s0.conflicts, s1.conflicts, f0.conflicts, f1.conflicts]
        elif (s0.conflicts != seen[0] or s1.conflicts != seen[1] or f0.conflicts != seen[2]
              or f1.conflicts != seen[3]):
            ok = self._conflict_faults(t_s, drives)
        t_prev, self._rate_t_prev = self._rate_t_prev, t_s
        hb, fb = drives.heartbeat_period_s, drives.feedback_period_s
        rseq, tokens, full, times, periods = (self._rate_seq, self._rate_tokens,
                                              self._rate_full, self._rate_t, self._rate_period)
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
            ok = self._take_tokens(b, seq, period, t_s, t_prev) and ok
        return ok

    def _conflict_faults(self, t_s: float, drives: DriveSet) -> bool:
        """The conflict counts changed since the previous cycle: a ``second_source`` fault
        per wheel whose count grew; False when one did."""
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
                self._fault_now(Fault(FaultKind.SECOND_SOURCE, i,
                                      {"heartbeat_conflicts": hb, "feedback_conflicts": fb},
                                      t_s, f"{_WHEEL[i]} node: {what} in one cycle: a "
                                           "second sender on its ID"))
        return ok

    def _take_tokens(self, b: int, seq: int, period: float, t_s: float, t_prev: float
                     ) -> bool:
        """Rate bucket ``b`` on a cycle at ``t_s`` whose messages bring its count to
        ``seq`` (``t_prev``: the previous screened cycle); False when they came faster than
        the drive sends them (a ``second_source`` fault of this cycle)."""
        if period != self._rate_period[b]:  # the bucket's cap, for this drive period
            cfg = self.cfg
            self._rate_period[b] = period
            self._rate_full[b] = cfg.frame_rate_burst + cfg.frame_rate_margin * (
                cfg.frame_rate_window_s / period)
        full = self._rate_full[b]
        seqs, times = self._rate_seq, self._rate_t
        seq0, tokens, t0 = seqs[b], self._rate_tokens[b], times[b]
        seqs[b] = seq
        times[b] = t_s
        if seq0 < 0:  # the first cycle RUNNING: a full bucket
            self._rate_tokens[b] = full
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
            self._rate_tokens[b] = full if full < tokens else tokens
            return True
        self.too_fast += 1
        self._rate_tokens[b] = full
        i, kind = _BUCKETS[b]
        cfg = self.cfg
        self._fault_now(Fault(
            FaultKind.SECOND_SOURCE, i, {"messages": new, "period_s": period, "excess": -tokens},
            t_s, f"{_WHEEL[i]} node: {_BUCKET_NAMES[kind]} arrive faster than the drive sends "
                 f"them (one per {period * 1e3:g} ms, {cfg.frame_rate_margin:.0%} margin over "
                 f"{cfg.frame_rate_window_s:g} s, {cfg.frame_rate_burst} early): a second "
                 "sender on its ID"))
        return False

    def _screen_electrical(self, t_s: float, drives: DriveSet) -> bool:
        """RUNNING only: new electrical readings within bounds (module doc); False when
        one is not (a ``feedback_implausible`` fault of this cycle)."""
        seen = self._el_seen
        e0, e1 = drives.electrical
        if e0.seq == seen[0] and e1.seq == seen[1]:
            return True  # nothing new (the readings are polled at a low rate)
        ok = True
        cfg = self.cfg
        for i in (0, 1):
            el = drives.electrical[i]
            if el.seq == seen[i]:
                continue
            seen[i] = el.seq
            if self.state is not _RUNNING:
                continue
            why = ""
            v = el.bus_voltage_v
            if not math.isnan(v) and not cfg.bus_voltage_min_v <= v <= cfg.bus_voltage_max_v:
                why = (f"bus voltage {v:.4g} V outside [{cfg.bus_voltage_min_v:g}, "
                       f"{cfg.bus_voltage_max_v:g}] V")
            else:
                for name, a in (("Iq setpoint", el.iq_setpoint_a),
                                ("Iq measured", el.iq_measured_a),
                                ("bus current", el.bus_current_a)):
                    if not math.isnan(a) and not (math.isfinite(a)
                                                  and abs(a) <= self.current_limit_a):
                        why = (f"{name} {a:.4g} A beyond {self.current_limit_a:.4g} A "
                               f"({cfg.current_margin:g} x torque limit / torque constant)")
                        break
            if why:
                ok = False
                self._fault_now(Fault(FaultKind.FEEDBACK_IMPLAUSIBLE, i,
                                      {"bus_voltage_v": v, "bus_current_a": el.bus_current_a,
                                       "iq_setpoint_a": el.iq_setpoint_a,
                                       "iq_measured_a": el.iq_measured_a,
                                       "current_limit_a": self.current_limit_a}, t_s,
                                      f"{_WHEEL[i]} drive: {why}"))
        return ok

    def release_odometry(self) -> bool:
        """At a re-arm: True when the odometry was held and must be reset now."""
        held, self.odometry_hold = self.odometry_hold, False
        self._fb_prev_stamp = [math.nan, math.nan]
        self._fb_prev_pos = [math.nan, math.nan]
        return held

    def poll_recovery(self, t_s: float) -> bool:
        """True (and state ARMING) when the loop should clear errors and re-arm now."""
        if (self.state is not _FAULT or self.idle_pending
                or not self._can_rearm() or t_s - self.idle_at_s < self.cfg.rearm_delay_s):
            return False
        self.rearms += 1
        self._go(t_s, SafetyState.ARMING, f"re-arm {self.rearms}/{self.cfg.max_rearms}")
        return True

    # ------------------------------------------------------------------ per cycle

    def check(self, t_s: float, drives: DriveSet, values: Sequence[float] = (),
              loop: LoopFigures | None = None) -> bool:
        """Fault checks of one cycle (see the module doc); True = torque allowed.

        ``values`` are further state figures that must be finite (pose, body speeds);
        the wheel feedback in ``drives`` is always checked.
        """
        if self.state is not _RUNNING:
            self.torque_allowed = False
            return False
        found = self._pending  # the screens' faults of this cycle come first
        self._faults_in(t_s, drives, values, loop, found)
        if found:
            self._pending = []
            self._enter_fault(t_s, found)
            return False
        self.torque_allowed = True
        return True

    def check_output(self, t_s: float, tau_r_nm: float, tau_l_nm: float,
                     ok: bool = True) -> bool:
        """The controller's torques (Nm) must be finite (``ok`` False = the torque guard
        found a non-finite value); True = torque allowed."""
        if not self.torque_allowed or self.state is not _RUNNING:
            self.torque_allowed = False
            return False
        if ok and math.isfinite(tau_r_nm) and math.isfinite(tau_l_nm):
            return True
        self._enter_fault(t_s, [Fault(FaultKind.NONFINITE_OUTPUT, None,
                                      {"tau_r_nm": tau_r_nm, "tau_l_nm": tau_l_nm}, t_s,
                                      "non-finite torque output from the controller")])
        return False

    def gate(self, tau_r_nm: float, tau_l_nm: float) -> tuple[float, float]:
        """The torques to write: as given when allowed, else (0, 0)."""
        if self.torque_allowed:
            return tau_r_nm, tau_l_nm
        return 0.0, 0.0

    def _frozen(self, i: int, drives: DriveSet, loop: LoopFigures) -> bool:
        """Count wheel ``i``'s new encoder messages that repeat the previous one exactly
        while the wheel was under torque; True once ``feedback_frozen_count`` is reached."""
        fb = drives.feedback[i]
        stamp, pos, vel = fb.stamp_s, fb.pos_turns, fb.vel_turns_s
        if stamp == self._fb_last_stamp[i] and fb.seq == self._fb_last_seq[i]:
            return False  # no new message this cycle
        self._fb_last_seq[i] = fb.seq
        if (pos == self._fb_last_pos[i] and vel == self._fb_last_vel[i]
                and abs(loop.last_tau_nm[i]) >= self.cfg.feedback_frozen_min_torque_nm):
            self._fb_same[i] += 1
        else:
            self._fb_same[i] = 0
        self._fb_last_stamp[i], self._fb_last_pos[i], self._fb_last_vel[i] = stamp, pos, vel
        return self._fb_same[i] >= self.cfg.feedback_frozen_count

    def _timing_faults(self, t_s: float, loop: LoopFigures, found: list[Fault]) -> None:
        """Real time: the loop's timing limits; faults are appended to ``found``."""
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

    def _faults_in(self, t_s: float, drives: DriveSet, values: Sequence[float],
                   loop: LoopFigures | None, found: list[Fault]) -> None:
        """The checks of :meth:`check`; faults are appended to ``found``, in a fixed order."""
        cfg = self.cfg
        # Ages count from the start of RUNNING at the earliest: what arrived while
        # connecting and arming may carry the stamp of an earlier clock reading.
        since = self.running_since_s
        if not math.isfinite(since):
            since = -math.inf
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
        if loop is not None:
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
                                       {"messages": self._fb_same[i],
                                        "pos_turns": fb.pos_turns, "vel_turns_s": fb.vel_turns_s,
                                        "tau_nm": loop.last_tau_nm[i]}, t_s,
                                       f"{_WHEEL[i]} feedback unchanged in {self._fb_same[i]} "
                                       f"messages under {loop.last_tau_nm[i]:.3f} Nm"))
            if loop.realtime:
                self._timing_faults(t_s, loop, found)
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
        stats = drives.stats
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
        if new > cfg.max_bus_errors:
            found.append(Fault(FaultKind.BUS_ERROR, None,
                               {"bus_errors": new, "limit": cfg.max_bus_errors}, t_s,
                               f"{new} bus errors since arming"))
