"""Tests of the ODrive CAN Simple codec: round trips, exact bytes, malformed frames."""

from __future__ import annotations

import dataclasses
import math
import random
import struct

import pytest

from hal.odrive import can_codec as c

F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
F32_MIN_SUB = struct.unpack("<f", b"\x01\x00\x00\x00")[0]


def f32(x: float) -> float:
    """The value ``x`` becomes after a trip through float32."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


FLOATS = [0.0, -0.0, 1.0, -1.0, 0.15, -123.456, 1e-30, -F32_MIN_SUB, F32_MAX, -F32_MAX, 3.0e38]
FLOAT_PAIRS = list(zip(FLOATS, reversed(FLOATS), strict=True))
U32S = [0, 1, 0x7FFF_FFFF, 0xFFFF_FFFF, c.WATCHDOG_TIMER_EXPIRED | c.ESTOP_REQUESTED]


def _f32_msgs() -> list[c.CanMessage]:
    out: list[c.CanMessage] = []
    for a, b in FLOAT_PAIRS:
        out += [
            c.EncoderEstimates(a, b),
            c.SetInputVel(a, b),
            c.Iq(a, b),
            c.BusVoltageCurrent(a, b),
            c.Torques(a, b),
            c.SetInputTorque(a),
        ]
    return out


def _int_msgs() -> list[c.CanMessage]:
    out: list[c.CanMessage] = [c.Estop(), c.ClearErrors(), c.ClearErrors(1), c.ClearErrors(255)]
    for u in U32S:
        out += [
            c.GetError(u, 0xFFFF_FFFF - u),
            c.SetAxisState(u),
            c.SetControllerMode(u, 0xFFFF_FFFF - u),
        ]
    for err, state, result, done in [
        (0, c.AxisState.IDLE, 0, False),
        (0xFFFF_FFFF, 255, 255, True),
        (c.WATCHDOG_TIMER_EXPIRED, c.AxisState.CLOSED_LOOP_CONTROL, 3, False),
        (1, 0, 0, True),
    ]:
        out.append(c.Heartbeat(err, state, result, done))
    return out


def _expected(msg: c.CanMessage) -> c.CanMessage:
    """``msg`` with every float field rounded to float32."""
    vals = [getattr(msg, f.name) for f in dataclasses.fields(msg)]
    return type(msg)(*[f32(v) if isinstance(v, float) else v for v in vals])


ALL_MSGS = _f32_msgs() + _int_msgs()


@pytest.mark.parametrize("msg", ALL_MSGS, ids=repr)
def test_round_trip(msg: c.CanMessage) -> None:
    want = _expected(msg)
    for node in (0, 1, 31, 63):
        arb, data = c.encode(node, msg)
        assert arb == node << 5 | msg.CMD
        assert c.split_id(arb) == (node, msg.CMD)
        assert isinstance(data, bytes)
        assert c.decode(arb, data) == (node, want)
        # a 0.5-style sender padding to 8 bytes decodes to the same message
        assert c.decode(arb, data + bytes(8 - len(data))) == (node, want)


@pytest.mark.parametrize("seq", [0, 1, 12345, 0xFFFF_FFFF])
def test_sync_round_trip(seq: int) -> None:
    arb, data = c.encode(17, c.Sync(seq))  # node id is irrelevant for the bus-wide SYNC
    assert arb == c.SYNC_ID == 0x080
    assert data == struct.pack("<I", seq) and len(data) == 4
    assert c.encode_sync(seq) == (arb, data)
    assert c.decode(arb, data) == (c.BROADCAST_NODE, c.Sync(seq))
    assert c.decode_sync(data) == c.Sync(seq)


@pytest.mark.parametrize(
    ("node", "msg", "arb", "data"),
    [
        (0, c.SetInputTorque(1.0), 0x00E, bytes.fromhex("0000803f")),
        (3, c.SetInputTorque(-2.0), 0x06E, bytes.fromhex("000000c0")),
        (63, c.SetAxisState(c.AxisState.CLOSED_LOOP_CONTROL), 0x7E7, bytes.fromhex("08000000")),
        (
            1,
            c.SetControllerMode(c.ControlMode.TORQUE, c.InputMode.PASSTHROUGH),
            0x02B,
            bytes.fromhex("0100000001000000"),
        ),
        (2, c.EncoderEstimates(0.5, -4.0), 0x049, bytes.fromhex("0000003f000080c0")),
        (0, c.Heartbeat(0x01020304, 8, 5, True), 0x001, bytes.fromhex("0403020108050100")),
        (0, c.Estop(), 0x002, b""),
        (5, c.ClearErrors(1), 0x0B8, b"\x01"),
        (
            0,
            c.GetError(c.WATCHDOG_TIMER_EXPIRED, c.ESTOP_REQUESTED),
            0x003,
            bytes.fromhex("0000000100000002"),
        ),
    ],
)
def test_exact_bytes(node: int, msg: c.CanMessage, arb: int, data: bytes) -> None:
    assert c.encode(node, msg) == (arb, data)


def test_enums_and_ids() -> None:
    assert c.arbitration_id(0, 0) == 0
    assert c.arbitration_id(63, 31) == 0x7FF
    assert c.arbitration_id(4, 0) == c.SYNC_ID
    assert c.AxisState.CLOSED_LOOP_CONTROL == 8 and c.AxisState.HOMING == 11
    assert c.ControlMode.TORQUE == 1 and c.InputMode.TORQUE_RAMP == 6
    assert c.Cmd.GET_TORQUES == 0x1C and c.Cmd.CLEAR_ERRORS == 0x18
    assert (c.WATCHDOG_TIMER_EXPIRED, c.ESTOP_REQUESTED) == (0x01000000, 0x02000000)


@pytest.mark.parametrize(("node", "cmd"), [(-1, 1), (64, 1), (0, 32), (0, -1)])
def test_arbitration_id_validates(node: int, cmd: int) -> None:
    with pytest.raises(c.FrameError) as ei:
        c.arbitration_id(node, cmd)
    assert ei.value.reason == "node"


@pytest.mark.parametrize("arb", [-1, 0x800, 0x1FFFFFFF])
def test_split_id_validates(arb: int) -> None:
    with pytest.raises(c.FrameError):
        c.split_id(arb)


def test_heartbeat_05_layout() -> None:
    # 0.5.x: trajectory done at byte 7 bit 7, byte 6 clear
    data = struct.pack("<IBBBB", 0, 8, 0, 0, 0x80)
    assert c.decode(0x021, data, fw="0.5") == (1, c.Heartbeat(0, 8, 0, True))
    # read as 0.6, byte 7 means nothing
    assert c.decode(0x021, data) == (1, c.Heartbeat(0, 8, 0, False))
    # other bits of byte 7: bit 0 is the controller error flag, the rest nothing
    data = struct.pack("<IBBBB", 0x800, 1, 0, 0, 0x7F)
    assert c.decode(0x021, data, fw="0.5") == (
        1, c.Heartbeat(0x800, 1, 0, False, controller_error_flag=True))
    # motor (byte 5) and encoder (byte 6) error flags; no procedure_result on 0.5
    data = struct.pack("<IBBBB", 0x40, 1, 1, 1, 0)
    assert c.decode(0x021, data, fw="0.5") == (
        1, c.Heartbeat(0x40, 1, 0, False, True, True, False))
    assert c.encode(1, c.Heartbeat(0x40, 1, 5, True, True, True, True), "0.5") == (
        0x021, struct.pack("<IBBBB", 0x40, 1, 1, 1, 0x81))
    # 0.6: bit 0 of byte 6; other flag bits ignored
    assert c.decode(0x001, struct.pack("<IBBBB", 0, 8, 0, 0xFE, 0))[1].trajectory_done is False
    assert c.decode(0x001, struct.pack("<IBBBB", 0, 8, 0, 0x01, 0))[1].trajectory_done is True


@pytest.mark.parametrize("cmd", sorted(c.REQUESTABLE))
@pytest.mark.parametrize("node", [0, 63])
def test_requests(cmd: c.Cmd, node: int) -> None:
    arb, data = c.encode_request(node, cmd)
    assert arb == node << 5 | cmd and data == b""
    want = (node, c.Request(node, cmd))
    assert c.decode(arb, b"", is_remote=True) == want
    assert c.decode(arb, bytes(8), is_remote=True) == want  # RTR: data is ignored
    assert c.decode(arb, b"") == want  # empty data frame, firmware >= 0.5.5
    assert type(c.decode(arb, b"", is_remote=True)[1].cmd) is c.Cmd


@pytest.mark.parametrize(
    "cmd", [c.Cmd.SET_INPUT_TORQUE, c.Cmd.SET_AXIS_STATE, c.Cmd.ESTOP]
)
def test_rtr_on_non_get_id(cmd: c.Cmd) -> None:
    with pytest.raises(c.FrameError) as ei:
        c.decode(c.arbitration_id(2, cmd), b"", is_remote=True)
    assert ei.value.reason == "rtr"
    with pytest.raises(c.FrameError):
        c.encode_request(2, cmd)
    with pytest.raises(c.FrameError):
        c.decode(c.SYNC_ID, b"", is_remote=True)


WRONG_DLC = [
    (c.Cmd.HEARTBEAT, [1, 4, 7]),  # 0 bytes = a request (the SIL lockstep bring-up)
    (c.Cmd.GET_ERROR, [1, 4, 7]),
    (c.Cmd.SET_AXIS_STATE, [0, 1, 3, 5, 7]),
    (c.Cmd.GET_ENCODER_ESTIMATES, [1, 4, 7]),
    (c.Cmd.SET_CONTROLLER_MODE, [0, 4, 7]),
    (c.Cmd.SET_INPUT_VEL, [0, 4, 7]),
    (c.Cmd.SET_INPUT_TORQUE, [0, 2, 3, 5, 7]),
    (c.Cmd.GET_IQ, [4, 7]),
    (c.Cmd.GET_BUS_VOLTAGE_CURRENT, [4, 7]),
    (c.Cmd.CLEAR_ERRORS, [2, 4, 7]),
    (c.Cmd.GET_TORQUES, [4, 7]),
]


@pytest.mark.parametrize(("cmd", "dlc"), [(cmd, n) for cmd, ns in WRONG_DLC for n in ns + [9, 64]])
def test_wrong_dlc(cmd: c.Cmd, dlc: int) -> None:
    with pytest.raises(c.FrameError) as ei:
        c.decode(c.arbitration_id(1, cmd), bytes(dlc))
    assert ei.value.reason == "dlc"
    assert isinstance(ei.value, ValueError)


@pytest.mark.parametrize("dlc", [0, 3, 5, 8])
def test_sync_wrong_dlc(dlc: int) -> None:
    with pytest.raises(c.FrameError) as ei:
        c.decode(c.SYNC_ID, bytes(dlc))
    assert ei.value.reason == "dlc"


UNKNOWN_CMDS = {"0.6": (0x08, 0x0A, 0x10, 0x1E), "0.5": (0x00, 0x1E, 0x1F)}


@pytest.mark.parametrize(
    ("fw", "arb"),
    [(fw, a) for fw in ("0.5", "0.6") for a in (0x800, -1, 0x1FFFFFFF)]
    + [(fw, c.arbitration_id(n, k)) for fw, ks in UNKNOWN_CMDS.items() for n in (0, 9, 63)
       for k in ks],
)
def test_unknown_id(fw: str, arb: int) -> None:
    with pytest.raises(c.FrameError) as ei:
        c.decode(arb, bytes(8), fw=fw)
    assert ei.value.reason == "unknown_id"


@pytest.mark.parametrize("fw", ["0.5", "0.6"])
def test_payload_free_messages_accept_dlc_0_to_8(fw: str) -> None:
    for n in range(9):
        assert c.decode(c.arbitration_id(1, c.Cmd.ESTOP), bytes(n), fw=fw) == (1, c.Estop())
    for n in (9, 64):
        with pytest.raises(c.FrameError) as ei:
            c.decode(c.arbitration_id(1, c.Cmd.ESTOP), bytes(n), fw=fw)
        assert ei.value.reason == "dlc"


BAD_FLOATS = [math.nan, -math.nan, math.inf, -math.inf]
FLOAT_CMDS = [
    c.Cmd.GET_ENCODER_ESTIMATES,
    c.Cmd.SET_INPUT_VEL,
    c.Cmd.GET_IQ,
    c.Cmd.GET_BUS_VOLTAGE_CURRENT,
    c.Cmd.GET_TORQUES,
]


@pytest.mark.parametrize("bad", BAD_FLOATS)
@pytest.mark.parametrize("cmd", FLOAT_CMDS)
@pytest.mark.parametrize("slot", [0, 1])
def test_decode_non_finite(bad: float, cmd: c.Cmd, slot: int) -> None:
    vals = [1.0, 2.0]
    vals[slot] = bad
    with pytest.raises(c.FrameError) as ei:
        c.decode(c.arbitration_id(0, cmd), struct.pack("<ff", *vals))
    assert ei.value.reason == "non_finite"


@pytest.mark.parametrize("payload", [b"\x00\x00\xc0\x7f", b"\x00\x00\x80\xff", b"\x01\x00\x80\x7f"])
def test_decode_non_finite_torque(payload: bytes) -> None:
    with pytest.raises(c.FrameError) as ei:
        c.decode(c.arbitration_id(0, c.Cmd.SET_INPUT_TORQUE), payload)
    assert ei.value.reason == "non_finite"


@pytest.mark.parametrize("bad", BAD_FLOATS)
@pytest.mark.parametrize(
    "make",
    [
        lambda x: c.SetInputTorque(x),
        lambda x: c.SetInputVel(0.0, x),
        lambda x: c.EncoderEstimates(x, 0.0),
        lambda x: c.Torques(1.0, x),
        lambda x: c.Iq(x, 1.0),
        lambda x: c.BusVoltageCurrent(24.0, x),
    ],
)
def test_encode_non_finite(bad: float, make) -> None:
    with pytest.raises(c.FrameError) as ei:
        c.encode(0, make(bad))
    assert ei.value.reason == "non_finite"


@pytest.mark.parametrize(
    "msg",
    [
        c.SetInputTorque(1e39),
        c.SetInputVel(-3.5e38, 0.0),
        c.SetAxisState(-1),
        c.SetAxisState(1 << 32),
        c.Heartbeat(0, 256, 0, False),
        c.Heartbeat(-1, 1, 0, False),
        c.Heartbeat(0, 1, 300, False),
        c.ClearErrors(256),
        c.GetError(0, 1 << 32),
        c.SetControllerMode(-1, 0),
        c.Sync(-1),
        c.Sync(1 << 32),
    ],
    ids=repr,
)
def test_encode_out_of_range(msg: c.CanMessage) -> None:
    with pytest.raises(c.FrameError) as ei:
        c.encode(0, msg)
    assert ei.value.reason == "range"


@pytest.mark.parametrize("node", [-1, 64, 1000])
def test_encode_bad_node(node: int) -> None:
    with pytest.raises(c.FrameError) as ei:
        c.encode(node, c.SetInputTorque(0.0))
    assert ei.value.reason == "node"


def test_encode_wrong_type() -> None:
    with pytest.raises(c.FrameError) as ei:
        c.encode(0, object())  # type: ignore[arg-type]
    assert ei.value.reason == "type"
    with pytest.raises(c.FrameError):
        c.encode(0, c.SetInputTorque("1.0"))  # type: ignore[arg-type]


def test_truncated_frames_of_every_message() -> None:
    for msg in ALL_MSGS:
        arb, data = c.encode(7, msg)
        for n in range(1, len(data)):
            with pytest.raises(c.FrameError) as ei:
                c.decode(arb, data[:n])
            assert ei.value.reason == "dlc", (msg, n)


def test_random_frames_only_raise_frame_error() -> None:
    rng = random.Random(1234)
    decoded = 0
    for _ in range(5000):
        arb = rng.randrange(0, 0x800)
        data = rng.randbytes(rng.choice([0, 1, 4, 8, rng.randrange(0, 9)]))
        try:
            node, msg = c.decode(arb, data, is_remote=rng.random() < 0.1)
        except c.FrameError as exc:
            assert exc.reason in {"dlc", "unknown_id", "non_finite", "rtr"}
            continue
        decoded += 1
        if not isinstance(msg, c.Request | c.Sync):
            # whatever decodes re-encodes to a frame that decodes to the same message
            arb2, data2 = c.encode(node, msg)
            assert arb2 == arb
            assert c.decode(arb2, data2) == (node, msg)
    assert decoded > 100


def test_decode_accepts_bytearray_and_memoryview() -> None:
    arb, data = c.encode(1, c.EncoderEstimates(1.5, -2.5))
    want = (1, c.EncoderEstimates(1.5, -2.5))
    assert c.decode(arb, bytearray(data)) == want
    assert c.decode(arb, memoryview(data)) == want


def test_messages_are_frozen() -> None:
    m = c.SetInputTorque(1.0)
    with pytest.raises(AttributeError):
        m.torque_nm = 2.0  # type: ignore[misc]
    assert not hasattr(m, "__dict__")


# --------------------------------------------------------------------------- per-line tables


def _one_of_each(fw: str) -> list[c.CanMessage]:
    out: list[c.CanMessage] = []
    for spec in c.TABLES[fw].values():
        cls = spec.cls
        if cls is c.Opaque:
            continue
        n = len(dataclasses.fields(cls))
        if cls is c.Heartbeat:
            out.append(c.Heartbeat(0x800, 8, 0 if fw == "0.5" else 3, True))
        elif cls is c.Address:
            out.append(c.Address(3, 0x1234_5678_9ABC))
        elif cls is c.SetInputPos:
            out.append(c.SetInputPos(1.5, 0.25, -0.5))
        elif cls in (c.Reboot, c.ClearErrors):
            out.append(cls(0 if fw == "0.5" else 1))
        else:
            kinds = spec.fmt.lstrip("<").replace("8B", "BBBBBBBB")
            out.append(cls(*(1.5 if k == "f" else 2 for k in kinds[:n])))
    return out


@pytest.mark.parametrize("fw", ["0.5", "0.6"])
def test_every_message_of_a_line_round_trips(fw: str) -> None:
    msgs = _one_of_each(fw)
    assert len(msgs) == sum(1 for s in c.TABLES[fw].values() if s.cls is not c.Opaque)
    for m in msgs:
        arb, data = c.encode(7, m, fw)
        assert c.decode(arb, data, False, fw) == (7, m)
        if fw == "0.5" and c.TABLES[fw][arb & 0x1F].requestable:
            assert len(data) == 8  # 0.5 replies are always DLC 8


def test_line_specific_messages_are_refused_on_the_other_line() -> None:
    for m in (c.GetVersion(), c.GetError(0, 0), c.Address(1, 2), c.Torques(0.0, 0.0),
              c.Temperature(1.0, 2.0), c.Powers(1.0, 2.0), c.SetAbsolutePosition(1.0),
              c.EnterDfu()):
        with pytest.raises(c.FrameError) as ei:
            c.encode(0, m, "0.5")
        assert ei.value.reason == "type"
    for m in (c.MotorError(0), c.EncoderError(0), c.SetAxisNodeId(1), c.EncoderCount(0, 0),
              c.SensorlessEstimates(0.0, 0.0), c.SetLinearCount(0), c.AdcVoltage(0.0),
              c.ControllerError(0), c.StartAnticogging()):
        with pytest.raises(c.FrameError):
            c.encode(0, m, "0.6")
    with pytest.raises(c.FrameError):
        c.encode(0, c.Reboot(1), "0.5")  # 0.5 has no action byte
    assert c.encode(0, c.Reboot(2), "0.6") == (0x016, b"\x02")
    assert c.encode(0, c.ClearErrors(0), "0.5") == (0x018, b"")


def test_same_id_different_meaning_per_line() -> None:
    data = struct.pack("<ff", 1.5, 2.5)
    assert c.decode(0x01C, data, fw="0.6")[1] == c.Torques(1.5, 2.5)
    assert c.decode(0x01C, data, fw="0.5")[1] == c.AdcVoltage(1.5)
    assert c.decode(0x003, struct.pack("<II", 5, 6), fw="0.6")[1] == c.GetError(5, 6)
    assert c.decode(0x003, struct.pack("<II", 5, 6), fw="0.5")[1] == c.MotorError(5 | 6 << 32)
    assert c.cmd_name(0x19, "0.5") == "Set_Linear_Count"
    assert c.cmd_name(0x19, "0.6") == "Set_Absolute_Position"
    assert c.describe_axis_error(0x4800, "0.5") == \
        "0x00004800 (WATCHDOG_TIMER_EXPIRED, ESTOP_REQUESTED)"
    assert c.describe_axis_error(0x0300_0000 | 0x8000_0000, "0.6") == (
        "0x83000000 (WATCHDOG_TIMER_EXPIRED, ESTOP_REQUESTED, other 0x80000000)")


# Found by tests/unit/test_codec_properties.py: Opaque with a non-int cmd or non-bytes
# data raised TypeError / ValueError (from the error message's format) instead of
# FrameError; an int as data gave that many zero bytes.
@pytest.mark.parametrize("msg", [
    c.Opaque(None, b""), c.Opaque(4.0, b""),  # type: ignore[arg-type]
    c.Opaque(c.Cmd.RX_SDO, None), c.Opaque(c.Cmd.RX_SDO, 5),  # type: ignore[arg-type]
    c.Opaque(c.Cmd.RX_SDO, "abc"), c.Opaque(c.Cmd.RX_SDO, b"\0" * 9),  # type: ignore[arg-type]
])
def test_encode_opaque_with_bad_fields_is_a_frame_error(msg: c.Opaque) -> None:
    with pytest.raises(c.FrameError) as ei:
        c.encode(0, msg, c.FW_06)
    assert ei.value.reason in {"type", "range"}
