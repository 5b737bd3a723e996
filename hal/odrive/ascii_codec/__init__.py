"""Codec for the ODrive ASCII (UART) protocol, plus our lockstep ``y`` extension.

This package is the single definition of the bytes of every ASCII line the project uses,
shared by the host-side HAL (formats commands, parses replies) and the simulated drive
(parses commands, formats replies). No I/O, no clocks.

Wire facts (ODrive firmware fw-v0.5.6, ``ascii_protocol.cpp``):

* A line is ``command *checksum ; comment`` ended by ``\\r``, ``\\n`` or ``!``, at most
  :data:`MAX_LINE` (256) characters, *not* counting the terminator.
* The checksum is optional: the XOR of every byte before ``*``, written in decimal. A line
  with a wrong checksum is dropped. When the host sends a checksum the reply carries one
  too. Replies end with ``\\r\\n``. The drive does not echo.
* Units: positions in turns, velocities in turns/s, torques in Nm.

Float formatting (our choice, documented here so both sides agree):

* Host commands (``c``, ``v``) write floats with 6 significant digits (``format(x, ".6g")``,
  e.g. ``0.15``, ``-1.5e-07``): a relative resolution of 1e-6 is far finer than a drive's
  torque/velocity resolution and keeps the lines short.
* Drive replies (feedback ``f``, float property values) use fixed 6 decimals
  (printf ``%f``, e.g. ``12.500000``), as ODrive's firmware prints them: positions keep a
  1e-6 turn resolution however many turns the wheel has made.
* Parsers accept any plain decimal number (optional sign, ASCII digits, optional fraction,
  optional exponent) and reject NaN/inf, hex, underscores, other scripts' digits and other
  ``float()`` extras; integers of more than 40 digits are out of range.

Our extension: ``y <seq>`` (:class:`Sync`) is NOT an ODrive command. In the lockstep SIL
mode it tells the simulated drive to advance exactly one control period; ``seq`` is a u32
sequence number so that lost or repeated syncs can be detected. A real ODrive would
answer it with an error.

Every refusal raises :class:`LineError` (a ``ValueError``, from
:mod:`hal.odrive.codec_errors`) with a short ``reason``.

Modules: :mod:`~hal.odrive.ascii_codec.framing` (checksums, framing, :class:`LineReader`),
:mod:`~hal.odrive.ascii_codec.commands` (the command dataclasses),
:mod:`~hal.odrive.ascii_codec.tokens` (numbers, axes, property names and values),
:mod:`~hal.odrive.ascii_codec.command_format` (the host's ``format_*`` functions),
:mod:`~hal.odrive.ascii_codec.command_set` (the registry: :func:`parse_command`,
:func:`format_command`), :mod:`~hal.odrive.ascii_codec.replies` (the drive's replies).
"""

from __future__ import annotations

from hal.odrive.ascii_codec.command_format import (
    format_clear_errors,
    format_encoder_set,
    format_feed_watchdog,
    format_feedback_request,
    format_pos,
    format_pos_limits,
    format_read,
    format_reboot,
    format_save_config,
    format_sync,
    format_torque,
    format_traj,
    format_vel,
    format_write,
)
from hal.odrive.ascii_codec.command_set import encode_command, format_command, parse_command
from hal.odrive.ascii_codec.commands import (
    ClearErrors,
    Command,
    EncoderSetAbs,
    EraseConfig,
    FeedbackRequest,
    FeedWatchdog,
    Help,
    Info,
    PosCmd,
    PosLimCmd,
    ReadProperty,
    Reboot,
    SaveConfig,
    Sync,
    TorqueCmd,
    TrajCmd,
    VelCmd,
    WriteProperty,
)
from hal.odrive.ascii_codec.framing import (
    MAX_LINE,
    Line,
    LineReader,
    checksum,
    frame_line,
    frame_reply,
)
from hal.odrive.ascii_codec.replies import (
    REPLY_INVALID_FORMAT,
    REPLY_INVALID_MOTOR,
    REPLY_INVALID_PROPERTY,
    REPLY_NOT_IMPLEMENTED,
    REPLY_UNKNOWN_COMMAND,
    error_reply,
    format_feedback_reply,
    format_property_reply,
    is_error_reply,
    parse_feedback_reply,
    parse_float_reply,
    parse_int_reply,
)
from hal.odrive.codec_errors import LineError

__all__ = [
    "MAX_LINE",
    "REPLY_INVALID_FORMAT",
    "REPLY_INVALID_MOTOR",
    "REPLY_INVALID_PROPERTY",
    "REPLY_NOT_IMPLEMENTED",
    "REPLY_UNKNOWN_COMMAND",
    "ClearErrors",
    "Command",
    "EncoderSetAbs",
    "EraseConfig",
    "FeedWatchdog",
    "FeedbackRequest",
    "Help",
    "Info",
    "Line",
    "LineError",
    "LineReader",
    "PosCmd",
    "PosLimCmd",
    "ReadProperty",
    "Reboot",
    "SaveConfig",
    "Sync",
    "TorqueCmd",
    "TrajCmd",
    "VelCmd",
    "WriteProperty",
    "checksum",
    "encode_command",
    "error_reply",
    "format_clear_errors",
    "format_command",
    "format_encoder_set",
    "format_feed_watchdog",
    "format_feedback_reply",
    "format_feedback_request",
    "format_pos",
    "format_pos_limits",
    "format_property_reply",
    "format_read",
    "format_reboot",
    "format_save_config",
    "format_sync",
    "format_torque",
    "format_traj",
    "format_vel",
    "format_write",
    "frame_line",
    "frame_reply",
    "is_error_reply",
    "parse_command",
    "parse_feedback_reply",
    "parse_float_reply",
    "parse_int_reply",
]
