"""The ASCII commands a host sends to a drive, one frozen dataclass each, plus our ``y``.

Each class is one command line (its syntax in the docstring: ``<axis>`` is 0 or 1, ``[x]``
optional), with units in the field names: positions in turns, velocities in turns/s,
torques in Nm. :data:`Command` is any of them. The command letters, parsers and formatters
of the set are in :mod:`hal.odrive.ascii_codec.command_set`.

Our extension: ``y <seq>`` (:class:`Sync`) is NOT an ODrive command. In the lockstep SIL
mode it tells the simulated drive to advance exactly one control period; ``seq`` is a u32
sequence number so that lost or repeated syncs can be detected. A real ODrive would
answer it with an error.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias

__all__ = ["ClearErrors", "Command", "EncoderSetAbs", "EraseConfig", "FeedWatchdog",
           "FeedbackRequest", "Help", "Info", "PosCmd", "PosLimCmd", "ReadProperty", "Reboot",
           "SaveConfig", "Sync", "TorqueCmd", "TrajCmd", "VelCmd", "WriteProperty"]


@dataclass(frozen=True, slots=True)
class TorqueCmd:
    """``c <axis> <torque>``: torque setpoint [Nm] (torque control mode); feeds watchdog."""

    axis: int
    torque_nm: float


@dataclass(frozen=True, slots=True)
class VelCmd:
    """``v <axis> <vel> [torque_ff]``: velocity setpoint [turns/s], feed-forward [Nm]."""

    axis: int
    vel_turns_s: float
    torque_ff_nm: float = 0.0


@dataclass(frozen=True, slots=True)
class PosCmd:
    """``p <axis> <pos> [vel_ff [torque_ff]]``: position setpoint [turns] with feed-forwards
    [turns/s], [Nm] (position control mode); feeds the watchdog."""

    axis: int
    pos_turns: float
    vel_ff_turns_s: float = 0.0
    torque_ff_nm: float = 0.0


@dataclass(frozen=True, slots=True)
class PosLimCmd:
    """``q <axis> <pos> [vel_lim [torque_lim]]``: position setpoint [turns] that also sets
    the velocity limit [turns/s] and the torque limit [Nm] when given; feeds the watchdog."""

    axis: int
    pos_turns: float
    vel_limit_turns_s: float | None = None
    torque_limit_nm: float | None = None


@dataclass(frozen=True, slots=True)
class TrajCmd:
    """``t <axis> <goal>``: trapezoidal move to ``goal`` [turns] (TRAP_TRAJ input mode)."""

    axis: int
    goal_turns: float


@dataclass(frozen=True, slots=True)
class EncoderSetAbs:
    """``es <axis> <pos>``: the encoder's position estimate reads ``pos`` [turns] from now."""

    axis: int
    pos_turns: float


@dataclass(frozen=True, slots=True)
class FeedWatchdog:
    """``u <axis>``: feed the axis watchdog only."""

    axis: int


@dataclass(frozen=True, slots=True)
class FeedbackRequest:
    """``f <axis>``: request ``<pos_turns> <vel_turns_s>``."""

    axis: int


@dataclass(frozen=True, slots=True)
class ReadProperty:
    """``r <property>``: read a property, e.g. ``axis0.current_state``."""

    name: str


@dataclass(frozen=True, slots=True)
class WriteProperty:
    """``w <property> <value>``: write a property (value kept as its text), no reply."""

    name: str
    value: str


@dataclass(frozen=True, slots=True)
class ClearErrors:
    """``sc``: clear errors."""


@dataclass(frozen=True, slots=True)
class SaveConfig:
    """``ss``: save configuration."""


@dataclass(frozen=True, slots=True)
class Reboot:
    """``sr``: reboot."""


@dataclass(frozen=True, slots=True)
class EraseConfig:
    """``se``: erase the configuration (factory settings) and reboot."""


@dataclass(frozen=True, slots=True)
class Info:
    """``i``: device information (one reply line each: hardware, firmware, serial number)."""


@dataclass(frozen=True, slots=True)
class Help:
    """``h``: a short command reference (several reply lines)."""


@dataclass(frozen=True, slots=True)
class Sync:
    """``y <seq>``: OUR lockstep extension (not ODrive's): advance one control period.

    ``seq`` is a u32 sequence number.
    """

    seq: int


Command: TypeAlias = (
    TorqueCmd
    | VelCmd
    | PosCmd
    | PosLimCmd
    | TrajCmd
    | EncoderSetAbs
    | EraseConfig
    | Info
    | Help
    | FeedWatchdog
    | FeedbackRequest
    | ReadProperty
    | WriteProperty
    | ClearErrors
    | SaveConfig
    | Reboot
    | Sync
)
"""Any host -> drive command of the ASCII codec."""
