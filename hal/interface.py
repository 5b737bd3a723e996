"""The one interface the controller uses for its two wheel drives.

Everything here is in the WHEEL frame: positive torque and speed roll the wheel forward;
backends apply each drive's direction sign. Units: turns, turns/s, Nm, seconds on the
caller's clock (``now_s`` is passed in, so the same backend runs on wall and lockstep time).

Stamps. In real time a backend stamps each message with the time it was RECEIVED, mapped
onto the caller's clock (python-can's ``msg.timestamp``, or the moment a serial reply's
bytes were read; see :mod:`hal.odrive.backend_base`), so that after a host stall the
feedback looks as old as it is. In lockstep, and for in-process drives, the stamp is the
``now_s`` of the poll that processed the message (deterministic, on plant time).

A cycle of the control loop is ``poll(now)`` (read) -> control step (update) ->
``send_torques`` (write) -> ``sync`` (lockstep only: let the plant advance one period).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

RIGHT, LEFT = 0, 1


@dataclass(slots=True)
class WheelFeedback:
    pos_turns: float = 0.0
    vel_turns_s: float = 0.0
    #: When it was received, on the caller's clock (see the module doc); -inf before the
    #: first message. Never later than the ``now_s`` of the poll that processed it.
    stamp_s: float = float("-inf")
    #: Encoder messages stored so far (a new message changes it even at an equal stamp).
    seq: int = 0
    #: Encoder messages that contradicted an earlier one of the same cycle (positions
    #: further apart than their speeds explain): a second source on the node's ID.
    conflicts: int = 0

    def age_s(self, now_s: float) -> float:
        return now_s - self.stamp_s


@dataclass(slots=True)
class DriveStatus:
    axis_state: int = 0
    axis_error: int = 0
    #: When the last heartbeat was received (see :attr:`WheelFeedback.stamp_s`); -inf
    #: before the first.
    stamp_s: float = float("-inf")
    #: Every error bit any heartbeat carried since the last clear_errors: a later
    #: heartbeat without them (another sender's, or a glitch) does not hide them.
    latched_error: int = 0
    #: Heartbeats stored so far.
    seq: int = 0
    #: Heartbeats that contradicted an earlier one of the same cycle (another axis state
    #: or other error bits, closer together than the drive sends them).
    conflicts: int = 0


@dataclass(slots=True)
class Electrical:
    """A drive's electrical readings, polled at a low rate (NaN until the first answer).

    Iq in the WHEEL frame (positive = forward torque); the bus current as the drive
    reports its DC input (positive = drawn; serial: the board's, shared by both axes).
    """

    bus_voltage_v: float = float("nan")
    bus_current_a: float = float("nan")
    iq_setpoint_a: float = float("nan")
    iq_measured_a: float = float("nan")
    #: When the latest reading was received (caller's clock); -inf before the first.
    stamp_s: float = float("-inf")
    #: Readings stored so far (a bus voltage/current answer and an Iq answer count one
    #: each).
    seq: int = 0


@dataclass(slots=True)
class DriveStats:
    sent: int = 0
    received: int = 0
    malformed: int = 0
    dropped: int = 0
    timeouts: int = 0
    bus_errors: int = 0
    #: Command frames to our drives that we did not send: another master on the bus.
    foreign_commands: int = 0
    #: Frames of other nodes (also counted in ``dropped``): not ours, not malformed.
    foreign: int = 0
    #: Frames of our nodes that contradicted another of the same node in the same cycle
    #: (also stored: the supervisor faults on them).
    conflicts: int = 0
    #: Frames whose receive time is unusable (non-finite, in the future, absurdly old):
    #: dropped (also counted in ``dropped``), never taken as fresh.
    bad_stamps: int = 0

    def as_dict(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in self.__slots__}  # type: ignore[attr-defined]


@dataclass(slots=True)
class DriveSet:
    """The latest known state of both drives, updated in place by ``poll``."""

    feedback: tuple[WheelFeedback, WheelFeedback] = field(
        default_factory=lambda: (WheelFeedback(), WheelFeedback()))
    status: tuple[DriveStatus, DriveStatus] = field(
        default_factory=lambda: (DriveStatus(), DriveStatus()))
    stats: DriveStats = field(default_factory=DriveStats)
    electrical: tuple[Electrical, Electrical] = field(
        default_factory=lambda: (Electrical(), Electrical()))
    #: How often the drives send a heartbeat (or answer a status query), s: heartbeats
    #: arriving faster come from a second source. 0 = unknown (no rate check).
    heartbeat_period_s: float = 0.0
    #: How often the drives send an encoder estimate, s; 0 = unknown (no rate check).
    feedback_period_s: float = 0.0


class WheelDrives(ABC):
    """Two wheel motor drives in torque control."""

    def __init__(self) -> None:
        self.state = DriveSet()

    @abstractmethod
    def connect(self, timeout_s: float) -> None:
        """Wait until both drives are seen (heartbeat / answer); raise DriveConnectError."""

    @abstractmethod
    def arm(self, timeout_s: float) -> None:
        """Torque control, passthrough input, clear errors, closed loop, confirmed."""

    @abstractmethod
    def send_torques(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Torque setpoints in Nm (wheel frame); this is the command path that feeds the
        drives' watchdogs."""

    @abstractmethod
    def poll(self, now_s: float) -> None:
        """Process everything received so far without blocking; update ``self.state``."""

    def sync(self, seq: int) -> None:  # noqa: B027 - optional hook
        """Lockstep only: tell the plant to advance one control period."""

    def wait_feedback(self, now_s: float, seq: int, timeout_s: float) -> bool:
        """Lockstep only: block until the feedback for ``seq`` has arrived."""
        self.poll(now_s)
        return True

    @abstractmethod
    def disarm(self) -> None:
        """Zero torque, then request IDLE on both drives."""

    @abstractmethod
    def estop(self) -> None:
        """Emergency stop both drives."""

    def clear_errors(self) -> None:  # noqa: B027 - optional hook
        """Clear latched drive errors (the drives must then be re-armed)."""

    def reconnect(self) -> str | None:
        """Reopen the transport when its peer has moved (a restarted SIL target announced a
        new bus for ``channel: auto``); returns what changed, or None (nothing moved, or a
        transport that cannot move). Only called while the drives are not armed."""
        return None

    @abstractmethod
    def close(self) -> None:
        """Release the transport (safe to call twice)."""

    def __enter__(self) -> WheelDrives:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
