"""The one interface the controller uses for its two wheel drives.

Everything here is in the WHEEL frame: positive torque and speed roll the wheel forward;
backends apply each drive's direction sign. Units: turns, turns/s, Nm, seconds on the
caller's clock (``now_s`` is passed in, so the same backend runs on wall and lockstep time).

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
    #: ``now_s`` of the poll that received it; -inf before the first message.
    stamp_s: float = float("-inf")

    def age_s(self, now_s: float) -> float:
        return now_s - self.stamp_s


@dataclass(slots=True)
class DriveStatus:
    axis_state: int = 0
    axis_error: int = 0
    #: ``now_s`` of the poll that received the last heartbeat; -inf before the first.
    stamp_s: float = float("-inf")
    #: Every error bit any heartbeat carried since the last clear_errors: a later
    #: heartbeat without them (another sender's, or a glitch) does not hide them.
    latched_error: int = 0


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

    @abstractmethod
    def close(self) -> None:
        """Release the transport (safe to call twice)."""

    def __enter__(self) -> WheelDrives:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
