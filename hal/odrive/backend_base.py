"""Logic shared by the ODrive CAN and serial backends, over a handful of transport primitives.

:class:`OdriveDrives` implements the whole :class:`~hal.interface.WheelDrives` contract once:
connect, arm, disarm, estop, the torque command path, lockstep waiting, the direction signs,
the stamps and the statistics. A backend (:mod:`hal.odrive.can_backend`,
:mod:`hal.odrive.serial_backend`)
only moves messages: it implements the ``_tx_*`` primitives (one message to one drive, in the
DRIVE frame) and :meth:`OdriveDrives._rx_once`, which reads what arrived and hands every valid
message to :meth:`OdriveDrives._on_heartbeat` / :meth:`OdriveDrives._on_encoder`.

Frames. The controller works in the WHEEL frame; drive ``i`` (0 = right, 1 = left) turns
``wheel = directions[i] * drive``. Since a direction is +1 or -1 the same sign converts both
ways: commands are sent as ``directions[i] * tau_wheel`` and feedback is stored as
``directions[i] * value_from_drive``. Units: turns, turns/s, Nm.

Clock. Every message is stamped on the caller's clock (the ``now_s`` passed to
:meth:`~OdriveDrives.poll` / :meth:`~OdriveDrives.wait_feedback`, 0.0 before the first call):

* lockstep (``lockstep=True``): with the ``now_s`` of the poll that processed it, as before:
  deterministic on plant time (the feedback awaited is by construction the cycle's);
* real time: with its RECEIVE time. The transport hands each message over with the time it
  was received on its own time base (:meth:`~OdriveDrives._bus_clock`: python-can's
  ``msg.timestamp``, on ``time.time()`` for the virtual, remote and socketcan interfaces;
  serial: the ``time.monotonic()`` at which the reply line's last bytes were read). Each
  poll takes the offset ``now_s - bus_clock()`` and maps ``stamp = rx + offset``, so a frame
  that arrived 300 ms before a late poll is 300 ms old, and a host stall makes the feedback
  stale instead of fresh. A mapped stamp is never later than ``now_s`` (nor earlier than
  the previous stamp of the same kind of that wheel). A receive time that cannot be true
  (non-finite; later than the bus clock now by more than :data:`RX_FUTURE_TOLERANCE_S`;
  older than :data:`RX_MAX_AGE_S`) is never taken as fresh: the message is dropped and
  counted in ``stats.bad_stamps`` (and ``dropped``); a heartbeat's error bits are still
  latched. A transport without receive times (``rx=None``) gets the poll's ``now_s``.

Blocking waits use :func:`time.monotonic` for their own deadlines only.

One source per node. Within one cycle (one poll or wait_feedback) a second heartbeat of a
wheel with another axis state or other error bits, closer to the first than half the
drives' heartbeat period, or an encoder estimate that steps back from the previous one further
than their speeds explain (:meth:`~OdriveDrives._on_encoder`), is counted in
``conflicts`` (the wheel's and ``stats.conflicts``) and stored; the supervisor faults on it.
The expected rates (``DriveSet.heartbeat_period_s`` / ``feedback_period_s``) come from the
bus configuration, for the supervisor's rate check.

Electrical readings. Every ``electrical_every`` cycles (counted in
:meth:`~OdriveDrives.send_torques`, so the request rides on the command path and cannot keep
a watchdog fed on its own) the transport asks both drives for bus voltage/current and Iq
(:meth:`~OdriveDrives._request_electrical`: CAN RTR Get_Bus_Voltage_Current and Get_Iq;
serial ``r vbus_voltage``, ``r ibus``, ``r axisN.motor.current_control.Iq_measured`` in the
next query batch); the answers land in ``DriveSet.electrical`` through
:meth:`~OdriveDrives._on_electrical`. 0 = never.

Watchdog. Drives are fed only by :meth:`~OdriveDrives.send_torques` (and by the explicit
state changes of arm/disarm). In real time (``lockstep=False``) :meth:`~OdriveDrives.arm`
also sends 0 Nm every :data:`_ARM_FEED_S` while it waits for the heartbeat that confirms
CLOSED_LOOP_CONTROL: heartbeats come every 100 ms on an ODrive's defaults, so a drive armed
with a 100 ms watchdog would otherwise trip before the loop's first setpoint reaches it.
Receiving or waiting for feedback never sends anything that could feed a drive's watchdog
(CAN: only the RTR requests of lockstep connect/arm and cycle 0, which the SIL target does
not count as feeds; serial: ``f``/``r`` queries, which do not feed it). The electrical
requests (a 0.5 drive counts any frame to it as a feed) go out from ``send_torques``
only, after the torques: they never outlive the command path.

Lockstep. ``sync(seq)`` sends the transport's SYNC (lockstep mode only) and takes a *mark* of
the feedback received so far; ``wait_feedback`` then blocks until BOTH wheels have feedback
newer than that mark. Before the first sync there is no mark: ``wait_feedback`` lets the
transport ask for feedback (:meth:`~OdriveDrives._request_feedback`: serial always asks; CAN
asks once, in lockstep, for cycle 0) and waits for it; if the transport does not ask, it only
processes what has arrived and returns True. In real-time mode (``lockstep=False``) ``sync``
sends nothing but still takes the mark, so ``wait_feedback`` waits for fresh feedback since
the previous cycle.

Transport failures. Each failed send or receive is counted in ``stats.bus_errors``;
:meth:`~OdriveDrives.send_torques` raises :class:`~hal.errors.BusError` once
``bus_error_limit`` (default :data:`DEFAULT_BUS_ERROR_LIMIT` = 5) consecutive sends, or
consecutive receives, have failed, so that a single hiccup does not stop the loop. No other
method raises for a transport failure (connect/arm then fail by their own timeouts).
"""

from __future__ import annotations

import math
import time
from abc import abstractmethod
from collections.abc import Callable
from typing import Final

from hal.errors import BusError, DriveArmError, DriveConnectError
from hal.interface import WheelDrives
from hal.odrive.firmware import (
    DEFAULT_FW,
    AxisState,
    ControlMode,
    InputMode,
    check_fw,
    describe_axis_error,
)

__all__ = ["DEFAULT_BUS_ERROR_LIMIT", "RX_FUTURE_TOLERANCE_S", "RX_MAX_AGE_S", "WHEEL_NAMES",
           "OdriveDrives", "describe_errors", "electrical_every"]

WHEEL_NAMES: Final = ("right", "left")
DEFAULT_BUS_ERROR_LIMIT: Final = 5
"""Consecutive transport failures (sends, or receives) before send_torques raises BusError."""

_U32_MASK: Final = 0xFFFF_FFFF
#: Longest single block inside the connect/arm loops, s (they re-issue status requests).
_WAIT_SLICE_S: Final = 0.01
#: Zero-torque feed interval while arm() waits for its confirmation (real time only), s.
_ARM_FEED_S: Final = 0.01
#: Pause after a failed blocking receive before the caller retries, s (avoids a busy loop).
_RX_ERROR_BACKOFF_S: Final = 0.001
#: Most messages one drain processes (so a flooded link cannot stall the caller forever).
_MAX_DRAIN: Final = 10_000
#: Largest magnitude a float32 field can carry; bigger torques are treated as non-finite.
_F32_MAX: Final = 3.4028234663852886e38
RX_FUTURE_TOLERANCE_S: Final = 0.005
"""A receive time later than the bus clock now by more than this is not true, s."""
RX_MAX_AGE_S: Final = 60.0
"""A receive time older than this at its poll is absurd, s (a real queue holds less)."""
#: Slack of the encoder contradiction check (f32 rounding, a quantised estimate, the
#: acceleration of a reversal within a burst), turns: 3.6 degrees of a wheel.
_CONFLICT_SLACK_TURNS: Final = 0.01


def electrical_every(poll_s: float, period_s: float) -> int:
    """Cycles between two electrical polls for ``poll_s`` s at ``period_s``; 0 = never."""
    if not poll_s > 0.0:
        return 0
    return max(2, round(poll_s / period_s))

def describe_errors(bits: int, fw: str = DEFAULT_FW) -> str:
    """``0x01000000 (WATCHDOG_TIMER_EXPIRED)``-style text for an axis error word of the
    ODrive firmware line ``fw`` (0.6 by default; the 0.5 bits have other names)."""
    return describe_axis_error(bits, fw)


def _state_name(state: int) -> str:
    try:
        return f"{state} ({AxisState(state).name})"
    except ValueError:
        return str(state)


class OdriveDrives(WheelDrives):
    """Two ODrive axes in torque control, independent of the transport.

    Args:
        node_ids: CAN node ID (or serial axis number) of the right and the left drive.
        directions: +1/-1 per drive: ``wheel = direction * drive``.
        period_s: Nominal control period, s (> 0); informational (``self.period_s``).
        lockstep: SIL lockstep mode: :meth:`sync` sends the transport's SYNC message.
        watchdog_timeout_s: Drive watchdog timeout that :meth:`arm` configures where the
            protocol allows (0 = leave the drives' setting alone).
        bus_error_limit: Consecutive failed sends (or receives) before :meth:`send_torques`
            raises :class:`~hal.errors.BusError` (>= 1).
        heartbeat_period_s: How often the drives send a heartbeat (or are asked for their
            status), s; 0 = unknown. Published as ``state.heartbeat_period_s``.
        encoder_period_s: How often they send an encoder estimate, s; 0 = once per control
            period. Published as ``state.feedback_period_s``.
        electrical_poll_s: Ask for bus voltage/current and Iq about this often, s (0 =
            never); see the module doc.
        rx_timestamps: Real time: stamp messages with their receive time (module doc);
            False = with the poll's ``now_s``, for transports whose receive times are not
            on :meth:`_bus_clock`.
        limits: (velocity limit [turns/s], current limit [A]) that :meth:`arm` sets on
            both drives (:meth:`_tx_limits`), or None to leave the drives' own.
        fw: The drives' ODrive firmware line ("0.6" or "0.5"); it names error bits and
            selects the transport's message set (``ValueError`` for another).

    Attributes:
        armed: True between a confirmed :meth:`arm` and :meth:`disarm` / :meth:`estop`. While
            False, :meth:`send_torques` sends 0 Nm whatever it is given.
        nonfinite_torques: Torque values that were NaN/inf (or beyond float32) and were
            replaced by 0 Nm.
    """

    def __init__(self, node_ids: tuple[int, int], directions: tuple[int, int], *,
                 period_s: float, lockstep: bool,
                 bus_error_limit: int = DEFAULT_BUS_ERROR_LIMIT,
                 watchdog_timeout_s: float = 0.0, heartbeat_period_s: float = 0.0,
                 encoder_period_s: float = 0.0, electrical_poll_s: float = 0.0,
                 rx_timestamps: bool = True,
                 limits: tuple[float, float] | None = None, fw: str = DEFAULT_FW) -> None:
        super().__init__()
        #: Firmware line of the drives ("0.6" or "0.5").
        self.fw: str = check_fw(fw)
        if len(node_ids) != 2 or node_ids[0] == node_ids[1]:
            raise ValueError(f"need two different node ids, got {node_ids!r}")
        if len(directions) != 2 or any(d not in (1, -1) for d in directions):
            raise ValueError(f"directions must be +1 or -1, got {directions!r}")
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        if bus_error_limit < 1:
            raise ValueError(f"bus_error_limit must be >= 1, got {bus_error_limit!r}")
        self.node_ids: tuple[int, int] = (int(node_ids[0]), int(node_ids[1]))
        self.directions: tuple[int, int] = (int(directions[0]), int(directions[1]))
        self.period_s = float(period_s)
        self.lockstep = bool(lockstep)
        self.bus_error_limit = int(bus_error_limit)
        self.watchdog_timeout_s = float(watchdog_timeout_s)
        if limits is not None and not all(math.isfinite(x) and x > 0.0 for x in limits):
            raise ValueError(f"limits must be two finite values > 0, got {limits!r}")
        #: (vel_limit [turns/s], current_lim [A]) set at arming, or None.
        self.limits: tuple[float, float] | None = (
            None if limits is None else (float(limits[0]), float(limits[1])))
        self.rx_timestamps = bool(rx_timestamps)
        self.state.heartbeat_period_s = max(0.0, float(heartbeat_period_s))
        self.state.feedback_period_s = (float(encoder_period_s) if encoder_period_s > 0.0
                                        else self.period_s)
        #: Cycles between two electrical polls (0 = never).
        self.electrical_every = electrical_every(electrical_poll_s, self.period_s)
        self._cycles = 0
        self.armed = False
        self.nonfinite_torques = 0
        self._now_s = 0.0
        self._rx_offset = 0.0
        self._bus_at_poll = math.nan
        # per wheel: the first heartbeat (rx, error, state) and encoder (rx, pos, vel) of the
        # current cycle; None outside a cycle or before one arrived
        self._cycle_hb: list[tuple[float, int, int] | None] = [None, None]
        # (the latest estimate of the cycle)
        self._cycle_fb: list[tuple[float, float, float] | None] = [None, None]
        self._in_cycle = False
        self._seen = [False, False]
        self._fb_gen = [0, 0]
        self._status_gen = [0, 0]
        self._fb_mark: tuple[int, int] | None = None
        self._tx_fail_streak = 0
        self._rx_fail_streak = 0
        self._last_io_error: BaseException | None = None
        self._closed = False

    # ------------------------------------------------------------------ transport primitives

    @abstractmethod
    def _tx_controller_mode(self, i: int, control_mode: int, input_mode: int) -> None:
        """Send Set_Controller_Mode(control_mode, input_mode) to drive ``i``."""

    @abstractmethod
    def _tx_clear_errors(self, i: int) -> None:
        """Send Clear_Errors to drive ``i``."""

    def _tx_watchdog(self, i: int, timeout_s: float) -> None:  # noqa: B027 - optional hook
        """Configure and enable drive ``i``'s watchdog with ``timeout_s`` s, where the
        protocol can (ASCII: ``w axisN.config.watchdog_timeout``; CAN Simple has no message
        for it: set it on the drive). Default: nothing."""

    @abstractmethod
    def _tx_limits(self, i: int, vel_limit_turns_s: float, current_limit_a: float) -> None:
        """Set drive ``i``'s ``controller.config.vel_limit`` [turns/s] and current limit
        [A] (0.5 ``motor.config.current_lim``, 0.6 ``config.motor.current_soft_max``; CAN:
        Set_Limits)."""

    @abstractmethod
    def _tx_state(self, i: int, state: int) -> None:
        """Send Set_Axis_State(state) to drive ``i``."""

    @abstractmethod
    def _tx_torque(self, i: int, torque_nm: float) -> None:
        """Send a torque setpoint [Nm, finite, DRIVE frame] to drive ``i``."""

    @abstractmethod
    def _tx_estop(self, i: int) -> None:
        """Send an emergency stop to drive ``i``."""

    @abstractmethod
    def _tx_sync(self, seq: int) -> None:
        """Send the lockstep SYNC with the u32 sequence number ``seq``."""

    @abstractmethod
    def _rx_once(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` (0 = do not block) for received data and process it.

        Valid messages go to :meth:`_on_heartbeat` / :meth:`_on_encoder` stamped with
        ``self._now_s``; bad data is counted and dropped, never raised. Returns True if
        anything was received.
        """

    @abstractmethod
    def _close_transport(self) -> None:
        """Release the transport (called once)."""

    # ------------------------------------------------------------------ optional hooks

    def _request_status(self) -> None:  # noqa: B027 - optional hook
        """Ask the drives for state and errors if the transport has no heartbeats (connect and
        arm call it on every iteration of their wait loops)."""

    def _request_feedback(self) -> bool:
        """Ask the drives for encoder feedback if the transport must ask; True if asked now."""
        return False

    def _reply_deadline(self) -> float:
        """``time.monotonic()`` deadline of an outstanding feedback request (inf if none)."""
        return math.inf

    def _abandon_requests(self) -> None:  # noqa: B027 - optional hook
        """Forget outstanding requests after a timeout (their late replies get dropped)."""

    def _request_electrical(self) -> None:  # noqa: B027 - optional hook
        """Ask both drives for bus voltage/current and Iq (answers go to
        :meth:`_on_electrical`); called from :meth:`send_torques` every
        :attr:`electrical_every` cycles. Default: nothing."""

    def _bus_clock(self) -> float:
        """Now on the time base of the receive times the transport passes in, s."""
        return time.monotonic()

    # ------------------------------------------------------------------ shared handlers

    def _index_of(self, node_id: int) -> int | None:
        """Drive index (0 right, 1 left) of ``node_id``, or None if it is not ours."""
        ids = self.node_ids
        return 0 if node_id == ids[0] else 1 if node_id == ids[1] else None

    def _begin_cycle(self, now_s: float) -> None:
        """A poll / wait_feedback starts: the loop's clock reading, the offset that maps
        receive times onto it, and a fresh cycle for the contradiction checks."""
        self._now_s = now_s
        bus_now = self._bus_clock()
        self._bus_at_poll = bus_now
        self._rx_offset = now_s - bus_now
        hb, fb = self._cycle_hb, self._cycle_fb  # emptied in place: no lists per cycle
        hb[0] = hb[1] = fb[0] = fb[1] = None
        self._in_cycle = True

    def _rx_stamp(self, rx_s: float | None, previous_s: float) -> float | None:
        """The loop-clock stamp of a message received at ``rx_s`` (bus time base; None =
        the transport has none), or None when that receive time cannot be true (counted
        in ``stats.bad_stamps`` and ``dropped``). See the module doc."""
        now = self._now_s
        if (self.lockstep or not self.rx_timestamps or rx_s is None
                or not math.isfinite(self._bus_at_poll)):  # (before the first poll)
            return now
        if not math.isfinite(rx_s) or (
                rx_s > self._bus_clock() + RX_FUTURE_TOLERANCE_S
                or rx_s < self._bus_at_poll - RX_MAX_AGE_S):
            self.state.stats.bad_stamps += 1
            self.state.stats.dropped += 1
            return None
        # min() as comparisons (a builtin call with two floats costs several of them)
        stamp = rx_s + self._rx_offset
        if now < stamp:
            stamp = now  # min(stamp, now)
        if not stamp < previous_s:
            return stamp
        return now if now < previous_s else previous_s  # min(previous_s, now)

    def _on_heartbeat(self, i: int, axis_error: int, axis_state: int,
                      rx_s: float | None = None) -> None:
        """Record drive ``i``'s state and error word received at ``rx_s`` (the transport's
        time base, see :meth:`_rx_stamp`); marks it present. The error bits latch even when
        the receive time is unusable (then nothing else is stored)."""
        st = self.state.status[i]
        err = int(axis_error) & _U32_MASK
        state = int(axis_state)
        stamp = self._rx_stamp(rx_s, st.stamp_s)
        st.latched_error |= err
        if stamp is None:
            return
        first = self._cycle_hb[i]
        if self._in_cycle:
            if first is None:
                self._cycle_hb[i] = (stamp, err, state)
            elif (first[1], first[2]) != (err, state) and (
                    self.state.heartbeat_period_s <= 0.0
                    or stamp - first[0] < 0.5 * self.state.heartbeat_period_s):
                st.conflicts += 1
                self.state.stats.conflicts += 1
        st.axis_error = err
        st.axis_state = state
        st.stamp_s = stamp
        st.seq += 1
        self._seen[i] = True
        self._status_gen[i] += 1

    def _on_encoder(self, i: int, pos_turns: float, vel_turns_s: float,
                    rx_s: float | None = None) -> None:
        """Record drive ``i``'s encoder estimate (DRIVE frame, turns and turns/s) in the
        WHEEL frame, received at ``rx_s`` (see :meth:`_rx_stamp`; unusable: dropped).

        Two estimates in a row within one cycle contradict each other when the second is
        BEHIND the first (against the direction both speeds agree on) by more than the
        faster speed covers in two encoder periods (plus :data:`_CONFLICT_SLACK_TURNS`), or,
        at a standstill or a reversal (the speeds disagree in sign), apart in either
        direction by more than that speed covers in the time between them plus two
        periods. A catch-up burst of a sender that stalled moves forward and passes; two
        sources interleaving with different positions step back on every other frame."""
        d = self.directions[i]
        fb = self.state.feedback[i]
        stamp = self._rx_stamp(rx_s, fb.stamp_s)
        if stamp is None:
            return
        pos, vel = d * pos_turns, d * vel_turns_s
        if self._in_cycle:
            prev = self._cycle_fb[i]
            self._cycle_fb[i] = (stamp, pos, vel)
            if prev is not None and self._contradicts(prev, (stamp, pos, vel)):
                fb.conflicts += 1
                self.state.stats.conflicts += 1
        fb.pos_turns = pos
        fb.vel_turns_s = vel
        fb.stamp_s = stamp
        fb.seq += 1
        self._fb_gen[i] += 1

    def _contradicts(self, a: tuple[float, float, float], b: tuple[float, float, float]
                     ) -> bool:
        """Estimate ``b`` (stamp, pos, vel) cannot follow ``a`` from the same source (see
        :meth:`_on_encoder`)."""
        two = 2.0 * max(self.state.feedback_period_s, self.period_s)
        speed = max(abs(a[2]), abs(b[2]))
        step = b[1] - a[1]
        slack = _CONFLICT_SLACK_TURNS + 1e-6 * abs(b[1])
        if a[2] > 0.0 and b[2] > 0.0 or a[2] < 0.0 and b[2] < 0.0:
            behind = -step if a[2] > 0.0 else step
            return behind > speed * two + slack
        return abs(step) > speed * (abs(b[0] - a[0]) + two) + slack

    def _on_electrical(self, i: int, *, bus_voltage_v: float | None = None,
                       bus_current_a: float | None = None, iq_setpoint_a: float | None = None,
                       iq_measured_a: float | None = None, rx_s: float | None = None) -> None:
        """Record drive ``i``'s electrical readings (DRIVE frame currents; the ones given)
        received at ``rx_s``; currents are stored in the WHEEL frame."""
        el = self.state.electrical[i]
        stamp = self._rx_stamp(rx_s, el.stamp_s)
        if stamp is None:
            return
        d = self.directions[i]
        if bus_voltage_v is not None:
            el.bus_voltage_v = float(bus_voltage_v)
        if bus_current_a is not None:
            el.bus_current_a = float(bus_current_a)
        if iq_setpoint_a is not None:
            el.iq_setpoint_a = d * float(iq_setpoint_a)
        if iq_measured_a is not None:
            el.iq_measured_a = d * float(iq_measured_a)
        el.stamp_s = stamp
        el.seq += 1

    def _tx_ok(self, n: int = 1) -> None:
        """A send of ``n`` messages succeeded (resets the consecutive send failure count)."""
        self.state.stats.sent += n
        self._tx_fail_streak = 0

    def _tx_failed(self, exc: BaseException) -> None:
        """A send failed: counted in ``bus_errors``, never raised here."""
        self.state.stats.bus_errors += 1
        self._tx_fail_streak += 1
        self._last_io_error = exc

    def _rx_ok(self) -> None:
        """A receive call succeeded (resets the consecutive receive failure count)."""
        self._rx_fail_streak = 0

    def _rx_failed(self, exc: BaseException, timeout_s: float = 0.0) -> None:
        """A receive failed: counted in ``bus_errors``, never raised here. A blocking
        receive (``timeout_s`` > 0) then pauses briefly (at most ``timeout_s``), so that
        the caller's retry loop does not spin on a dead transport."""
        self.state.stats.bus_errors += 1
        self._rx_fail_streak += 1
        self._last_io_error = exc
        if timeout_s > 0.0:
            time.sleep(min(timeout_s, _RX_ERROR_BACKOFF_S))

    def _drain(self) -> None:
        """Process everything already received, without blocking."""
        for _ in range(_MAX_DRAIN):
            if not self._rx_once(0.0):
                return

    def _feedback_fresh(self) -> bool:
        mark = self._fb_mark
        return mark is None or (self._fb_gen[0] > mark[0] and self._fb_gen[1] > mark[1])

    def _take_mark(self) -> None:
        self._fb_mark = (self._fb_gen[0], self._fb_gen[1])

    def _describe(self, i: int) -> str:
        st = self.state.status[i]
        return (f"{WHEEL_NAMES[i]} drive (node {self.node_ids[i]}): state "
                f"{_state_name(st.axis_state)}, errors "
                f"{describe_errors(st.axis_error, self.fw)}")

    def _ensure_open(self) -> None:
        if self._closed:
            raise BusError(f"{type(self).__name__} is closed")

    def _wait_until(self, done: Callable[[], bool], timeout_s: float,
                    feed_zero_torque: bool = False) -> bool:
        """Run the status/receive loop until ``done()`` or ``timeout_s`` elapsed; with
        ``feed_zero_torque`` send 0 Nm to both drives every :data:`_ARM_FEED_S`."""
        self._in_cycle = False  # connect/arm: state changes are expected, not contradictions
        deadline = time.monotonic() + max(0.0, timeout_s)
        next_feed = time.monotonic()
        while True:
            self._drain()
            if done():
                return True
            now = time.monotonic()
            remaining = deadline - now
            if remaining <= 0.0:
                return False
            if feed_zero_torque and now >= next_feed:
                next_feed = now + _ARM_FEED_S
                for i in (0, 1):
                    self._tx_torque(i, 0.0)
            self._request_status()
            self._rx_once(min(remaining, _WAIT_SLICE_S))

    # ------------------------------------------------------------------ WheelDrives

    @property
    def has_feedback(self) -> bool:
        """True once both wheels have received at least one encoder estimate."""
        return self._fb_gen[0] > 0 and self._fb_gen[1] > 0

    @property
    def last_io_error(self) -> BaseException | None:
        """The most recent transport exception (counted in ``stats.bus_errors``)."""
        return self._last_io_error

    def connect(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` s until both drives have been seen (a heartbeat, or an
        answer to a status query); raise :class:`~hal.errors.DriveConnectError` naming the
        missing ones."""
        self._ensure_open()
        if self._wait_until(lambda: all(self._seen), timeout_s):
            return
        missing = [f"{WHEEL_NAMES[i]} drive (node {self.node_ids[i]})"
                   for i in (0, 1) if not self._seen[i]]
        raise DriveConnectError(f"no answer within {timeout_s:g} s from " + " and ".join(missing))

    def arm(self, timeout_s: float) -> None:
        """For each drive (right, then left): the watchdog configured where the protocol
        can (``watchdog_timeout_s`` > 0, see :meth:`_tx_watchdog`), the velocity and
        current limits when configured (``limits``, :meth:`_tx_limits`),
        Set_Controller_Mode(TORQUE, PASSTHROUGH), Clear_Errors,
        Set_Axis_State(CLOSED_LOOP_CONTROL); then wait up to ``timeout_s`` s for
        a status received after those requests reporting state 8 on both drives (in real time
        feeding the watchdogs with 0 Nm meanwhile; see the module docstring).

        Raises :class:`~hal.errors.DriveArmError` naming each drive that did not arm with its
        last reported state and error bits.
        """
        self._ensure_open()
        for i in (0, 1):
            if self.watchdog_timeout_s > 0.0:
                self._tx_watchdog(i, self.watchdog_timeout_s)
            if self.limits is not None:
                self._tx_limits(i, *self.limits)
            self._tx_controller_mode(i, ControlMode.TORQUE, InputMode.PASSTHROUGH)
            self._tx_clear_errors(i)
            self._tx_state(i, AxisState.CLOSED_LOOP_CONTROL)
        marks = (self._status_gen[0], self._status_gen[1])

        def armed(i: int) -> bool:
            return (self._status_gen[i] > marks[i]
                    and self.state.status[i].axis_state == AxisState.CLOSED_LOOP_CONTROL)

        if self._wait_until(lambda: armed(0) and armed(1), timeout_s,
                            feed_zero_torque=not self.lockstep):
            # The status that confirmed CLOSED_LOOP is newer than the Clear_Errors: errors
            # latched from heartbeats still in flight before it (sent before the drive
            # cleared) are history; an error still active shows in that status and stays.
            for st in self.state.status:
                st.latched_error = st.axis_error
            self.armed = True
            return
        failed = [self._describe(i) for i in (0, 1) if not armed(i)]
        raise DriveArmError(f"not in CLOSED_LOOP_CONTROL within {timeout_s:g} s: "
                            + "; ".join(failed))

    def send_torques(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Send the two torque setpoints [Nm, WHEEL frame]; the command path that feeds the
        drives' watchdogs. Every :attr:`electrical_every` calls, then the electrical
        requests (:meth:`_request_electrical`).

        Each value is sent as ``direction * tau`` to its drive. A NaN/inf value (or one beyond
        the float32 range) is replaced by 0 Nm and counted in :attr:`nonfinite_torques`;
        while not :attr:`armed` 0 Nm is sent.
        Raises :class:`~hal.errors.BusError` once ``bus_error_limit`` consecutive transport
        failures have occurred.
        """
        self._ensure_open()
        self._send_torque(0, tau_r_nm)
        self._send_torque(1, tau_l_nm)
        self._cycles += 1
        if self.electrical_every and self._cycles % self.electrical_every == 0:
            self._request_electrical()
        limit = self.bus_error_limit
        if self._tx_fail_streak >= limit or self._rx_fail_streak >= limit:
            streak = max(self._tx_fail_streak, self._rx_fail_streak)
            raise BusError(f"{streak} consecutive transport failures "
                           f"(limit {limit}); last: {self._last_io_error!r}")

    def _send_torque(self, i: int, tau: float) -> None:
        """Drive ``i``'s setpoint of :meth:`send_torques` (WHEEL frame, Nm)."""
        if not (math.isfinite(tau) and abs(tau) <= _F32_MAX):
            self.nonfinite_torques += 1
            tau = 0.0
        if not self.armed or tau == 0.0:
            self._tx_torque(i, 0.0)
        else:
            self._tx_torque(i, self.directions[i] * float(tau))

    def poll(self, now_s: float) -> None:
        """Process everything received so far (stamped as the module doc says) without
        blocking."""
        self._ensure_open()
        self._begin_cycle(now_s)
        self._drain()

    def sync(self, seq: int) -> None:
        """Lockstep: send SYNC(``seq`` mod 2**32) and then, if the transport must ask, the
        feedback requests. Both modes: mark the feedback received so far, so that the next
        :meth:`wait_feedback` waits for newer feedback."""
        self._ensure_open()
        if self.lockstep:
            self._tx_sync(seq & _U32_MASK)
            self._request_feedback()
        self._take_mark()

    def wait_feedback(self, now_s: float, seq: int, timeout_s: float) -> bool:
        """Block until BOTH wheels have feedback newer than the last :meth:`sync` (stamped
        ``now_s``); on timeout (``timeout_s`` s, or the transport's reply timeout) count
        ``stats.timeouts`` and return False.

        Transports that must ask for feedback (serial) ask first, unless a request is
        outstanding or the feedback is already fresh.
        ``seq`` is the cycle number (the feedback awaited is the answer to ``sync(seq - 1)``).
        """
        self._ensure_open()
        self._begin_cycle(now_s)
        if (self._fb_mark is None or not self._feedback_fresh()) and self._request_feedback():
            self._take_mark()
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            self._drain()
            if self._feedback_fresh():
                return True
            limit = min(deadline, self._reply_deadline())
            remaining = limit - time.monotonic()
            if remaining <= 0.0:
                self.state.stats.timeouts += 1
                self._abandon_requests()
                return False
            self._rx_once(remaining)

    def disarm(self) -> None:
        """Zero torque to both drives first, then request IDLE on both."""
        if self._closed:
            return
        self.armed = False
        for i in (0, 1):
            self._tx_torque(i, 0.0)
        for i in (0, 1):
            self._tx_state(i, AxisState.IDLE)

    def estop(self) -> None:
        """Emergency stop both drives (they latch an error and must be cleared and re-armed)."""
        if self._closed:
            return
        self.armed = False
        for i in (0, 1):
            self._tx_estop(i)

    def clear_errors(self) -> None:
        """Clear latched errors on both drives (re-arm with :meth:`arm` afterwards)."""
        self._ensure_open()
        for i in (0, 1):
            self._tx_clear_errors(i)
            self.state.status[i].latched_error = 0

    def close(self) -> None:
        """Release the transport; safe to call twice. Does not disarm (call disarm first)."""
        if self._closed:
            return
        self._closed = True
        self.armed = False
        self._close_transport()
