"""Property tests (hypothesis) of the ODrive codecs, CAN (both firmware lines) and ASCII.

Whatever arrives, decoding returns a valid typed message or raises the codec's one
documented error (:class:`~hal.odrive.can_codec.FrameError`,
:class:`~hal.odrive.ascii_codec.LineError`; both are ``ValueError`` subclasses, and a
bare ``ValueError`` or anything else escaping is a failure); encoding a valid message and
decoding it again gives it back; the SIL target's front-ends count and drop whatever they
cannot use and never raise.

Examples per property: ``RBFBOT_PROPERTY_EXAMPLES`` (default 200), or more when the active
hypothesis profile asks for more (``pytest --hypothesis-profile=NAME``). Deterministic
(derandomized, no example database), as tests/unit/test_properties.py.
"""

from __future__ import annotations

import math
import os
import re
import struct
import uuid
from collections.abc import Iterator
from dataclasses import fields
from typing import Any

import can
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from hal.odrive import ascii_codec as a
from hal.odrive import can_codec as c

pytestmark = pytest.mark.timeout(300)

EXAMPLES = max(int(os.environ.get("RBFBOT_PROPERTY_EXAMPLES", "200")),
               settings.default.max_examples)
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])

FWS = st.sampled_from(c.FW_LINES)

# --------------------------------------------------------------------------- CAN: strategies

_F32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
_INT_CODES = {"B": (0, 0xFF), "h": (-(1 << 15), (1 << 15) - 1), "I": (0, 0xFFFF_FFFF),
              "i": (-(1 << 31), (1 << 31) - 1), "Q": (0, (1 << 64) - 1)}


def _codes(fmt: str) -> list[str]:
    out: list[str] = []
    for count, code in re.findall(r"(\d*)([a-zA-Z])", fmt.lstrip("<")):
        out += [code] * (int(count) if count else 1)
    return out


def _field(code: str) -> st.SearchStrategy[Any]:
    if code == "f":
        return _F32
    lo, hi = _INT_CODES[code]
    return st.integers(lo, hi)


def _message(fw: str, cmd: int) -> st.SearchStrategy[Any]:
    """Valid instances of the message ``cmd`` of line ``fw``."""
    spec = c.TABLES[fw][cmd]
    cls = spec.cls
    if cls is c.Heartbeat:
        u32, u8 = st.integers(0, 0xFFFF_FFFF), st.integers(0, 0xFF)
        if fw == c.FW_06:
            return st.builds(c.Heartbeat, u32, u8, u8, st.booleans())
        return st.builds(c.Heartbeat, u32, u8, st.just(0), st.booleans(), st.booleans(),
                         st.booleans(), st.booleans())
    if cls is c.SetInputPos:
        milli = st.integers(-(1 << 15), (1 << 15) - 1).map(lambda i: i * 0.001)
        return st.builds(c.SetInputPos, _F32, milli, milli)
    if cls is c.Address:
        return st.builds(c.Address, st.integers(0, 0xFF), st.integers(0, (1 << 48) - 1))
    if cls is c.Opaque:
        return st.builds(c.Opaque, st.just(cmd), st.binary(max_size=8))
    if not spec.fmt:
        return st.just(cls())
    return st.tuples(*(_field(k) for k in _codes(spec.fmt))).map(lambda v: cls(*v))


_ALL = [(fw, cmd) for fw in c.FW_LINES for cmd in c.TABLES[fw]]
valid_messages = st.sampled_from(_ALL).flatmap(
    lambda fc: st.tuples(st.just(fc[0]), st.integers(0, c.MAX_NODE_ID), _message(*fc)))

arbitration_ids = (st.integers(0, 0x7FF) | st.just(c.SYNC_ID)
                   | st.integers(0x800, (1 << 29) - 1) | st.integers(-(1 << 40), 1 << 40))
payloads = (st.binary(max_size=8) | st.binary(min_size=9, max_size=64)
            | st.sampled_from([b"", b"\0" * 8, b"\xff" * 8, struct.pack("<ff", math.nan, 1.0),
                               struct.pack("<ff", math.inf, -math.inf),
                               struct.pack("<f", 3.4e38) * 2]))
buffers = payloads.flatmap(lambda b: st.sampled_from([b, bytearray(b), memoryview(b)]))
any_fw = FWS | st.text(max_size=4)


# --------------------------------------------------------------------------- CAN: checks

def _check_decoded(node: int, msg: Any, arb: int, fw: str) -> None:
    """``msg`` is a valid typed message of line ``fw`` for frame id ``arb``."""
    if isinstance(msg, c.Sync):
        assert arb == c.SYNC_ID and node == c.BROADCAST_NODE and 0 <= msg.seq <= 0xFFFF_FFFF
        return
    assert 0 <= node <= c.MAX_NODE_ID and node == arb >> 5
    cmd = arb & 0x1F
    spec = c.TABLES[fw][cmd]
    if isinstance(msg, c.Request):
        assert msg.node_id == node and msg.cmd == cmd and cmd in c.requestable(fw)
        return
    assert type(msg) is spec.cls
    for f in fields(msg):
        v = getattr(msg, f.name)
        if isinstance(v, float):
            assert math.isfinite(v), (msg, f.name)
    # Decoded messages encode again, to a frame that decodes to the same message.
    arb2, data2 = c.encode(node, msg, fw)
    assert arb2 == arb
    assert c.decode(arb2, data2, False, fw) == (node, msg)


@SETTINGS
@given(arbitration_ids, buffers, st.booleans(), any_fw)
def test_can_decode_gives_typed_messages_or_frame_errors(
        arb: int, data: bytes | bytearray | memoryview, rtr: bool, fw: str) -> None:
    try:
        node, msg = c.decode(arb, data, rtr, fw)
    except c.FrameError as exc:
        assert exc.reason in {"dlc", "unknown_id", "non_finite", "rtr"}
        return
    _check_decoded(node, msg, arb, fw)


@SETTINGS
@given(valid_messages)
def test_can_encode_decode_round_trip(case: tuple[str, int, Any]) -> None:
    fw, node, msg = case
    arb, data = c.encode(node, msg, fw)
    assume(arb != c.SYNC_ID)  # node 4 Get_Version shares our SYNC id (documented)
    assert len(data) <= 8
    if c.TABLES[fw][arb & 0x1F].requestable:
        assert data  # a reply never looks like a request
    assert c.decode(arb, data, False, fw) == (node, msg)
    # 0.5-era senders pad every frame to 8 bytes: accepted, padding ignored.
    if data and len(data) < 8 and type(msg) is not c.Opaque:
        assert c.decode(arb, data.ljust(8, b"\0"), False, fw) == (node, msg)


@SETTINGS
@given(FWS, st.integers(0, c.MAX_NODE_ID), st.integers(0, c.MAX_CMD_ID), st.booleans())
def test_can_requests_round_trip(fw: str, node: int, cmd: int, rtr: bool) -> None:
    try:
        arb, data = c.encode_request(node, cmd, fw)
    except c.FrameError as exc:
        assert exc.reason == "rtr" and cmd not in c.requestable(fw)
        return
    assume(arb != c.SYNC_ID)
    assert c.decode(arb, data, rtr, fw) == (node, c.Request(node, c.Cmd(cmd)))


@SETTINGS
@given(st.integers(-(1 << 40), 1 << 40))
def test_can_sync_round_trip(seq: int) -> None:
    try:
        arb, data = c.encode_sync(seq)
    except c.FrameError as exc:
        assert exc.reason == "range" and not 0 <= seq <= 0xFFFF_FFFF
        return
    assert c.decode(arb, data) == (c.BROADCAST_NODE, c.Sync(seq))


junk_values = (st.integers() | st.floats() | st.none() | st.text(max_size=3) | st.booleans()
               | st.binary(max_size=3) | st.integers(-(1 << 70), 1 << 70))


@SETTINGS
@given(st.sampled_from(_ALL), st.integers(-100, 100), st.data(), any_fw)
def test_can_encode_of_any_values_gives_frame_errors_only(
        fc: tuple[str, int], node: int, data: st.DataObject, fw: str) -> None:
    cls = c.TABLES[fc[0]][fc[1]].cls
    values = [data.draw(junk_values) for _ in fields(cls)]
    msg = cls(*values)
    try:
        arb, payload = c.encode(node, msg, fw)
    except c.FrameError as exc:
        assert exc.reason in {"node", "range", "non_finite", "type"}
        return
    assert 0 <= arb <= 0x7FF and len(payload) <= 8


@pytest.mark.parametrize("msg", [c.Opaque(None, b""), c.Opaque(c.Cmd.RX_SDO, 3.5)])  # type: ignore[arg-type]
def test_can_encode_opaque_regressions(msg: c.Opaque) -> None:
    # found by the property above: TypeError / ValueError escaped from encode
    with pytest.raises(c.FrameError):
        c.encode(0, msg, c.FW_06)


@pytest.fixture(scope="module")
def can_targets() -> Iterator[dict[str, Any]]:
    from sim_target.frontends.can_target import CanTarget
    from sim_target.odrive.target_spec import TargetSpec
    from sim_target.physics.spec import load_plant_scenario
    from sim_target.target_core import TargetCore

    scenario = load_plant_scenario("setpoint")
    made: dict[str, Any] = {}
    buses: list[can.BusABC] = []
    for fw in c.FW_LINES:
        channel = f"prop-{uuid.uuid4().hex}"
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        core = TargetCore(scenario, TargetSpec(), (0, 1), (1, -1), fw)
        made[fw] = CanTarget(core, bus, scenario.period_s, lockstep=True)
        buses.append(bus)
    yield made
    for t in made.values():
        t.close()


@SETTINGS
@given(st.lists(st.tuples(FWS, st.integers(0, 0x7FF) | st.integers(0x800, (1 << 29) - 1),
                          st.binary(max_size=8), st.booleans(), st.booleans(), st.booleans()),
                min_size=1, max_size=20))
def test_can_target_counts_any_frame_and_never_raises(
        can_targets: dict[str, Any], frames: list[tuple[str, int, bytes, bool, bool, bool]]
) -> None:
    for fw, arb, data, rtr, ext, err in frames:
        t = can_targets[fw]
        before = t.frames_rx
        if not ext:
            arb &= 0x7FF
        msg = can.Message(arbitration_id=arb, data=b"" if rtr else data, is_remote_frame=rtr,
                          dlc=len(data), is_extended_id=ext, is_error_frame=err)
        t.handle(msg)
        assert t.frames_rx == before + 1
    for t in can_targets.values():
        for ax in t.core.axes:
            assert math.isfinite(ax.torque_output_nm)


# --------------------------------------------------------------------------- ASCII: strategies

_NUMBERS = st.sampled_from(["0", "-0", "1e999", "-1e999", "1e-999", "nan", "NaN", "inf",
                            "-Infinity", "0x1F", "1_000", "9" * 300, "9" * 5000,
                            "1" + "0" * 400, ".", "-", "+.5", "1e", "\u0661\u0662",
                            "\uff11", "\u00b2", "4294967296", "4294967295", "18446744073709551616"])
_TOKENS = (_NUMBERS | st.from_regex(r"[+-]?\d{1,12}(\.\d{0,8})?([eE][+-]?\d{1,4})?",
                                    fullmatch=True)
           | st.sampled_from(["0", "1", "2", "axis0.error", "axis1.current_state",
                              "axis0.controller.input_torque", "vbus_voltage", "a..b", "*",
                              ";", "\x00", "\t"])
           | st.text(max_size=8))
_OPS = st.sampled_from(["c", "v", "p", "q", "t", "es", "u", "f", "r", "w", "sc", "ss", "sr",
                        "se", "i", "h", "y", "x", "", "C", "cc"])
command_texts = (st.tuples(_OPS, st.lists(_TOKENS, max_size=5)).map(
    lambda t: " ".join([t[0], *t[1]])) | st.text(max_size=300))


def _sig6(mantissa: int, exp: int) -> float:
    return float(f"{mantissa}e{exp}")


# floats that ".6g" writes exactly: the nearest double to a <= 6-digit decimal
floats6 = st.builds(_sig6, st.integers(-999_999, 999_999), st.integers(-30, 30))
axes = st.integers(0, 1)
properties = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,8}(\.[A-Za-z_][A-Za-z0-9_]{0,8}){0,3}",
                           fullmatch=True)
write_values = (st.from_regex(r"[A-Za-z0-9_.+\-]{1,12}", fullmatch=True) | floats6
                | st.integers(-(1 << 40), 1 << 40) | st.booleans())
commands = st.one_of(
    st.builds(a.TorqueCmd, axes, floats6),
    st.builds(a.VelCmd, axes, floats6, floats6),
    st.builds(a.PosCmd, axes, floats6, floats6, floats6),
    st.builds(a.PosLimCmd, axes, floats6, st.none() | floats6, st.none()),
    st.builds(a.PosLimCmd, axes, floats6, floats6, floats6),
    st.builds(a.TrajCmd, axes, floats6), st.builds(a.EncoderSetAbs, axes, floats6),
    st.builds(a.FeedWatchdog, axes), st.builds(a.FeedbackRequest, axes),
    st.builds(a.ReadProperty, properties),
    st.builds(a.WriteProperty, properties, write_values.map(
        lambda v: v if isinstance(v, str) else a.format_write("x", v).split()[-1])),
    st.sampled_from([a.ClearErrors(), a.SaveConfig(), a.Reboot(), a.EraseConfig(), a.Info(),
                     a.Help()]),
    st.builds(a.Sync, st.integers(0, 0xFFFF_FFFF)),
)
terminators = st.sampled_from([b"\n", b"\r", b"\r\n", b"!", b"\n\r"])

_COMMAND_TYPES = (a.TorqueCmd, a.VelCmd, a.PosCmd, a.PosLimCmd, a.TrajCmd, a.EncoderSetAbs,
                  a.FeedWatchdog, a.FeedbackRequest, a.ReadProperty, a.WriteProperty,
                  a.ClearErrors, a.SaveConfig, a.Reboot, a.EraseConfig, a.Info, a.Help,
                  a.Sync)


def _check_command(cmd: object) -> None:
    assert isinstance(cmd, _COMMAND_TYPES)
    for f in fields(cmd):  # type: ignore[arg-type]
        v = getattr(cmd, f.name)
        if f.name == "axis":
            assert v in (0, 1)
        elif isinstance(v, float):
            assert math.isfinite(v)
    # An accepted command formats to a line that parses to the same command (within
    # ".6g" for floats): the canonical form is a fixed point.
    text = a.format_command(cmd)  # type: ignore[arg-type]
    again = a.parse_command(text)
    assert a.format_command(again) == text


# --------------------------------------------------------------------------- ASCII: properties


@SETTINGS
@given(command_texts)
@example("y " + "9" * 5000)   # regression: ValueError from int()'s digit limit
@example("c \uff11 0.5")      # regression: another script's digit taken as axis 1
def test_ascii_parse_command_gives_commands_or_line_errors(text: str) -> None:
    try:
        cmd = a.parse_command(text)
    except a.LineError as exc:
        assert type(exc) is a.LineError and exc.reason
        return
    _check_command(cmd)


@SETTINGS
@given(commands, st.booleans(), terminators)
def test_ascii_command_round_trip(cmd: Any, cs: bool, end: bytes) -> None:
    try:
        raw = a.encode_command(cmd, cs)
    except a.LineError as exc:
        # only a line longer than the protocol allows may be refused
        assert exc.reason == "format" and "exceeds" in exc.detail
        return
    r = a.LineReader(require_checksum=cs, parse=a.parse_command)
    lines = r.feed(raw[:-1] + end)
    assert [(ln.value, ln.checksummed, ln.error) for ln in lines] == [(cmd, cs, None)]
    assert r.malformed == 0


@SETTINGS
@example([b'"', b"!"], False, 1)  # an error line: compared by reason, not identity
@given(st.lists(st.binary(max_size=80) | commands.map(lambda m: a.encode_command(m))
                | st.sampled_from([b"\x00", b"\r\n", b"!", b"*", b";", b"*999\n", b"\xff",
                                   b"x" * 300, "\u00e9".encode()]), max_size=30),
       st.booleans(), st.integers(1, 40))
def test_ascii_reader_never_raises_and_chunking_does_not_matter(
        parts: list[bytes], cs: bool, chunk: int) -> None:
    stream = b"".join(parts)
    whole = a.LineReader(require_checksum=cs, parse=a.parse_command)
    pieces = a.LineReader(require_checksum=cs, parse=a.parse_command)
    got_whole = whole.feed(stream)
    got_pieces = [ln for i in range(0, len(stream), chunk)
                  for ln in pieces.feed(stream[i:i + chunk])]
    def key(ln: a.Line) -> tuple[object, ...]:  # exceptions compare by identity
        err = None if ln.error is None else (ln.error.reason, ln.error.detail)
        return ln.text, ln.checksummed, ln.value, err

    assert [key(ln) for ln in got_whole] == [key(ln) for ln in got_pieces]
    assert (whole.malformed, whole.lines_ok) == (pieces.malformed, pieces.lines_ok)
    assert whole.malformed == (whole.overlong + whole.garbage + whole.bad_checksum
                               + whole.missing_checksum + whole.unparsable)
    assert whole.pending <= a.MAX_LINE
    for ln in got_whole:
        assert 0 < len(ln.text) <= a.MAX_LINE and ln.text == ln.text.strip()
        assert not set(ln.text) & set("\r\n!*;") and ln.text.isascii()
        if ln.error is None:
            _check_command(ln.value)
        else:
            assert ln.value is None and type(ln.error) is a.LineError
            assert a.error_reply(ln.error) in (a.REPLY_INVALID_FORMAT, a.REPLY_INVALID_MOTOR,
                                               a.REPLY_INVALID_PROPERTY,
                                               a.REPLY_UNKNOWN_COMMAND)


@SETTINGS
@given(st.text(max_size=300) | _TOKENS | st.tuples(_TOKENS, _TOKENS).map(" ".join))
@example("9" * 5000)  # regression: parse_int_reply raised ValueError
def test_ascii_reply_parsers_give_values_or_line_errors(text: str) -> None:
    for parse in (a.parse_feedback_reply, a.parse_float_reply, a.parse_int_reply,
                  lambda s: a.parse_float_reply(s, allow_non_finite=True)):
        try:
            value = parse(text)
        except a.LineError as exc:
            assert type(exc) is a.LineError
            continue
        if isinstance(value, tuple):
            assert all(math.isfinite(v) for v in value)
        elif isinstance(value, float) and parse is not a.parse_float_reply:
            pass  # allow_non_finite admits nan/inf
        elif isinstance(value, float):
            assert math.isfinite(value)


@SETTINGS
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e12, 1e12), st.booleans())
def test_ascii_feedback_reply_round_trip(pos: float, vel: float, cs: bool) -> None:
    try:
        raw = a.frame_reply(a.format_feedback_reply(pos, vel), cs)
    except a.LineError:
        assert not math.isfinite(pos) or abs(pos) > 1e200  # only unframeable (huge) text
        return
    (line,) = a.LineReader().feed(raw)
    try:
        p, v = a.parse_feedback_reply(line.text)
    except a.LineError as exc:
        assert exc.reason == "non_finite" and not math.isfinite(pos)
        return
    assert line.checksummed == cs
    assert p == pytest.approx(pos, abs=5.1e-7, rel=1e-15)
    assert v == pytest.approx(vel, abs=5.1e-7, rel=1e-15)


@SETTINGS
@given(st.text(alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=300),
       st.booleans(), terminators)
def test_ascii_framing_round_trip(text: str, cs: bool, end: bytes) -> None:
    try:
        raw = a.frame_line(text, cs)
    except a.LineError as exc:
        assert exc.reason == "format"
        assert set(text) & set("*;!") or len(text) + (4 if cs else 0) > a.MAX_LINE - 0
        return
    got = a.LineReader().feed(raw[:-1] + end)
    if text.strip():
        assert [(ln.text, ln.checksummed) for ln in got] == [(text.strip(), cs)]
    else:
        assert got == []


@SETTINGS
@given(st.text(max_size=20), write_values | st.sampled_from(["nan", "1e999", "-inf"])
       | st.integers(1 << 60, 1 << 70))
@example("axis0.x", "1e999")  # regression: a line the parser refuses (non_finite)
@example("axis0.x", 10**400)
def test_ascii_format_write_gives_parsable_lines_or_line_errors(name: str, value: Any) -> None:
    try:
        text = a.format_write(name, value)
    except a.LineError:
        return
    cmd = a.parse_command(text)  # whatever the formatter writes, the parser takes
    assert isinstance(cmd, a.WriteProperty) and cmd.name == name


@SETTINGS
@given(st.lists(st.binary(max_size=60) | commands.map(a.encode_command), max_size=20))
def test_serial_target_never_raises(parts: list[bytes]) -> None:
    from sim_target.frontends.serial_target import SerialTarget
    from sim_target.odrive.target_spec import TargetSpec
    from sim_target.target_core import TargetCore

    scenario = _scenario()
    core = TargetCore(scenario, TargetSpec(), (0, 1), (1, -1), "0.6")
    target = SerialTarget(core, None, scenario.period_s, lockstep=True)
    try:
        for p in parts:
            target.feed(p)
        for ax in core.axes:
            assert math.isfinite(ax.torque_output_nm)
    finally:
        target.close()


_SCENARIO: list[Any] = []


def _scenario() -> Any:
    from sim_target.physics.spec import load_plant_scenario
    if not _SCENARIO:
        _SCENARIO.append(load_plant_scenario("setpoint"))
    return _SCENARIO[0]
