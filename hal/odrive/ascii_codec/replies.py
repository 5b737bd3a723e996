"""The drive's replies: parsed on the host side, formatted on the drive side.

The drive answers ``f`` and ``r`` with one line each, and a command it refuses with one of
its error strings (``REPLY_*``); it does not echo. Replies use fixed 6 decimals for floats
(printf ``%f``, e.g. ``12.500000``), as ODrive's firmware prints them: positions keep a
1e-6 turn resolution however many turns the wheel has made. The parsers accept any plain
decimal number (:mod:`hal.odrive.ascii_codec.tokens`).
"""

from __future__ import annotations

from typing import Final

from hal.odrive.ascii_codec.tokens import INT_RE, MAX_INT_DIGITS, NONFINITE_RE, parse_float
from hal.odrive.codec_errors import LineError

__all__ = ["REPLY_INVALID_FORMAT", "REPLY_INVALID_MOTOR", "REPLY_INVALID_PROPERTY",
           "REPLY_NOT_IMPLEMENTED", "REPLY_UNKNOWN_COMMAND", "error_reply",
           "format_feedback_reply", "format_property_reply", "is_error_reply",
           "parse_feedback_reply", "parse_float_reply", "parse_int_reply"]

REPLY_INVALID_PROPERTY: Final = "invalid property"
REPLY_INVALID_FORMAT: Final = "invalid command format"
REPLY_INVALID_MOTOR: Final = "invalid motor"
REPLY_UNKNOWN_COMMAND: Final = "unknown command"
REPLY_NOT_IMPLEMENTED: Final = "not implemented"
_ERROR_REPLIES: Final = frozenset(
    {REPLY_INVALID_PROPERTY, REPLY_INVALID_FORMAT, REPLY_INVALID_MOTOR, REPLY_UNKNOWN_COMMAND,
     REPLY_NOT_IMPLEMENTED}
)
_REPLY_FLOAT_FMT: Final = ".6f"

# --------------------------------------------------------------------------- host side


def is_error_reply(text: str) -> bool:
    """True if a reply text is one of the drive's error strings."""
    return text in _ERROR_REPLIES


def _value_text(line: str) -> str:
    """The reply without surrounding whitespace; ``"error_reply"`` for an error string."""
    text = line.strip()
    if text in _ERROR_REPLIES:
        raise LineError("error_reply", text)
    return text


def parse_feedback_reply(line: str) -> tuple[float, float]:
    """Parse the reply to ``f <axis>``: ``"<pos_turns> <vel_turns_s>"`` -> (pos, vel).

    Raises :class:`LineError` (``"error_reply"``, ``"arg_count"``, ``"number"``,
    ``"non_finite"``).
    """
    toks = _value_text(line).split()
    if len(toks) != 2:
        raise LineError("arg_count", f"feedback reply {line!r}")
    return parse_float(toks[0]), parse_float(toks[1])


def parse_float_reply(line: str, allow_non_finite: bool = False) -> float:
    """Parse a float property value reply (``allow_non_finite`` admits nan/inf, e.g. limits)."""
    text = _value_text(line)
    if allow_non_finite and NONFINITE_RE.fullmatch(text) is not None:
        return float(text)
    return parse_float(text)


def parse_int_reply(line: str) -> int:
    """Parse an integer property value reply (optionally signed decimal)."""
    text = _value_text(line)
    if INT_RE.fullmatch(text) is None:
        raise LineError("number", text[:40])
    if len(text) > MAX_INT_DIGITS:
        raise LineError("range", f"{text[:20]}... ({len(text)} characters)")
    return int(text)


# --------------------------------------------------------------------------- drive side


def format_feedback_reply(pos_turns: float, vel_turns_s: float) -> str:
    """Reply to ``f``: ``"<pos_turns> <vel_turns_s>"`` with 6 decimals each (printf ``%f``)."""
    return f"{pos_turns:{_REPLY_FLOAT_FMT}} {vel_turns_s:{_REPLY_FLOAT_FMT}}"


def format_property_reply(value: bool | int | float | str) -> str:
    """Reply to ``r``: bools as 1/0, ints in decimal, floats with 6 decimals (nan/inf as is)."""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return format(value, _REPLY_FLOAT_FMT)
    return value


_REPLY_OF_REASON: Final[dict[str, str]] = {
    "axis": REPLY_INVALID_MOTOR,
    "property": REPLY_INVALID_PROPERTY,
    "unknown_command": REPLY_UNKNOWN_COMMAND,
}


def error_reply(err: LineError) -> str:
    """The drive's reply text for a command that failed to parse.

    ``"axis"`` -> ``invalid motor``; ``"property"`` -> ``invalid property``;
    ``"unknown_command"`` -> ``unknown command`` (as the firmware answers a line whose first
    letter it does not know); anything else -> ``invalid command format``.
    """
    return _REPLY_OF_REASON.get(err.reason, REPLY_INVALID_FORMAT)
