"""Safety supervisor of the control daemon: a pure state machine (no I/O, no clock).

States and transitions: every edge the supervisor may take, and no other (the table
:data:`TRANSITIONS`; ``FROM --event--> TO (the methods that take it)``)::

    INIT        --connect-->           CONNECTING  (begin_connect)
    SAFE_STOP   --connect-->           CONNECTING  (begin_connect)
    CONNECTING  --connected-->         ARMING      (connected)
    CONNECTING  --connect_failed-->    SAFE_STOP   (connect_failed)
    ARMING      --armed-->             RUNNING     (armed)
    ARMING      --arm_failed-->        FAULT       (arm_failed)
    RUNNING     --fault-->             FAULT       (check, check_output, report)
    FAULT       --no_recovery-->       SAFE_STOP   (idle_requested)
    FAULT       --rearm-->             ARMING      (poll_recovery)
    FAULT       --rearm_on_command-->  ARMING      (request_rearm)
    SAFE_STOP   --rearm_on_command-->  ARMING      (request_rearm)
    ARMING      --disarm-->            SAFE_STOP   (disarm)
    RUNNING     --disarm-->            SAFE_STOP   (disarm)
    FAULT       --disarm-->            SAFE_STOP   (disarm)
    INIT        --stop-->              SAFE_STOP   (request_stop)
    CONNECTING  --stop-->              SAFE_STOP   (request_stop)
    ARMING      --stop-->              SAFE_STOP   (request_stop)
    RUNNING     --stop-->              SAFE_STOP   (request_stop)
    FAULT       --stop-->              SAFE_STOP   (request_stop)
    SAFE_STOP   --stop-->              SAFE_STOP   (request_stop)

The state changes in one place, along an edge of the table; an event the table does not
list for the current state raises :class:`IllegalTransition` (a ``RuntimeError``), before
anything else changes. ``begin_connect``, ``connected``, ``connect_failed``, ``armed`` and
``arm_failed`` are told what happened: called in another state they raise. The others ask
the table first and answer as documented when it has no edge for them (``check`` and
``check_output``: no torque; ``report``: the fault only recorded; ``idle_requested``: the
acknowledgement only; ``poll_recovery`` / ``disarm``: False; ``request_rearm``: why not);
they also decline an edge whose condition does not hold (no fault found, the re-arm delay
not over, ...). The last edge keeps SAFE_STOP: a stop request there is recorded
(:attr:`SafetySupervisor.stop_requested`) without a transition.

Every cycle the loop calls :meth:`SafetySupervisor.screen_feedback` and then
:meth:`SafetySupervisor.check` after reading the drives, with the time, the drive state and
the loop figures; ``check`` returns whether torque is allowed this cycle.
:meth:`SafetySupervisor.check_output` does the same for the controller's output
(``nonfinite_output``: NaN or inf in the torques). The supervisor asks its fault detectors
(one job each; every fault becomes a typed :class:`Fault` record) and decides:

* in ``check``, while RUNNING (:mod:`firmware_py.daemon.safety_detectors`): the
  heartbeats (``drive_error``, ``axis_state``, ``heartbeat_timeout``), the feedback's
  liveness (``feedback_stale``, ``feedback_frozen``), the loop's timing in real time
  (``overruns``), finite state (``nonfinite_state``), another master on the bus
  (``foreign_master``) and the bus-error count since arming (``bus_error``; the loop also
  reports transport exceptions, :meth:`SafetySupervisor.report`);
* in ``screen_feedback``, before the odometry uses the feedback
  (:mod:`firmware_py.daemon.safety_screens`): a second sender on a node's ID
  (``second_source``) and electrical readings out of bounds (``feedback_implausible``),
  while RUNNING; an impossible estimate (``feedback_implausible``) or a discontinuity
  (``encoder_jump``), in any state, after which the odometry is held
  (:attr:`SafetySupervisor.odometry_hold`) until a re-arm releases it. While RUNNING what
  a screen finds is a fault of this cycle's ``check``; outside, it is only recorded.

THE RULE: on any fault the next write is zero torque, then IDLE is requested, within the
same cycle. The supervisor enforces the first half (``check`` returns False and
:meth:`SafetySupervisor.gate` zeroes the torques) and asks for the second
(:attr:`SafetySupervisor.idle_pending`); the loop writes the zero torques, requests IDLE
and acknowledges with :meth:`SafetySupervisor.idle_requested`. Then, per ``recovery``:
``none`` -> SAFE_STOP; ``rearm`` -> after ``rearm_delay_s``
:meth:`SafetySupervisor.poll_recovery` says to re-arm (state ARMING), at most
``max_rearms`` times, after which the next fault ends in SAFE_STOP. On command,
:meth:`SafetySupervisor.request_rearm` re-arms from FAULT or SAFE_STOP when the cause is
gone (fresh heartbeats from both drives) and :meth:`SafetySupervisor.disarm` stops from
any armed state without a fault. All times are passed in, in the loop's clock s.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from enum import StrEnum
from types import MappingProxyType

from firmware_py.daemon.safety_detectors import (
    FeedbackLivenessDetector,
    HeartbeatDetector,
    LoopTimingDetector,
    NonfiniteStateDetector,
    TransportCountersDetector,
)
from firmware_py.daemon.safety_screens import (
    ElectricalDetector,
    EncoderContinuityDetector,
    SecondSourceDetector,
)
from firmware_py.daemon.safety_types import (
    MAX_POSITION_TURNS,
    WHEEL_NAMES,
    Fault,
    FaultKind,
    LoopFigures,
    SafetyConfig,
)
from hal.interface import DriveSet

__all__ = ["MAX_POSITION_TURNS", "TRANSITIONS", "Fault", "FaultKind", "IllegalTransition",
           "LoopFigures", "SafetyConfig", "SafetyEvent", "SafetyState", "SafetySupervisor",
           "next_state"]


class SafetyState(StrEnum):
    INIT = "INIT"
    CONNECTING = "CONNECTING"
    ARMING = "ARMING"
    RUNNING = "RUNNING"
    FAULT = "FAULT"
    SAFE_STOP = "SAFE_STOP"


class SafetyEvent(StrEnum):
    """What the supervisor is told or decides; the edges of :data:`TRANSITIONS`."""

    CONNECT = "connect"
    CONNECTED = "connected"
    CONNECT_FAILED = "connect_failed"
    ARMED = "armed"
    ARM_FAILED = "arm_failed"
    FAULT = "fault"
    NO_RECOVERY = "no_recovery"
    REARM = "rearm"
    REARM_ON_COMMAND = "rearm_on_command"
    DISARM = "disarm"
    STOP = "stop"


_S, _E = SafetyState, SafetyEvent
#: ``(from, event) -> to``: the only transitions allowed (the module doc draws them).
TRANSITIONS: Mapping[tuple[SafetyState, SafetyEvent], SafetyState] = MappingProxyType({
    (_S.INIT, _E.CONNECT): _S.CONNECTING,
    (_S.SAFE_STOP, _E.CONNECT): _S.CONNECTING,
    (_S.CONNECTING, _E.CONNECTED): _S.ARMING,
    (_S.CONNECTING, _E.CONNECT_FAILED): _S.SAFE_STOP,
    (_S.ARMING, _E.ARMED): _S.RUNNING,
    (_S.ARMING, _E.ARM_FAILED): _S.FAULT,
    (_S.RUNNING, _E.FAULT): _S.FAULT,
    (_S.FAULT, _E.NO_RECOVERY): _S.SAFE_STOP,
    (_S.FAULT, _E.REARM): _S.ARMING,
    (_S.FAULT, _E.REARM_ON_COMMAND): _S.ARMING,
    (_S.SAFE_STOP, _E.REARM_ON_COMMAND): _S.ARMING,
    (_S.ARMING, _E.DISARM): _S.SAFE_STOP,
    (_S.RUNNING, _E.DISARM): _S.SAFE_STOP,
    (_S.FAULT, _E.DISARM): _S.SAFE_STOP,
    (_S.INIT, _E.STOP): _S.SAFE_STOP,
    (_S.CONNECTING, _E.STOP): _S.SAFE_STOP,
    (_S.ARMING, _E.STOP): _S.SAFE_STOP,
    (_S.RUNNING, _E.STOP): _S.SAFE_STOP,
    (_S.FAULT, _E.STOP): _S.SAFE_STOP,
    (_S.SAFE_STOP, _E.STOP): _S.SAFE_STOP,
})
del _S, _E


class IllegalTransition(RuntimeError):
    """An event that :data:`TRANSITIONS` does not list for the current state.

    Attributes:
        state: the state it came in.
        event: the event.
    """

    def __init__(self, state: SafetyState, event: SafetyEvent) -> None:
        self.state, self.event = state, event
        allowed = ", ".join(s.value for s, e in TRANSITIONS if e is event)
        super().__init__(f"safety: {event.value} not allowed in state {state.value} "
                         f"(needs {allowed})")


def next_state(state: SafetyState, event: SafetyEvent) -> SafetyState:
    """The state ``event`` leads to from ``state``; :class:`IllegalTransition` when the
    table has no such edge."""
    to = TRANSITIONS.get((state, event))
    if to is None:
        raise IllegalTransition(state, event)
    return to


# A member read through its enum class (``SafetyState.RUNNING``) goes through the enum
# metaclass: about 0.2 us in CPython 3.11, as much as a dozen plain comparisons. The
# per-cycle checks compare against these module constants instead.
_RUNNING = SafetyState.RUNNING
_WHEEL = WHEEL_NAMES


class SafetySupervisor:
    """See the module doc: the state, the table's transitions and the decisions; the fault
    detectors find, the supervisor decides. Attributes of interest:

    Attributes:
        state: the current :class:`SafetyState`.
        torque_allowed: the verdict of the latest ``check`` / ``check_output``.
        idle_pending: the loop must write zero torque and then request IDLE.
        faults: the most recent faults (bounded), oldest first; ``fault_count`` counts all.
        rearms: re-arms done so far.
        stop_requested: :meth:`request_stop` was called.
        transitions: recent ``(t_s, from, to, reason)``.
    """

    # Slots: every attribute read of the per-cycle checks is a slot read, not a dict
    # lookup.
    __slots__ = ("cfg", "state", "torque_allowed", "idle_pending", "faults", "fault_count",
                 "rearms", "stop_requested", "transitions", "idle_at_s", "running_since_s",
                 "state_since_s", "odometry_hold", "_pending", "_screened", "_heartbeats",
                 "_feedback", "_timing", "_finite", "_counters", "_second_source",
                 "_electrical", "_encoders")

    def __init__(self, cfg: SafetyConfig | None = None, history: int = 64, *,
                 torque_limit_nm: float = 0.0) -> None:
        self.cfg = cfg = cfg or SafetyConfig()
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
        #: Loop clock time of the latest state change, s.
        self.state_since_s = math.nan
        # What the screens found while RUNNING (this cycle's check enters FAULT on them),
        # and outside RUNNING (recorded at once).
        self._pending: list[Fault] = []
        self._screened: list[Fault] = []
        # the detectors of check ...
        self._heartbeats = HeartbeatDetector(cfg)
        self._feedback = FeedbackLivenessDetector(cfg)
        self._timing = LoopTimingDetector(cfg)
        self._finite = NonfiniteStateDetector()
        self._counters = TransportCountersDetector(cfg)
        # ... and of screen_feedback
        self._second_source = SecondSourceDetector(cfg)
        self._electrical = ElectricalDetector(cfg, torque_limit_nm)
        self._encoders = EncoderContinuityDetector(cfg)
        #: An encoder discontinuity was seen: the odometry is held until a re-arm (what
        #: the encoder screen holds, kept here as a plain attribute: the loop reads it
        #: every cycle; it changes only when that screen finds a discontinuity and at
        #: :meth:`release_odometry`).
        self.odometry_hold = False

    # ------------------------------------------------------------------ what it shows

    @property
    def current_limit_a(self) -> float:
        """Largest plausible |Iq| and |bus current|, A (inf: no torque limit given)."""
        return self._electrical.current_limit_a

    @property
    def too_fast(self) -> int:
        """Times a node's frames were found faster than its drive sends them (telemetry:
        ``faults.rate_violations``)."""
        return self._second_source.too_fast

    @property
    def last_transition(self) -> tuple[float, str, str, str] | None:
        """``(t_s, from, to, reason)`` of the latest state change."""
        return self.transitions[-1] if self.transitions else None

    @property
    def last_fault(self) -> Fault | None:
        return self.faults[-1] if self.faults else None

    # ------------------------------------------------------------------ transitions

    def _allows(self, event: SafetyEvent) -> bool:
        """The table has an edge for ``event`` from the current state."""
        return (self.state, event) in TRANSITIONS

    def _armed(self) -> bool:
        """The drives may be armed: a state that ``disarm`` leaves."""
        return (self.state, SafetyEvent.DISARM) in TRANSITIONS

    def _enter(self, t_s: float, event: SafetyEvent, reason: str) -> None:
        """The one place the state changes: along the table's edge for ``event``."""
        frm = self.state
        to = next_state(frm, event)
        if to is not frm:
            self.transitions.append((t_s, frm.value, to.value, reason))
            self.state = to
            self.state_since_s = t_s

    def _record(self, f: Fault) -> None:
        self.faults.append(f)
        self.fault_count += 1

    def _enter_fault(self, t_s: float, found: Sequence[Fault],
                     event: SafetyEvent = SafetyEvent.FAULT) -> None:
        next_state(self.state, event)  # refused before anything is recorded
        for f in found:
            self._record(f)
        self.torque_allowed = False
        self.idle_pending = True
        self.running_since_s = math.nan
        self._enter(t_s, event, found[0].kind.value)

    def begin_connect(self, t_s: float) -> None:
        """INIT or SAFE_STOP -> CONNECTING."""
        next_state(self.state, SafetyEvent.CONNECT)
        self.torque_allowed = False
        self._enter(t_s, SafetyEvent.CONNECT, "connect")

    def connected(self, t_s: float) -> None:
        """CONNECTING -> ARMING (both drives seen)."""
        self._enter(t_s, SafetyEvent.CONNECTED, "connected")

    def connect_failed(self, t_s: float, message: str) -> None:
        """CONNECTING -> SAFE_STOP with a ``connect_failed`` fault (nothing was armed)."""
        next_state(self.state, SafetyEvent.CONNECT_FAILED)
        self._record(Fault(FaultKind.CONNECT_FAILED, None, {}, t_s, message))
        self.torque_allowed = False
        self._enter(t_s, SafetyEvent.CONNECT_FAILED, FaultKind.CONNECT_FAILED.value)

    def armed(self, t_s: float, bus_errors: int | None = None) -> None:
        """ARMING -> RUNNING (both drives confirmed in closed loop); ``bus_errors`` is the
        transport's bus-error count now (the baseline; default: at the first check)."""
        next_state(self.state, SafetyEvent.ARMED)
        self._counters.reset(bus_errors)
        self.running_since_s = t_s
        self._feedback.reset()
        self._pending.clear()
        self._second_source.reset()
        self._enter(t_s, SafetyEvent.ARMED, "armed")

    def arm_failed(self, t_s: float, message: str) -> None:
        """ARMING -> FAULT with an ``arm_failed`` fault; IDLE is requested again."""
        self._enter_fault(t_s, [Fault(FaultKind.ARM_FAILED, None, {}, t_s, message)],
                          SafetyEvent.ARM_FAILED)

    def request_stop(self, t_s: float, reason: str = "stop requested") -> None:
        """Any state -> SAFE_STOP: zero torque from now on, IDLE requested if armed."""
        self.stop_requested = True
        self.torque_allowed = False
        if self._armed():
            self.idle_pending = True
        self._enter(t_s, SafetyEvent.STOP, reason)

    def report(self, t_s: float, kind: FaultKind, message: str, wheel: int | None = None,
               **figures: float) -> None:
        """A fault found by the loop itself (e.g. a transport exception): while RUNNING it
        enters FAULT at once (torque off, IDLE pending); in any other state the drives are
        not driven anyway and it is only recorded."""
        f = Fault(kind, wheel, dict(figures), t_s, message)
        if self._allows(SafetyEvent.FAULT):
            self._enter_fault(t_s, [f])
        else:
            self._record(f)

    def idle_requested(self, t_s: float) -> None:
        """The loop wrote zero torque and requested IDLE; after a fault without a re-arm
        to come, FAULT -> SAFE_STOP."""
        self.idle_pending = False
        self.idle_at_s = t_s
        if self._allows(SafetyEvent.NO_RECOVERY) and not self._can_rearm():
            self._enter(t_s, SafetyEvent.NO_RECOVERY,
                        "no recovery" if self.cfg.recovery == "none" else "re-arms used up")

    def _can_rearm(self) -> bool:
        return (self.cfg.recovery == "rearm" and self.rearms < self.cfg.max_rearms
                and not self.stop_requested)

    def poll_recovery(self, t_s: float) -> bool:
        """True (and FAULT -> ARMING) when the loop should clear errors and re-arm now."""
        if (not self._allows(SafetyEvent.REARM) or self.idle_pending
                or not self._can_rearm() or t_s - self.idle_at_s < self.cfg.rearm_delay_s):
            return False
        self.rearms += 1
        self._enter(t_s, SafetyEvent.REARM, f"re-arm {self.rearms}/{self.cfg.max_rearms}")
        return True

    def request_rearm(self, t_s: float, drives: DriveSet) -> str | None:
        """A re-arm on command: None (state ARMING; the loop clears errors and arms) when
        allowed, else the reason why not. Allowed from FAULT (after IDLE was requested)
        and SAFE_STOP, unless the daemon is stopping, when both drives' heartbeats are
        fresh (the cause of a lost drive is gone; latched drive errors are cleared by the
        arming itself)."""
        if self.stop_requested:
            return "the daemon is stopping"
        if self.state is _RUNNING:
            return "already RUNNING"
        if not self._allows(SafetyEvent.REARM_ON_COMMAND) or self.idle_pending:
            return f"state {self.state.value}: nothing to re-arm yet"
        for i in (0, 1):
            age = t_s - drives.status[i].stamp_s
            if not age <= self.cfg.heartbeat_timeout_s:
                return (f"{_WHEEL[i]} drive heartbeat is {age:.2f} s old (limit "
                        f"{self.cfg.heartbeat_timeout_s:g} s): the drive is not answering")
        self.rearms += 1
        self._enter(t_s, SafetyEvent.REARM_ON_COMMAND, "re-arm on command")
        return None

    def disarm(self, t_s: float, reason: str = "disarm on command") -> bool:
        """Stop driving without a fault: zero torque, IDLE requested, SAFE_STOP (from which
        :meth:`request_rearm` arms again). False when nothing was armed."""
        if not self._armed():
            return False
        self.torque_allowed = False
        self.idle_pending = True
        self.running_since_s = math.nan
        self._enter(t_s, SafetyEvent.DISARM, reason)
        return True

    def release_odometry(self) -> bool:
        """At a re-arm: True when the odometry was held and must be reset now."""
        held = self._encoders.release()
        self.odometry_hold = False
        return held

    # ------------------------------------------------------------------ per cycle

    def screen_feedback(self, t_s: float, drives: DriveSet, gaps_count: bool = True) -> bool:
        """Before the odometry uses this cycle's feedback: False when it must not (a second
        source, an electrical reading out of bounds, an impossible estimate, a
        discontinuity; see the module doc and :mod:`firmware_py.daemon.safety_screens`).
        While RUNNING what is found is a fault of this cycle's :meth:`check`; outside it
        is recorded now. ``gaps_count`` False: feedback resuming after a silence is not a
        discontinuity this cycle (lockstep: a wall-clock gap with no missed SYNC answer is
        the host's own stall, not a loss)."""
        if self.state is _RUNNING:
            found = self._pending
            ok = (self._second_source.screen(t_s, drives, found)
                  & self._electrical.screen(t_s, drives, True, found))
            if self._encoders.screen(t_s, drives, True, gaps_count, found):
                return ok
            self.odometry_hold = self._encoders.held
            return False
        found = self._screened
        ok = self._electrical.screen(t_s, drives, False, found)
        if not self._encoders.screen(t_s, drives, False, gaps_count, found):
            self.odometry_hold = self._encoders.held
            ok = False
        if found:
            for f in found:
                self._record(f)
            found.clear()
        return ok

    def check(self, t_s: float, drives: DriveSet, values: Sequence[float] = (),
              loop: LoopFigures | None = None) -> bool:
        """Fault checks of one cycle (see the module doc); True = torque allowed.

        ``values`` are further state figures that must be finite (pose, body speeds);
        the wheel feedback in ``drives`` is always checked. The detectors are asked in a
        fixed order, the screens' faults of this cycle first: the first fault names the
        transition.
        """
        if self.state is not _RUNNING:
            self.torque_allowed = False
            return False
        found = self._pending
        since = self.running_since_s
        if not math.isfinite(since):
            since = -math.inf
        self._heartbeats.check(t_s, drives, since, found)
        if loop is not None:
            self._feedback.check(t_s, drives, since, loop, found)
            if loop.realtime:
                self._timing.check(t_s, loop, found)
        self._finite.check(t_s, drives, values, found)
        self._counters.check(t_s, drives.stats, found)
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
