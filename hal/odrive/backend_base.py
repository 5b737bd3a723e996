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

Clock. Nothing here reads the wall clock for data. Every message processed is stamped with
the ``now_s`` most recently passed to :meth:`~OdriveDrives.poll` or
:meth:`~OdriveDrives.wait_feedback` (0.0 before the first call; so messages processed inside
``connect``/``arm`` carry that value too). Blocking waits use :func:`time.monotonic` for their
own deadlines only.

Watchdog. Drives are fed only by :meth:`~OdriveDrives.send_torques` (and by the explicit
state changes of arm/disarm). In real time (``lockstep=False``) :meth:`~OdriveDrives.arm`
also sends 0 Nm every :data:`_ARM_FEED_S` while it waits for the heartbeat that confirms
CLOSED_LOOP_CONTROL: heartbeats come every 100 ms on an ODrive's defaults, so a drive armed
with a 100 ms watchdog would otherwise trip before the loop's first setpoint reaches it.
Receiving or waiting for feedback never sends anything that could feed a drive's watchdog
(CAN: only the RTR requests of lockstep connect/arm and cycle 0, which the SIL target does
not count as feeds; serial: ``f``/``r`` queries, which do not feed it).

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
from hal.odrive.can_codec import (
    DEFAULT_FW,
    AxisState,
    ControlMode,
    InputMode,
    describe_axis_error,
)

__all__ = ["DEFAULT_BUS_ERROR_LIMIT", "WHEEL_NAMES", "OdriveDrives", "describe_errors"]

WHEEL_NAMES: Final = ("right", "left")
DEFAULT_BUS_ERROR_LIMIT: Final = 5
"""Consecutive transport failures (sends, or receives) before send_torques raises BusError."""

_U32_MASK: Final = 0xFFFF_FFFF
#: Longest single block inside the connect/arm loops, s (they re-issue status requests).
_WAIT_SLICE_S: Final = 0.01
#: Zero-torque feed interval while arm() waits for its confirmation (real time only), s.
_ARM_FEED_S: Final = 0.01
#: Most messages one drain processes (so a flooded link cannot stall the caller forever).
_MAX_DRAIN: Final = 10_000
#: Largest magnitude a float32 field can carry; bigger torques are treated as non-finite.
_F32_MAX: Final = 3.4028234663852886e38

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

    ``fw`` (class default "0.6") is the drives' firmware line; it names error bits.

    Args:
        node_ids: CAN node ID (or serial axis number) of the right and the left drive.
        directions: +1/-1 per drive: ``wheel = direction * drive``.
        period_s: Nominal control period, s (> 0); informational (``self.period_s``).
        lockstep: SIL lockstep mode: :meth:`sync` sends the transport's SYNC message.
        watchdog_timeout_s: Drive watchdog timeout that :meth:`arm` configures where the
            protocol allows (0 = leave the drives' setting alone).
        bus_error_limit: Consecutive failed sends (or receives) before :meth:`send_torques`
            raises :class:`~hal.errors.BusError` (>= 1).

    Attributes:
        armed: True between a confirmed :meth:`arm` and :meth:`disarm` / :meth:`estop`. While
            False, :meth:`send_torques` sends 0 Nm whatever it is given.
        nonfinite_torques: Torque values that were NaN/inf (or beyond float32) and were
            replaced by 0 Nm.
    """

    fw: str = DEFAULT_FW

    def __init__(self, node_ids: tuple[int, int], directions: tuple[int, int], *,
                 period_s: float, lockstep: bool,
                 bus_error_limit: int = DEFAULT_BUS_ERROR_LIMIT,
                 watchdog_timeout_s: float = 0.0) -> None:
        super().__init__()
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
        self.armed = False
        self.nonfinite_torques = 0
        self._now_s = 0.0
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

    # ------------------------------------------------------------------ shared handlers

    def _index_of(self, node_id: int) -> int | None:
        """Drive index (0 right, 1 left) of ``node_id``, or None if it is not ours."""
        ids = self.node_ids
        return 0 if node_id == ids[0] else 1 if node_id == ids[1] else None

    def _on_heartbeat(self, i: int, axis_error: int, axis_state: int, now_s: float) -> None:
        """Record drive ``i``'s state and error word, stamped ``now_s``; marks it present."""
        st = self.state.status[i]
        st.axis_error = int(axis_error) & _U32_MASK
        st.latched_error |= st.axis_error
        st.axis_state = int(axis_state)
        st.stamp_s = now_s
        self._seen[i] = True
        self._status_gen[i] += 1

    def _on_encoder(self, i: int, pos_turns: float, vel_turns_s: float, now_s: float) -> None:
        """Record drive ``i``'s encoder estimate (DRIVE frame, turns and turns/s) in the
        WHEEL frame, stamped ``now_s``."""
        d = self.directions[i]
        fb = self.state.feedback[i]
        fb.pos_turns = d * pos_turns
        fb.vel_turns_s = d * vel_turns_s
        fb.stamp_s = now_s
        self._fb_gen[i] += 1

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

    def _rx_failed(self, exc: BaseException) -> None:
        """A receive failed: counted in ``bus_errors``, never raised here."""
        self.state.stats.bus_errors += 1
        self._rx_fail_streak += 1
        self._last_io_error = exc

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
        can (``watchdog_timeout_s`` > 0, see :meth:`_tx_watchdog`),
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
            self._tx_controller_mode(i, ControlMode.TORQUE, InputMode.PASSTHROUGH)
            self._tx_clear_errors(i)
            self._tx_state(i, AxisState.CLOSED_LOOP_CONTROL)
        marks = (self._status_gen[0], self._status_gen[1])

        def armed(i: int) -> bool:
            return (self._status_gen[i] > marks[i]
                    and self.state.status[i].axis_state == AxisState.CLOSED_LOOP_CONTROL)

        if self._wait_until(lambda: armed(0) and armed(1), timeout_s,
                            feed_zero_torque=not self.lockstep):
            self.armed = True
            return
        failed = [self._describe(i) for i in (0, 1) if not armed(i)]
        raise DriveArmError(f"not in CLOSED_LOOP_CONTROL within {timeout_s:g} s: "
                            + "; ".join(failed))

    def send_torques(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Send the two torque setpoints [Nm, WHEEL frame]; the command path that feeds the
        drives' watchdogs.

        Each value is sent as ``direction * tau`` to its drive. A NaN/inf value (or one beyond
        the float32 range) is replaced by 0 Nm and counted in :attr:`nonfinite_torques`;
        while not :attr:`armed` 0 Nm is sent.
        Raises :class:`~hal.errors.BusError` once ``bus_error_limit`` consecutive transport
        failures have occurred.
        """
        self._ensure_open()
        for i, tau in ((0, tau_r_nm), (1, tau_l_nm)):
            if not (math.isfinite(tau) and abs(tau) <= _F32_MAX):
                self.nonfinite_torques += 1
                tau = 0.0
            if not self.armed or tau == 0.0:
                self._tx_torque(i, 0.0)
            else:
                self._tx_torque(i, self.directions[i] * float(tau))
        limit = self.bus_error_limit
        if self._tx_fail_streak >= limit or self._rx_fail_streak >= limit:
            streak = max(self._tx_fail_streak, self._rx_fail_streak)
            raise BusError(f"{streak} consecutive transport failures "
                           f"(limit {limit}); last: {self._last_io_error!r}")

    def poll(self, now_s: float) -> None:
        """Process everything received so far (stamped ``now_s``) without blocking."""
        self._ensure_open()
        self._now_s = now_s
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
        self._now_s = now_s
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
