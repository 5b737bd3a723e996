"""The ASCII command set: for each command its letter(s), its parser and its formatter.

:data:`COMMAND_SET` is the registry. :func:`parse_command` (the drive side) looks a line's
first word up in it, checks the argument count and hands the words to that command's
parser; :func:`format_command` (the host side) looks a command's class up and formats it,
so that ``parse_command(format_command(cmd)) == cmd`` for every command.

=====  ===========================  ===================================================
word   arguments                    command
=====  ===========================  ===================================================
c      axis torque                  :class:`TorqueCmd`
v      axis vel [torque_ff]         :class:`VelCmd`
p      axis pos [vel_ff [torque]]   :class:`PosCmd`
q      axis pos [vel_lim [t_lim]]   :class:`PosLimCmd`
t      axis goal                    :class:`TrajCmd`
es     axis pos                     :class:`EncoderSetAbs`
u      axis                         :class:`FeedWatchdog`
f      axis                         :class:`FeedbackRequest`
r      property                     :class:`ReadProperty`
w      property value               :class:`WriteProperty`
sc ss  -                            :class:`ClearErrors`, :class:`SaveConfig`
sr se  -                            :class:`Reboot`, :class:`EraseConfig`
i h    -                            :class:`Info`, :class:`Help`
y      seq (u32)                    :class:`Sync` (our lockstep extension)
=====  ===========================  ===================================================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

from hal.odrive.ascii_codec import command_format as fmt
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
from hal.odrive.ascii_codec.framing import frame_line
from hal.odrive.ascii_codec.tokens import (
    U32_MAX,
    check_value_text,
    parse_axis,
    parse_float,
    parse_property,
    parse_uint,
)
from hal.odrive.codec_errors import LineError

__all__ = ["COMMAND_SET", "CommandSyntax", "encode_command", "format_command",
           "parse_command"]


@dataclass(frozen=True, slots=True)
class CommandSyntax:
    """One command of the set.

    ``word``: its first word; ``cls``: its dataclass; ``min_args`` / ``max_args``: how many
    words may follow; ``parse``: the command from the line's words (the first included,
    their count already checked); ``format``: the line text of a command.
    """

    word: str
    cls: type
    min_args: int
    max_args: int | None
    parse: Callable[[list[str]], Command]
    format: Callable[[Any], str]


# Each parser reads the words in the order the checks were always made, so that a line
# with several bad words reports the same one.

def _torque(t: list[str]) -> Command:
    return TorqueCmd(parse_axis(t[1]), parse_float(t[2]))


def _vel(t: list[str]) -> Command:
    ff = parse_float(t[3]) if len(t) == 4 else 0.0
    return VelCmd(parse_axis(t[1]), parse_float(t[2]), ff)


def _pos(t: list[str]) -> Command:
    vals = [parse_float(w) for w in t[2:]] + [0.0, 0.0]
    return PosCmd(parse_axis(t[1]), vals[0], vals[1], vals[2])


def _pos_limits(t: list[str]) -> Command:
    pos = parse_float(t[2])
    lims: list[float | None] = [parse_float(w) for w in t[3:]]
    lims += [None, None]
    return PosLimCmd(parse_axis(t[1]), pos, lims[0], lims[1])


def _traj(t: list[str]) -> Command:
    return TrajCmd(parse_axis(t[1]), parse_float(t[2]))


def _encoder_set(t: list[str]) -> Command:
    return EncoderSetAbs(parse_axis(t[1]), parse_float(t[2]))


def _write(t: list[str]) -> Command:
    return WriteProperty(parse_property(t[1]), check_value_text(t[2]))


_CLEAR_ERRORS: Final = ClearErrors()
_SAVE_CONFIG: Final = SaveConfig()
_REBOOT: Final = Reboot()

COMMAND_SET: Final[tuple[CommandSyntax, ...]] = (
    CommandSyntax("c", TorqueCmd, 2, None, _torque,
                  lambda c: fmt.format_torque(c.axis, c.torque_nm)),
    CommandSyntax("v", VelCmd, 2, 3, _vel,
                  lambda c: fmt.format_vel(c.axis, c.vel_turns_s, c.torque_ff_nm)),
    CommandSyntax("p", PosCmd, 2, 4, _pos,
                  lambda c: fmt.format_pos(c.axis, c.pos_turns, c.vel_ff_turns_s,
                                           c.torque_ff_nm)),
    CommandSyntax("q", PosLimCmd, 2, 4, _pos_limits,
                  lambda c: fmt.format_pos_limits(c.axis, c.pos_turns, c.vel_limit_turns_s,
                                                  c.torque_limit_nm)),
    CommandSyntax("t", TrajCmd, 2, None, _traj,
                  lambda c: fmt.format_traj(c.axis, c.goal_turns)),
    CommandSyntax("es", EncoderSetAbs, 2, None, _encoder_set,
                  lambda c: fmt.format_encoder_set(c.axis, c.pos_turns)),
    CommandSyntax("u", FeedWatchdog, 1, None, lambda t: FeedWatchdog(parse_axis(t[1])),
                  lambda c: fmt.format_feed_watchdog(c.axis)),
    CommandSyntax("f", FeedbackRequest, 1, None, lambda t: FeedbackRequest(parse_axis(t[1])),
                  lambda c: fmt.format_feedback_request(c.axis)),
    CommandSyntax("r", ReadProperty, 1, None, lambda t: ReadProperty(parse_property(t[1])),
                  lambda c: fmt.format_read(c.name)),
    CommandSyntax("w", WriteProperty, 2, None, _write,
                  lambda c: fmt.format_write(c.name, c.value)),
    CommandSyntax("sc", ClearErrors, 0, None, lambda t: _CLEAR_ERRORS,
                  lambda c: fmt.format_clear_errors()),
    CommandSyntax("ss", SaveConfig, 0, None, lambda t: _SAVE_CONFIG,
                  lambda c: fmt.format_save_config()),
    CommandSyntax("sr", Reboot, 0, None, lambda t: _REBOOT, lambda c: fmt.format_reboot()),
    CommandSyntax("se", EraseConfig, 0, None, lambda t: EraseConfig(),
                  lambda c: fmt.format_erase_config()),
    CommandSyntax("i", Info, 0, None, lambda t: Info(), lambda c: fmt.format_info()),
    CommandSyntax("h", Help, 0, None, lambda t: Help(), lambda c: fmt.format_help()),
    CommandSyntax("y", Sync, 1, None, lambda t: Sync(parse_uint(t[1], U32_MAX)),
                  lambda c: fmt.format_sync(c.seq)),
)
"""Every command of the set, in the order of the table above."""

_BY_WORD: Final[dict[str, CommandSyntax]] = {s.word: s for s in COMMAND_SET}
_BY_CLASS: Final[dict[type, CommandSyntax]] = {s.cls: s for s in COMMAND_SET}


def _check_arg_count(toks: list[str], lo: int, hi: int | None) -> None:
    n = len(toks) - 1
    if not lo <= n <= (lo if hi is None else hi):
        raise LineError("arg_count", f"{toks[0]!r} takes {lo}..{hi or lo} args, got {n}")


def parse_command(line: str) -> Command:
    """Parse one host->drive command text (as yielded by ``LineReader``).

    Raises :class:`LineError` for an unknown command, a wrong argument count, a bad number,
    NaN/inf, an axis other than 0/1, a bad property name or stray ``*``/``;``.
    """
    toks = line.split()
    if not toks:
        raise LineError("format", "empty command")
    if "*" in line or ";" in line:
        raise LineError("format", "checksum/comment must be stripped before parsing")
    syntax = _BY_WORD.get(toks[0])
    if syntax is None:
        raise LineError("unknown_command", toks[0])
    _check_arg_count(toks, syntax.min_args, syntax.max_args)
    return syntax.parse(toks)


def format_command(cmd: Command) -> str:
    """Format any :data:`Command` dataclass as its line text (inverse of parse_command)."""
    for cls in type(cmd).__mro__:
        syntax = _BY_CLASS.get(cls)
        if syntax is not None:
            return syntax.format(cmd)
    raise LineError("format", f"not a command: {cmd!r}")


def encode_command(cmd: Command, with_checksum: bool = True) -> bytes:
    """``frame_line(format_command(cmd), with_checksum)``."""
    return frame_line(format_command(cmd), with_checksum)
