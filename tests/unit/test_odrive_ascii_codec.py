"""Tests of the ODrive ASCII codec: framing, LineReader robustness, command parsing."""

from __future__ import annotations

import math
import random

import pytest

from hal.odrive import ascii_codec as a

# --------------------------------------------------------------------------- framing


def _xor(data: bytes) -> int:
    out = 0
    for b in data:
        out ^= b
    return out


@pytest.mark.parametrize("payload", [b"", b"a", b"c 0 0.15", b"f 1", bytes(range(32, 127))])
def test_checksum(payload: bytes) -> None:
    assert a.checksum(payload) == _xor(payload)


def test_checksum_known_values() -> None:
    assert a.checksum(b"c 0 0.15") == 73
    assert a.checksum(b"f 0") == ord("f") ^ ord(" ") ^ ord("0")


def test_frame_line_and_reply() -> None:
    assert a.frame_line("c 0 0.15") == b"c 0 0.15*73\n"
    assert a.frame_line("c 0 0.15", with_checksum=False) == b"c 0 0.15\n"
    assert a.frame_reply("1.000000 -2.000000", True) == b"1.000000 -2.000000*%d\r\n" % (
        _xor(b"1.000000 -2.000000")
    )
    assert a.frame_reply("invalid motor", False) == b"invalid motor\r\n"


@pytest.mark.parametrize("bad", ["c 0 1\n", "c 0 1!", "a*b", "x;y", "caf\u00e9", "\x00", "x" * 300])
def test_frame_rejects_unframeable(bad: str) -> None:
    with pytest.raises(a.LineError) as ei:
        a.frame_line(bad)
    assert ei.value.reason == "format"
    with pytest.raises(a.LineError):
        a.frame_reply(bad, False)


# --------------------------------------------------------------------------- LineReader


def test_reader_splits_on_all_terminators_and_incremental() -> None:
    r = a.LineReader()
    stream = b"f 0\rf 1\nsc!u 0\r\n\r\n" + a.frame_line("c 1 -0.5")
    got: list[a.Line] = []
    for i in range(len(stream)):  # one byte at a time
        got += r.feed(stream[i : i + 1])
    assert [ln.text for ln in got] == ["f 0", "f 1", "sc", "u 0", "c 1 -0.5"]
    assert [ln.checksummed for ln in got] == [False] * 4 + [True]
    assert (r.lines_ok, r.malformed, r.pending) == (5, 0, 0)


def test_reader_partial_line_is_kept() -> None:
    r = a.LineReader()
    assert r.feed(b"c 0 0.") == []
    assert r.pending == 6
    assert [ln.text for ln in r.feed(b"25\n")] == ["c 0 0.25"]


def test_reader_comment_and_whitespace() -> None:
    r = a.LineReader()
    body = b"  c 0 0.15 "
    line = body + b"*%d ; a comment\n" % _xor(body)
    out = r.feed(line + b"; only a comment\n   \n" + b"f 0 ; no checksum\n")
    assert [(ln.text, ln.checksummed) for ln in out] == [("c 0 0.15", True), ("f 0", False)]
    assert (r.lines_ok, r.malformed) == (2, 0)


@pytest.mark.parametrize(
    "line",
    [
        b"c 0 0.15*74\n",  # wrong checksum
        b"c 0 0.15*0\n",
        b"c 0 0.15*\n",  # empty checksum
        b"c 0 0.15*7x\n",
        b"c 0 0.15*-73\n",
        b"c 0 0.15*0073\n",  # too many digits
        b"c 0 0.15*73*73\n",
        b"c 0 0.1*73\n",  # truncated line, checksum of the whole
    ],
)
def test_reader_bad_checksum(line: bytes) -> None:
    r = a.LineReader()
    assert r.feed(line + b"f 0\n") == [a.Line("f 0", False)]
    assert (r.lines_ok, r.malformed, r.bad_checksum) == (1, 1, 1)


def test_reader_require_checksum() -> None:
    r = a.LineReader(require_checksum=True)
    out = r.feed(b"c 0 0.15\n" + a.frame_line("f 1") + b"; comment only\n")
    assert out == [a.Line("f 1", True)]
    assert (r.lines_ok, r.malformed, r.missing_checksum) == (1, 1, 1)


@pytest.mark.parametrize("length", [257, 300, 1000, 5000])
@pytest.mark.parametrize("chunk", [1, 7, 64, 10_000])
def test_reader_overlong_then_resync(length: int, chunk: int) -> None:
    r = a.LineReader()
    stream = b"x" * length + b"\n" + a.frame_line("c 0 0.15") + b"y" * length + b"!f 1\n"
    out: list[a.Line] = []
    for i in range(0, len(stream), chunk):
        out += r.feed(stream[i : i + chunk])
        assert r.pending <= a.MAX_LINE + chunk  # the buffer stays bounded
    assert [ln.text for ln in out] == ["c 0 0.15", "f 1"]
    assert (r.lines_ok, r.malformed, r.overlong) == (2, 2, 2)


def test_reader_max_length_boundary() -> None:
    r = a.LineReader()
    ok = "w axis0.x " + "1" * (a.MAX_LINE - 10)
    assert len(ok) == a.MAX_LINE
    assert [ln.text for ln in r.feed(ok.encode() + b"\n")] == [ok]
    assert r.feed(ok.encode() + b"1\n") == []
    assert (r.lines_ok, r.overlong) == (1, 1)


@pytest.mark.parametrize(
    "garbage",
    [b"\xff\xfe\xfd", b"\x00\x01\x02", b"c 0 \x80.5", b"\x1b[2J", "c 0 1\u00e9".encode()],
)
def test_reader_garbage_bytes(garbage: bytes) -> None:
    r = a.LineReader()
    out = r.feed(garbage + b"\n" + a.frame_line("c 0 0.15"))
    assert out == [a.Line("c 0 0.15", True)]
    assert (r.lines_ok, r.malformed, r.garbage) == (1, 1, 1)


def test_reader_random_garbage_never_raises_and_resyncs() -> None:
    rng = random.Random(42)
    r = a.LineReader(parse=a.parse_command)
    for _ in range(200):
        r.feed(rng.randbytes(rng.randrange(0, 600)))
    r.feed(b"\n")  # end whatever line the garbage left open
    before = r.lines_ok
    out = r.feed(a.frame_line("c 1 2.5") + a.frame_line("y 7"))
    assert [ln.value for ln in out] == [a.TorqueCmd(1, 2.5), a.Sync(7)]
    assert r.lines_ok == before + 2
    assert r.malformed == (
        r.overlong + r.garbage + r.bad_checksum + r.missing_checksum + r.unparsable
    )
    assert r.malformed > 0


def test_reader_with_parser_counts_unparsable_and_yields_error() -> None:
    r = a.LineReader(parse=a.parse_command)
    out = r.feed(b"c 0 nan\nc 5 1.0\nx\n" + a.frame_line("v 0 1.5 0.25") + b"*0\n")
    assert [ln.error.reason if ln.error else None for ln in out] == [
        "non_finite",
        "axis",
        "unknown_command",
        None,
    ]
    assert out[3].value == a.VelCmd(0, 1.5, 0.25) and out[3].checksummed
    assert [a.error_reply(ln.error) for ln in out[:3] if ln.error] == [
        a.REPLY_INVALID_FORMAT,
        a.REPLY_INVALID_MOTOR,
        a.REPLY_UNKNOWN_COMMAND,
    ]
    assert (r.lines_ok, r.malformed, r.unparsable) == (1, 4, 4)  # "*0" = empty command


def test_reader_reset() -> None:
    r = a.LineReader()
    r.feed(b"c 0 garbage-in-progress")
    r.reset()
    assert r.pending == 0
    assert r.feed(b"f 0\n") == [a.Line("f 0", False)]


# --------------------------------------------------------------------------- commands

COMMANDS: list[a.Command] = [
    a.TorqueCmd(0, 0.15),
    a.TorqueCmd(1, -2.5),
    a.TorqueCmd(0, 0.0),
    a.TorqueCmd(1, 1e-7),
    a.TorqueCmd(0, -3.4e38),
    a.VelCmd(0, 10.0),
    a.VelCmd(1, -0.5, 0.125),
    a.FeedWatchdog(1),
    a.FeedbackRequest(0),
    a.ReadProperty("axis0.current_state"),
    a.ReadProperty("vbus_voltage"),
    a.WriteProperty("axis0.requested_state", "8"),
    a.WriteProperty("axis1.controller.config.vel_limit", "-2.5e3"),
    a.ClearErrors(),
    a.SaveConfig(),
    a.Reboot(),
    a.Sync(0),
    a.Sync(0xFFFF_FFFF),
]


@pytest.mark.parametrize("cmd", COMMANDS, ids=repr)
@pytest.mark.parametrize("with_checksum", [True, False])
def test_command_round_trip(cmd: a.Command, with_checksum: bool) -> None:
    raw = a.encode_command(cmd, with_checksum)
    assert raw.endswith(b"\n") and (b"*" in raw) == with_checksum
    r = a.LineReader(require_checksum=with_checksum, parse=a.parse_command)
    out = r.feed(raw)
    assert len(out) == 1 and out[0].error is None
    assert out[0].value == cmd  # the chosen values are exact at 6 significant digits
    assert out[0].checksummed == with_checksum


@pytest.mark.parametrize(
    ("line", "want"),
    [
        ("c 0 0.15", a.TorqueCmd(0, 0.15)),
        ("c 1 -1e-3", a.TorqueCmd(1, -0.001)),
        ("c  1\t+.5 ", a.TorqueCmd(1, 0.5)),
        ("v 1 2", a.VelCmd(1, 2.0, 0.0)),
        ("v 0 2 -0.5", a.VelCmd(0, 2.0, -0.5)),
        ("u 0", a.FeedWatchdog(0)),
        ("f 1", a.FeedbackRequest(1)),
        ("r axis0.current_state", a.ReadProperty("axis0.current_state")),
        (
            "w axis0.config.enable_watchdog true",
            a.WriteProperty("axis0.config.enable_watchdog", "true"),
        ),
        ("sc", a.ClearErrors()),
        ("ss", a.SaveConfig()),
        ("sr", a.Reboot()),
        ("y 42", a.Sync(42)),
    ],
)
def test_parse_command(line: str, want: a.Command) -> None:
    assert a.parse_command(line) == want


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("", "format"),
        ("x 0", "unknown_command"),
        ("C 0 1", "unknown_command"),
        ("c", "arg_count"),
        ("c 0", "arg_count"),
        ("c 0 1 2", "arg_count"),
        ("v 0", "arg_count"),
        ("v 0 1 2 3", "arg_count"),
        ("u", "arg_count"),
        ("f 0 1", "arg_count"),
        ("r", "arg_count"),
        ("w axis0.requested_state", "arg_count"),
        ("sc 0", "arg_count"),
        ("y", "arg_count"),
        ("c 2 1.0", "axis"),
        ("f 9", "axis"),
        ("u 100000000000", "axis"),
        ("c -1 1.0", "number"),
        ("c x 1.0", "number"),
        ("c 0 abc", "number"),
        ("c 0 1.0.0", "number"),
        ("c 0 0x10", "number"),
        ("c 0 1_000", "number"),
        ("c 0 nan", "non_finite"),
        ("c 0 -NaN", "non_finite"),
        ("c 0 inf", "non_finite"),
        ("v 0 1 -Infinity", "non_finite"),
        ("v 0 1e999", "non_finite"),
        ("w axis0.controller.input_torque nan", "non_finite"),
        ("w axis0.controller.input_torque 1e400", "non_finite"),
        ("w axis0.x a=b", "format"),
        ("r 0axis", "property"),
        ("r axis0..x", "property"),
        ("w axis0. 1", "property"),
        ("y -1", "number"),
        ("y 4294967296", "range"),
        ("c 0 1*73", "format"),
    ],
)
def test_parse_command_errors(line: str, reason: str) -> None:
    with pytest.raises(a.LineError) as ei:
        a.parse_command(line)
    assert ei.value.reason == reason
    assert isinstance(ei.value, ValueError)


def test_error_replies() -> None:
    assert a.error_reply(a.LineError("axis")) == "invalid motor"
    assert a.error_reply(a.LineError("property")) == "invalid property"
    for reason in ["arg_count", "number", "non_finite", "format"]:
        assert a.error_reply(a.LineError(reason)) == "invalid command format"
    assert a.error_reply(a.LineError("unknown_command")) == "unknown command"
    for text in ["invalid motor", "invalid property", "invalid command format",
                 "unknown command", "not implemented"]:
        assert a.is_error_reply(text)
    assert not a.is_error_reply("1.000000 2.000000")


# --------------------------------------------------------------------------- formatting


def test_host_formatting() -> None:
    assert a.format_torque(0, 0.15) == "c 0 0.15"
    assert a.format_torque(1, -1.23456789) == "c 1 -1.23457"  # 6 significant digits
    assert a.format_torque(0, 1.5e-7) == "c 0 1.5e-07"
    assert a.format_vel(1, 2.0) == "v 1 2"
    assert a.format_vel(1, 2.0, 0.0) == "v 1 2"
    assert a.format_vel(0, 2.0, -0.5) == "v 0 2 -0.5"
    assert a.format_feed_watchdog(1) == "u 1"
    assert a.format_feedback_request(0) == "f 0"
    assert a.format_read("axis0.current_state") == "r axis0.current_state"
    assert a.format_write("axis0.requested_state", 8) == "w axis0.requested_state 8"
    assert a.format_write("axis0.config.enable_watchdog", True) == (
        "w axis0.config.enable_watchdog 1"
    )
    assert a.format_write("axis0.config.watchdog_timeout", 0.1) == (
        "w axis0.config.watchdog_timeout 0.1"
    )
    assert (a.format_clear_errors(), a.format_save_config(), a.format_reboot()) == (
        "sc",
        "ss",
        "sr",
    )
    assert a.format_sync(12) == "y 12"


@pytest.mark.parametrize(
    "call",
    [
        lambda: a.format_torque(0, math.nan),
        lambda: a.format_torque(0, math.inf),
        lambda: a.format_vel(0, -math.inf),
        lambda: a.format_vel(0, 1.0, math.nan),
        lambda: a.format_torque(2, 1.0),
        lambda: a.format_feedback_request(-1),
        lambda: a.format_read("bad name"),
        lambda: a.format_write("axis0.x", "1;2"),
        lambda: a.format_write("axis0.x", math.nan),
        lambda: a.format_sync(-1),
        lambda: a.format_sync(1 << 32),
    ],
)
def test_host_formatting_rejects(call) -> None:
    with pytest.raises(a.LineError):
        call()


@pytest.mark.parametrize(
    ("pos", "vel"),
    [(0.0, 0.0), (1.5, -2.25), (-12345.678901, 0.000001), (1e9, -1e-9), (3.4e38, -3.4e38)],
)
@pytest.mark.parametrize("with_checksum", [True, False])
def test_feedback_reply_round_trip(pos: float, vel: float, with_checksum: bool) -> None:
    text = a.format_feedback_reply(pos, vel)
    raw = a.frame_reply(text, with_checksum)
    assert raw.endswith(b"\r\n")
    (line,) = a.LineReader(require_checksum=with_checksum).feed(raw)
    got_pos, got_vel = a.parse_feedback_reply(line.text)
    # 6 decimals: absolute resolution 1e-6 (plus double rounding of huge values)
    assert got_pos == pytest.approx(pos, abs=5e-7, rel=1e-15)
    assert got_vel == pytest.approx(vel, abs=5e-7, rel=1e-15)


def test_feedback_reply_format() -> None:
    assert a.format_feedback_reply(1.5, -0.25) == "1.500000 -0.250000"


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("1.0", "arg_count"),
        ("1.0 2.0 3.0", "arg_count"),
        ("", "arg_count"),
        ("nan 1.0", "non_finite"),
        ("1.0 -inf", "non_finite"),
        ("1.0 x", "number"),
        ("invalid motor", "error_reply"),
        ("invalid command format", "error_reply"),
    ],
)
def test_feedback_reply_errors(line: str, reason: str) -> None:
    with pytest.raises(a.LineError) as ei:
        a.parse_feedback_reply(line)
    assert ei.value.reason == reason


def test_property_replies() -> None:
    assert a.format_property_reply(8) == "8"
    assert a.format_property_reply(True) == "1"
    assert a.format_property_reply(24.5) == "24.500000"
    assert a.format_property_reply(math.inf) == "inf"
    assert a.parse_int_reply(a.format_property_reply(8)) == 8
    assert a.parse_int_reply("-3") == -3
    assert a.parse_float_reply(a.format_property_reply(24.5)) == 24.5
    assert a.parse_float_reply("inf", allow_non_finite=True) == math.inf
    for bad, fn in [("inf", a.parse_float_reply), ("1.5", a.parse_int_reply)]:
        with pytest.raises(a.LineError):
            fn(bad)
    for fn in (a.parse_float_reply, a.parse_int_reply):
        with pytest.raises(a.LineError) as ei:
            fn(a.REPLY_INVALID_PROPERTY)
        assert ei.value.reason == "error_reply"


# --------------------------------------------------------------------------- p q t es se i h


@pytest.mark.parametrize(("line", "cmd"), [
    ("p 0 1.5", a.PosCmd(0, 1.5, 0.0, 0.0)),
    ("p 1 -2 0.5", a.PosCmd(1, -2.0, 0.5, 0.0)),
    ("p 1 -2 0.5 0.25", a.PosCmd(1, -2.0, 0.5, 0.25)),
    ("q 0 3", a.PosLimCmd(0, 3.0, None, None)),
    ("q 0 3 1.5", a.PosLimCmd(0, 3.0, 1.5, None)),
    ("q 0 3 1.5 0.8", a.PosLimCmd(0, 3.0, 1.5, 0.8)),
    ("t 1 10", a.TrajCmd(1, 10.0)),
    ("es 0 12.5", a.EncoderSetAbs(0, 12.5)),
    ("se", a.EraseConfig()),
    ("i", a.Info()),
    ("h", a.Help()),
])
def test_firmware_commands_parse_and_format(line: str, cmd: a.Command) -> None:
    assert a.parse_command(line) == cmd
    assert a.parse_command(a.format_command(cmd)) == cmd


@pytest.mark.parametrize(("line", "reason"), [
    ("p 0", "arg_count"), ("p 0 1 2 3 4", "arg_count"), ("p 2 1", "axis"),
    ("q 0 nan", "non_finite"), ("t 0", "arg_count"), ("es 0 x", "number"),
    ("se 1", "arg_count"), ("i 0", "arg_count"), ("zz 1", "unknown_command"),
])
def test_firmware_commands_refused(line: str, reason: str) -> None:
    with pytest.raises(a.LineError) as ei:
        a.parse_command(line)
    assert ei.value.reason == reason


def test_pos_limits_formatting_needs_vel_before_torque() -> None:
    assert a.format_pos_limits(0, 1.0, 2.0, 0.5) == "q 0 1 2 0.5"
    with pytest.raises(a.LineError):
        a.format_pos_limits(0, 1.0, None, 0.5)
    assert a.format_pos(1, 1.0, None, 0.5) == "p 1 1 0 0.5"


# --------------------------------------------------------------------------- regressions
# Found by tests/unit/test_codec_properties.py.


@pytest.mark.parametrize("call", [
    lambda: a.parse_int_reply("9" * 5000),        # was ValueError (int() digit limit)
    lambda: a.parse_command("y " + "9" * 5000),    # the same through _parse_uint
])
def test_huge_integers_are_line_errors(call: object) -> None:
    with pytest.raises(a.LineError) as ei:
        call()  # type: ignore[operator]
    assert type(ei.value) is a.LineError and ei.value.reason == "range"


@pytest.mark.parametrize("text", ["c \uff11 0.5", "c 1 \u0661.5", "y \u0661\u0662",
                                  "v 0 \u0663"])
def test_digits_of_other_scripts_are_refused(text: str) -> None:
    # int() and float() take them; no drive sends them (was TorqueCmd(1, 0.5) ...).
    with pytest.raises(a.LineError) as ei:
        a.parse_command(text)
    assert ei.value.reason == "number"
    with pytest.raises(a.LineError):
        a.parse_int_reply("\uff11")


@pytest.mark.parametrize("value", ["1e999", "nan", "inf", "-Infinity", 10**400])
def test_format_write_refuses_what_the_parser_refuses(value: object) -> None:
    # was "w axis0.x 1e999", a line parse_command answers with non_finite
    with pytest.raises(a.LineError):
        a.format_write("axis0.x", value)  # type: ignore[arg-type]
