"""The text of each host command: ``format_torque(0, 0.15)`` -> ``"c 0 0.15"``.

What the host side writes (the serial backend, tests, tools). Floats get 6 significant
digits and every argument is checked by the rules of :mod:`hal.odrive.ascii_codec.tokens`,
so the drive's parser accepts every line formatted here; a value it would refuse raises
:class:`~hal.odrive.codec_errors.LineError` instead. Frame the text with
:func:`~hal.odrive.ascii_codec.framing.frame_line`.
"""

from __future__ import annotations

from hal.odrive.ascii_codec.tokens import (
    U32_MAX,
    check_axis,
    check_value_text,
    format_cmd_float,
    parse_property,
)
from hal.odrive.codec_errors import LineError

__all__ = ["format_clear_errors", "format_encoder_set", "format_erase_config",
           "format_feed_watchdog", "format_feedback_request", "format_help", "format_info",
           "format_pos", "format_pos_limits", "format_read", "format_reboot",
           "format_save_config", "format_sync", "format_torque", "format_traj", "format_vel",
           "format_write"]


def format_torque(axis: int, torque_nm: float) -> str:
    """``c <axis> <torque_Nm>`` (6 significant digits)."""
    return f"c {check_axis(axis)} {format_cmd_float(torque_nm)}"


def format_vel(axis: int, vel_turns_s: float, torque_ff_nm: float | None = None) -> str:
    """``v <axis> <vel_turns_s> [torque_ff_Nm]``; the feed-forward is omitted if None or 0."""
    s = f"v {check_axis(axis)} {format_cmd_float(vel_turns_s)}"
    if torque_ff_nm is not None and torque_ff_nm != 0.0:
        s += " " + format_cmd_float(torque_ff_nm)  # NaN != 0.0, so NaN/inf are rejected here
    return s


def format_pos(axis: int, pos_turns: float, vel_ff_turns_s: float | None = None,
               torque_ff_nm: float | None = None) -> str:
    """``p <axis> <pos_turns> [vel_ff [torque_ff]]`` (omitted feed-forwards: 0)."""
    s = f"p {check_axis(axis)} {format_cmd_float(pos_turns)}"
    if vel_ff_turns_s is not None or torque_ff_nm is not None:
        s += " " + format_cmd_float(vel_ff_turns_s or 0.0)
    if torque_ff_nm is not None:
        s += " " + format_cmd_float(torque_ff_nm)
    return s


def format_pos_limits(axis: int, pos_turns: float, vel_limit_turns_s: float | None = None,
                      torque_limit_nm: float | None = None) -> str:
    """``q <axis> <pos_turns> [vel_lim [torque_lim]]``; a torque limit needs a velocity
    limit before it (``LineError`` ``"format"`` otherwise)."""
    s = f"q {check_axis(axis)} {format_cmd_float(pos_turns)}"
    if vel_limit_turns_s is not None:
        s += " " + format_cmd_float(vel_limit_turns_s)
    if torque_limit_nm is not None:
        if vel_limit_turns_s is None:
            raise LineError("format", "q: a torque limit needs a velocity limit before it")
        s += " " + format_cmd_float(torque_limit_nm)
    return s


def format_traj(axis: int, goal_turns: float) -> str:
    """``t <axis> <goal_turns>``."""
    return f"t {check_axis(axis)} {format_cmd_float(goal_turns)}"


def format_encoder_set(axis: int, pos_turns: float) -> str:
    """``es <axis> <pos_turns>``."""
    return f"es {check_axis(axis)} {format_cmd_float(pos_turns)}"


def format_feed_watchdog(axis: int) -> str:
    """``u <axis>``."""
    return f"u {check_axis(axis)}"


def format_feedback_request(axis: int) -> str:
    """``f <axis>``."""
    return f"f {check_axis(axis)}"


def format_read(name: str) -> str:
    """``r <property>``."""
    return f"r {parse_property(name)}"


def format_write(name: str, value: bool | int | float | str) -> str:
    """``w <property> <value>``: bools as 1/0, ints in decimal (``|value| < 2**64``),
    floats with 6 sig. digits, text as it is. Raises :class:`LineError` for a value the
    parser would refuse (NaN/inf, ``1e999``, characters outside ``A-Za-z0-9_.+-``)."""
    if isinstance(value, bool):
        text = "1" if value else "0"
    elif isinstance(value, int):
        if not -(1 << 64) < value < 1 << 64:
            raise LineError("range", "integer value beyond 64 bits")
        text = str(value)
    elif isinstance(value, float):
        text = format_cmd_float(value)
    elif isinstance(value, str):
        text = check_value_text(value)  # the parser's rule: no line it would refuse
    else:
        raise LineError("format", f"value of type {type(value).__name__}")
    return f"w {parse_property(name)} {text}"


def format_clear_errors() -> str:
    """``sc``."""
    return "sc"


def format_save_config() -> str:
    """``ss``."""
    return "ss"


def format_reboot() -> str:
    """``sr``."""
    return "sr"


def format_erase_config() -> str:
    """``se``."""
    return "se"


def format_info() -> str:
    """``i``."""
    return "i"


def format_help() -> str:
    """``h``."""
    return "h"


def format_sync(seq: int) -> str:
    """``y <seq>`` (our lockstep extension); seq 0..2**32-1."""
    if not 0 <= seq <= U32_MAX:
        raise LineError("range", f"seq {seq!r}")
    return f"y {seq}"
