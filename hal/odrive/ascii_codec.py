"""Codec for the ODrive ASCII (UART) protocol, plus our lockstep ``y`` extension.

This module is the single definition of the bytes of every ASCII line the project uses,
shared by the host-side HAL (formats commands, parses replies) and the simulated drive
(parses commands, formats replies). No I/O, no clocks.

Wire facts (see ``/work/shared/odrive/PROTOCOL.md``):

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
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, TypeAlias

__all__ = [
    "MAX_LINE",
    "REPLY_INVALID_FORMAT",
    "REPLY_INVALID_MOTOR",
    "REPLY_INVALID_PROPERTY",
    "REPLY_NOT_IMPLEMENTED",
    "REPLY_UNKNOWN_COMMAND",
    "EncoderSetAbs",
    "EraseConfig",
    "Help",
    "Info",
    "PosCmd",
    "PosLimCmd",
    "TrajCmd",
    "format_encoder_set",
    "format_pos",
    "format_pos_limits",
    "format_traj",
    "ClearErrors",
    "Command",
    "FeedWatchdog",
    "FeedbackRequest",
    "Line",
    "LineError",
    "LineReader",
    "ReadProperty",
    "Reboot",
    "SaveConfig",
    "Sync",
    "TorqueCmd",
    "VelCmd",
    "WriteProperty",
    "checksum",
    "encode_command",
    "error_reply",
    "format_clear_errors",
    "format_command",
    "format_feed_watchdog",
    "format_feedback_reply",
    "format_feedback_request",
    "format_property_reply",
    "format_read",
    "format_reboot",
    "format_save_config",
    "format_sync",
    "format_torque",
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

MAX_LINE: Final = 256
"""Maximum characters in a line, excluding its terminator."""

REPLY_INVALID_PROPERTY: Final = "invalid property"
REPLY_INVALID_FORMAT: Final = "invalid command format"
REPLY_INVALID_MOTOR: Final = "invalid motor"
REPLY_UNKNOWN_COMMAND: Final = "unknown command"
REPLY_NOT_IMPLEMENTED: Final = "not implemented"
_ERROR_REPLIES: Final = frozenset(
    {REPLY_INVALID_PROPERTY, REPLY_INVALID_FORMAT, REPLY_INVALID_MOTOR, REPLY_UNKNOWN_COMMAND,
     REPLY_NOT_IMPLEMENTED}
)

_CMD_FLOAT_FMT: Final = ".6g"
_REPLY_FLOAT_FMT: Final = ".6f"
_N_AXES: Final = 2
_U32_MAX: Final = 0xFFFF_FFFF


class LineError(ValueError):
    """An ASCII line (or a value to format) is invalid.

    ``reason`` is one of ``"unknown_command"``, ``"arg_count"``, ``"number"`` (not a
    plain decimal number), ``"non_finite"`` (NaN/inf), ``"axis"`` (axis not 0/1),
    ``"property"`` (bad property name), ``"range"`` (integer out of range), ``"format"``
    (other malformed text, e.g. forbidden characters), ``"error_reply"`` (the drive
    answered with an error string where a value was expected).
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason: str = reason
        self.detail: str = detail


# --------------------------------------------------------------------------- framing


def checksum(payload: bytes) -> int:
    """XOR of all bytes of ``payload`` (0..255); written in decimal after ``*``."""
    c = 0
    for b in payload:
        c ^= b
    return c


# printable ASCII except the terminators and the checksum / comment markers
_FRAMEABLE_RE: Final = re.compile(r"[\x20-\x7e]*")
_FORBIDDEN_IN_TEXT: Final = frozenset("\r\n!*;")


def _check_frameable(text: str) -> bytes:
    if _FRAMEABLE_RE.fullmatch(text) is None or not _FORBIDDEN_IN_TEXT.isdisjoint(text):
        raise LineError("format", f"cannot frame {text!r}")
    return text.encode("ascii")


def frame_line(command: str, with_checksum: bool = True) -> bytes:
    """Frame a host command: ``command[*checksum]\\n`` as bytes.

    Example: ``frame_line("c 0 0.15")`` -> ``b"c 0 0.15*73\\n"`` (checksum = XOR of the
    bytes of ``"c 0 0.15"``). Raises :class:`LineError` (``"format"``) if ``command``
    contains non-printable/non-ASCII characters, a terminator, ``*`` or ``;``, or the
    framed line would exceed :data:`MAX_LINE`.
    """
    raw = _check_frameable(command)
    if with_checksum:
        raw = b"%s*%d" % (raw, checksum(raw))
    if len(raw) > MAX_LINE:
        raise LineError("format", f"line of {len(raw)} characters exceeds {MAX_LINE}")
    return raw + b"\n"


def frame_reply(text: str, with_checksum: bool) -> bytes:
    """Frame a drive reply: ``text[*checksum]\\r\\n`` as bytes.

    Add the checksum iff the request carried one. Raises :class:`LineError` like
    :func:`frame_line`.
    """
    raw = _check_frameable(text)
    if with_checksum:
        raw = b"%s*%d" % (raw, checksum(raw))
    if len(raw) > MAX_LINE:
        raise LineError("format", f"reply of {len(raw)} characters exceeds {MAX_LINE}")
    return raw + b"\r\n"


@dataclass(frozen=True, slots=True)
class Line:
    """One accepted line from :class:`LineReader`.

    ``text``: the command/reply with checksum, comment and surrounding whitespace removed.
    ``checksummed``: the line carried a (valid) checksum, so a reply must carry one too.
    ``value`` / ``error``: set only when the reader has a ``parse`` function: the parsed
    value, or the :class:`LineError` it raised (such lines count as malformed but are still
    yielded so that the drive can send an error reply).
    """

    text: str
    checksummed: bool
    value: object = None
    error: LineError | None = None


_TERMINATOR_RE: Final = re.compile(rb"[\r\n!]")
# anything but printable ASCII and tab is garbage
_GARBAGE_RE: Final = re.compile(rb"[^\x20-\x7e\t]")


class LineReader:
    """Incremental line splitter/validator for either direction of the ASCII protocol.

    :meth:`feed` takes raw bytes as they arrive and returns the complete, valid lines as
    :class:`Line` objects. It never raises on bad input; problems are counted:

    * ``lines_ok``: lines accepted (and, with ``parse``, parsed);
    * ``malformed``: total of the following rejected lines;
    * ``overlong``: more than ``max_line`` characters before a terminator; the rest of the
      line up to the next terminator is discarded (resynchronisation);
    * ``garbage``: bytes that are not printable ASCII (or tab);
    * ``bad_checksum``: checksum present but wrong or not a decimal 0..255;
    * ``missing_checksum``: no checksum although ``require_checksum`` is set;
    * ``unparsable``: empty command before a checksum, or ``parse`` raised LineError.

    Empty lines (e.g. between ``\\r`` and ``\\n``) and comment-only lines are skipped
    without being counted.

    ``parse`` (optional) is applied to each accepted line's text, e.g. :func:`parse_command`
    on the drive side; only :class:`LineError` is caught.
    """

    __slots__ = (
        "require_checksum",
        "max_line",
        "parse",
        "lines_ok",
        "malformed",
        "overlong",
        "garbage",
        "bad_checksum",
        "missing_checksum",
        "unparsable",
        "_buf",
        "_discarding",
    )

    def __init__(
        self,
        require_checksum: bool = False,
        max_line: int = MAX_LINE,
        parse: Callable[[str], object] | None = None,
    ) -> None:
        self.require_checksum = require_checksum
        self.max_line = max_line
        self.parse = parse
        self.lines_ok = 0
        self.malformed = 0
        self.overlong = 0
        self.garbage = 0
        self.bad_checksum = 0
        self.missing_checksum = 0
        self.unparsable = 0
        self._buf = bytearray()
        self._discarding = False

    @property
    def pending(self) -> int:
        """Bytes buffered waiting for a terminator."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop any partial line (counters are kept)."""
        self._buf.clear()
        self._discarding = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[Line]:
        """Add received bytes; return the lines completed by them (possibly none)."""
        buf = self._buf
        buf += data
        out: list[Line] = []
        search = _TERMINATOR_RE.search
        start = 0
        while True:
            m = search(buf, start)
            if m is None:
                break
            end = m.start()
            if self._discarding:
                self._discarding = False  # end of an overlong line: resynchronised
            elif end > start:
                line = self._accept(bytes(buf[start:end]))
                if line is not None:
                    out.append(line)
            start = end + 1
        if start:
            del buf[:start]
        if len(buf) > self.max_line:
            if not self._discarding:
                self._reject_overlong()
                self._discarding = True
            buf.clear()
        return out

    def _reject_overlong(self) -> None:
        self.overlong += 1
        self.malformed += 1

    def _accept(self, raw: bytes) -> Line | None:
        if len(raw) > self.max_line:
            self._reject_overlong()
            return None
        if _GARBAGE_RE.search(raw) is not None:
            self.garbage += 1
            self.malformed += 1
            return None
        text = raw.decode("ascii")
        semi = text.find(";")
        if semi >= 0:
            text = text[:semi]
        star = text.find("*")
        if star >= 0:
            body = text[:star]
            digits = text[star + 1 :].strip()
            if (
                not digits.isdigit()
                or len(digits) > 3
                or int(digits) != checksum(body.encode("ascii"))
            ):
                self.bad_checksum += 1
                self.malformed += 1
                return None
            checksummed = True
        else:
            if self.require_checksum and text.strip():
                self.missing_checksum += 1
                self.malformed += 1
                return None
            body = text
            checksummed = False
        body = body.strip()
        if not body:
            if checksummed:
                self.unparsable += 1
                self.malformed += 1
            return None
        if self.parse is None:
            self.lines_ok += 1
            return Line(body, checksummed)
        try:
            value = self.parse(body)
        except LineError as exc:
            self.unparsable += 1
            self.malformed += 1
            return Line(body, checksummed, None, exc)
        self.lines_ok += 1
        return Line(body, checksummed, value)


# --------------------------------------------------------------------------- commands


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

# re.ASCII: ``\d`` is 0-9 only (str.isdigit, int() and float() also take other scripts'
# digits, such as "\uff11", which no drive sends).
_FLOAT_RE: Final = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_NONFINITE_RE: Final = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE | re.ASCII)
_UINT_RE: Final = re.compile(r"\d+", re.ASCII)
_INT_RE: Final = re.compile(r"[+-]?\d+", re.ASCII)
_PROPERTY_RE: Final = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*")
_VALUE_RE: Final = re.compile(r"[A-Za-z0-9_.+\-]+")
_isfinite = math.isfinite


def _parse_float(tok: str) -> float:
    if _FLOAT_RE.fullmatch(tok) is None:
        if _NONFINITE_RE.fullmatch(tok) is not None:
            raise LineError("non_finite", tok)
        raise LineError("number", tok)
    v = float(tok)
    if not _isfinite(v):  # e.g. 1e999
        raise LineError("non_finite", tok)
    return v


_MAX_INT_DIGITS: Final = 40
"""Longest integer text converted (far beyond u64; Python refuses > 4300 digits)."""


def _parse_uint(tok: str, limit: int) -> int:
    if _UINT_RE.fullmatch(tok) is None:
        raise LineError("number", tok[:40])
    if len(tok) > _MAX_INT_DIGITS:
        raise LineError("range", f"{tok[:20]}... ({len(tok)} digits)")
    v = int(tok)
    if v > limit:
        raise LineError("range", tok)
    return v


def _parse_axis(tok: str) -> int:
    if _UINT_RE.fullmatch(tok) is None:
        raise LineError("number", f"axis {tok!r}")
    if len(tok) > 3 or int(tok) >= _N_AXES:
        raise LineError("axis", f"axis {tok!r} is not 0 or 1")
    return int(tok)


def _parse_property(tok: str) -> str:
    if _PROPERTY_RE.fullmatch(tok) is None:
        raise LineError("property", tok)
    return tok


def _check_value(value: str) -> str:
    """The value text of ``w``: letters, digits, ``_.+-``; not NaN/inf (nor 1e999)."""
    if _NONFINITE_RE.fullmatch(value) is not None:
        raise LineError("non_finite", value)
    if _VALUE_RE.fullmatch(value) is None:
        raise LineError("format", f"value {value[:40]!r}")
    if _FLOAT_RE.fullmatch(value) is not None and not _isfinite(float(value)):
        raise LineError("non_finite", value[:40])
    return value


def _nargs(toks: list[str], lo: int, hi: int | None = None) -> None:
    n = len(toks) - 1
    if not lo <= n <= (lo if hi is None else hi):
        raise LineError("arg_count", f"{toks[0]!r} takes {lo}..{hi or lo} args, got {n}")


_SC: Final = ClearErrors()
_SS: Final = SaveConfig()
_SR: Final = Reboot()


def parse_command(line: str) -> Command:
    """Parse one host->drive command text (as yielded by :class:`LineReader`).

    Raises :class:`LineError` for an unknown command, a wrong argument count, a bad number,
    NaN/inf, an axis other than 0/1, a bad property name or stray ``*``/``;``.
    """
    toks = line.split()
    if not toks:
        raise LineError("format", "empty command")
    if "*" in line or ";" in line:
        raise LineError("format", "checksum/comment must be stripped before parsing")
    op = toks[0]
    if op == "c":
        _nargs(toks, 2)
        return TorqueCmd(_parse_axis(toks[1]), _parse_float(toks[2]))
    if op == "v":
        _nargs(toks, 2, 3)
        ff = _parse_float(toks[3]) if len(toks) == 4 else 0.0
        return VelCmd(_parse_axis(toks[1]), _parse_float(toks[2]), ff)
    if op == "p":
        _nargs(toks, 2, 4)
        vals = [_parse_float(t) for t in toks[2:]] + [0.0, 0.0]
        return PosCmd(_parse_axis(toks[1]), vals[0], vals[1], vals[2])
    if op == "q":
        _nargs(toks, 2, 4)
        pos = _parse_float(toks[2])
        lims = [_parse_float(t) for t in toks[3:]] + [None, None]
        return PosLimCmd(_parse_axis(toks[1]), pos, lims[0], lims[1])
    if op == "t":
        _nargs(toks, 2)
        return TrajCmd(_parse_axis(toks[1]), _parse_float(toks[2]))
    if op == "es":
        _nargs(toks, 2)
        return EncoderSetAbs(_parse_axis(toks[1]), _parse_float(toks[2]))
    if op == "u":
        _nargs(toks, 1)
        return FeedWatchdog(_parse_axis(toks[1]))
    if op == "f":
        _nargs(toks, 1)
        return FeedbackRequest(_parse_axis(toks[1]))
    if op == "r":
        _nargs(toks, 1)
        return ReadProperty(_parse_property(toks[1]))
    if op == "w":
        _nargs(toks, 2)
        return WriteProperty(_parse_property(toks[1]), _check_value(toks[2]))
    if op == "sc":
        _nargs(toks, 0)
        return _SC
    if op == "ss":
        _nargs(toks, 0)
        return _SS
    if op == "sr":
        _nargs(toks, 0)
        return _SR
    if op == "se":
        _nargs(toks, 0)
        return EraseConfig()
    if op == "i":
        _nargs(toks, 0)
        return Info()
    if op == "h":
        _nargs(toks, 0)
        return Help()
    if op == "y":
        _nargs(toks, 1)
        return Sync(_parse_uint(toks[1], _U32_MAX))
    raise LineError("unknown_command", op)


# --------------------------------------------------------------------------- host side


def _fmt_cmd_float(x: float) -> str:
    if not _isfinite(x):
        raise LineError("non_finite", repr(x))
    return format(x, _CMD_FLOAT_FMT)


def _fmt_axis(axis: int) -> int:
    if axis not in (0, 1):
        raise LineError("axis", f"axis {axis!r} is not 0 or 1")
    return axis


def format_torque(axis: int, torque_nm: float) -> str:
    """``c <axis> <torque_Nm>`` (6 significant digits)."""
    return f"c {_fmt_axis(axis)} {_fmt_cmd_float(torque_nm)}"


def format_vel(axis: int, vel_turns_s: float, torque_ff_nm: float | None = None) -> str:
    """``v <axis> <vel_turns_s> [torque_ff_Nm]``; the feed-forward is omitted if None or 0."""
    s = f"v {_fmt_axis(axis)} {_fmt_cmd_float(vel_turns_s)}"
    if torque_ff_nm is not None and torque_ff_nm != 0.0:
        s += " " + _fmt_cmd_float(torque_ff_nm)  # NaN != 0.0, so NaN/inf are rejected here
    return s


def format_pos(axis: int, pos_turns: float, vel_ff_turns_s: float | None = None,
               torque_ff_nm: float | None = None) -> str:
    """``p <axis> <pos_turns> [vel_ff [torque_ff]]`` (omitted feed-forwards: 0)."""
    s = f"p {_fmt_axis(axis)} {_fmt_cmd_float(pos_turns)}"
    if vel_ff_turns_s is not None or torque_ff_nm is not None:
        s += " " + _fmt_cmd_float(vel_ff_turns_s or 0.0)
    if torque_ff_nm is not None:
        s += " " + _fmt_cmd_float(torque_ff_nm)
    return s


def format_pos_limits(axis: int, pos_turns: float, vel_limit_turns_s: float | None = None,
                      torque_limit_nm: float | None = None) -> str:
    """``q <axis> <pos_turns> [vel_lim [torque_lim]]``; a torque limit needs a velocity
    limit before it (``LineError`` ``"format"`` otherwise)."""
    s = f"q {_fmt_axis(axis)} {_fmt_cmd_float(pos_turns)}"
    if vel_limit_turns_s is not None:
        s += " " + _fmt_cmd_float(vel_limit_turns_s)
    if torque_limit_nm is not None:
        if vel_limit_turns_s is None:
            raise LineError("format", "q: a torque limit needs a velocity limit before it")
        s += " " + _fmt_cmd_float(torque_limit_nm)
    return s


def format_traj(axis: int, goal_turns: float) -> str:
    """``t <axis> <goal_turns>``."""
    return f"t {_fmt_axis(axis)} {_fmt_cmd_float(goal_turns)}"


def format_encoder_set(axis: int, pos_turns: float) -> str:
    """``es <axis> <pos_turns>``."""
    return f"es {_fmt_axis(axis)} {_fmt_cmd_float(pos_turns)}"


def format_feed_watchdog(axis: int) -> str:
    """``u <axis>``."""
    return f"u {_fmt_axis(axis)}"


def format_feedback_request(axis: int) -> str:
    """``f <axis>``."""
    return f"f {_fmt_axis(axis)}"


def format_read(name: str) -> str:
    """``r <property>``."""
    return f"r {_parse_property(name)}"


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
        text = _fmt_cmd_float(value)
    elif isinstance(value, str):
        text = _check_value(value)  # the parser's rule: no line it would refuse
    else:
        raise LineError("format", f"value of type {type(value).__name__}")
    return f"w {_parse_property(name)} {text}"


def format_clear_errors() -> str:
    """``sc``."""
    return "sc"


def format_save_config() -> str:
    """``ss``."""
    return "ss"


def format_reboot() -> str:
    """``sr``."""
    return "sr"


def format_sync(seq: int) -> str:
    """``y <seq>`` (our lockstep extension); seq 0..2**32-1."""
    if not 0 <= seq <= _U32_MAX:
        raise LineError("range", f"seq {seq!r}")
    return f"y {seq}"


def format_command(cmd: Command) -> str:
    """Format any :data:`Command` dataclass as its line text (inverse of parse_command)."""
    if isinstance(cmd, TorqueCmd):
        return format_torque(cmd.axis, cmd.torque_nm)
    if isinstance(cmd, VelCmd):
        return format_vel(cmd.axis, cmd.vel_turns_s, cmd.torque_ff_nm)
    if isinstance(cmd, PosCmd):
        return format_pos(cmd.axis, cmd.pos_turns, cmd.vel_ff_turns_s, cmd.torque_ff_nm)
    if isinstance(cmd, PosLimCmd):
        return format_pos_limits(cmd.axis, cmd.pos_turns, cmd.vel_limit_turns_s,
                                 cmd.torque_limit_nm)
    if isinstance(cmd, TrajCmd):
        return format_traj(cmd.axis, cmd.goal_turns)
    if isinstance(cmd, EncoderSetAbs):
        return format_encoder_set(cmd.axis, cmd.pos_turns)
    if isinstance(cmd, EraseConfig):
        return "se"
    if isinstance(cmd, Info):
        return "i"
    if isinstance(cmd, Help):
        return "h"
    if isinstance(cmd, FeedWatchdog):
        return format_feed_watchdog(cmd.axis)
    if isinstance(cmd, FeedbackRequest):
        return format_feedback_request(cmd.axis)
    if isinstance(cmd, ReadProperty):
        return format_read(cmd.name)
    if isinstance(cmd, WriteProperty):
        return format_write(cmd.name, cmd.value)
    if isinstance(cmd, ClearErrors):
        return "sc"
    if isinstance(cmd, SaveConfig):
        return "ss"
    if isinstance(cmd, Reboot):
        return "sr"
    if isinstance(cmd, Sync):
        return format_sync(cmd.seq)
    raise LineError("format", f"not a command: {cmd!r}")


def encode_command(cmd: Command, with_checksum: bool = True) -> bytes:
    """``frame_line(format_command(cmd), with_checksum)``."""
    return frame_line(format_command(cmd), with_checksum)


def is_error_reply(text: str) -> bool:
    """True if a reply text is one of the drive's error strings."""
    return text in _ERROR_REPLIES


def parse_feedback_reply(line: str) -> tuple[float, float]:
    """Parse the reply to ``f <axis>``: ``"<pos_turns> <vel_turns_s>"`` -> (pos, vel).

    Raises :class:`LineError` (``"error_reply"``, ``"arg_count"``, ``"number"``,
    ``"non_finite"``).
    """
    text = line.strip()
    if text in _ERROR_REPLIES:
        raise LineError("error_reply", text)
    toks = text.split()
    if len(toks) != 2:
        raise LineError("arg_count", f"feedback reply {line!r}")
    return _parse_float(toks[0]), _parse_float(toks[1])


def parse_float_reply(line: str, allow_non_finite: bool = False) -> float:
    """Parse a float property value reply (``allow_non_finite`` admits nan/inf, e.g. limits)."""
    text = line.strip()
    if text in _ERROR_REPLIES:
        raise LineError("error_reply", text)
    if allow_non_finite and _NONFINITE_RE.fullmatch(text) is not None:
        return float(text)
    return _parse_float(text)


def parse_int_reply(line: str) -> int:
    """Parse an integer property value reply (optionally signed decimal)."""
    text = line.strip()
    if text in _ERROR_REPLIES:
        raise LineError("error_reply", text)
    if _INT_RE.fullmatch(text) is None:
        raise LineError("number", text[:40])
    if len(text) > _MAX_INT_DIGITS:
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


def error_reply(err: LineError) -> str:
    """The drive's reply text for a command that failed to parse.

    ``"axis"`` -> ``invalid motor``; ``"property"`` -> ``invalid property``;
    ``"unknown_command"`` -> ``unknown command`` (as the firmware answers a line whose first
    letter it does not know); anything else -> ``invalid command format``.
    """
    if err.reason == "axis":
        return REPLY_INVALID_MOTOR
    if err.reason == "property":
        return REPLY_INVALID_PROPERTY
    if err.reason == "unknown_command":
        return REPLY_UNKNOWN_COMMAND
    return REPLY_INVALID_FORMAT
