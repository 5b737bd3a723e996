"""Our CAN codec against DBC files, decoded and encoded with cantools, per firmware line.

* 0.5 line: ODrive's own DBC from its firmware repository at fw-v0.5.6
  (``odrive-cansimple-0.5.6.dbc`` of the reference material beside the project, messages
  ``Axis0_*`` .. ``Axis7_*`` for nodes 0..7). Every message of ODrive's file is in our 0.5
  table with the same id and name, and every message both have is compared field by field.
* 0.6 line: our DBC (``hal/odrive/dbc/rbfbot_odrive.dbc``, node-0 IDs plus our SYNC), which
  follows the 0.6 layouts of ODrive's ``can_simple_messages.hpp``; every message of the 0.6
  table is in it.

For each message, frames our codec encodes are decoded by cantools and must give the
codec's own values (floats after float32 rounding, compared exactly since both sides unpack
the same float32 bits; the i16 feed-forwards of Set_Input_Pos in steps of 0.001), and frames
cantools encodes from those values (padded to the DBC's length) must decode with the codec
to the same message.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from pathlib import Path
from typing import Any

import cantools
import pytest

from hal.odrive import can_codec as c

OUR_DBC = Path(__file__).resolve().parents[2] / "hal" / "odrive" / "dbc" / "rbfbot_odrive.dbc"
ODRIVE_DBC = (Path(__file__).resolve().parents[3] / "shared" / "odrive"
              / "odrive-cansimple-0.5.6.dbc")

F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


@pytest.fixture(scope="module")
def our_db() -> Any:
    return cantools.database.load_file(OUR_DBC)


@pytest.fixture(scope="module")
def odrive_db() -> Any:
    if not ODRIVE_DBC.is_file():
        pytest.skip(f"ODrive's DBC not found at {ODRIVE_DBC}")
    return cantools.database.load_file(ODRIVE_DBC)


FLOATS = [0.0, -0.0, 1.5, -2.25, 0.1, -123.456789, F32_MAX, -F32_MAX, -1e-30, 3e38]
LIMITS = {"B": (0, 255), "I": (0, 0xFFFF_FFFF), "i": (-(1 << 31), (1 << 31) - 1),
          "Q": (0, 0xFFFF_FFFF)}  # ODrive's DBC declares the 0.5 motor error as 32 bits


def _ints(code: str) -> list[int]:
    lo, hi = LIMITS[code]
    return sorted({lo, hi, 0, 1, min(hi, 8), min(hi, 0x0100_0000), max(lo, -5)})


def _samples(fw: str) -> list[c.CanMessage]:
    """Instances of every message of line ``fw`` (boundary values of each field)."""
    out: list[c.CanMessage] = []
    for spec in c.TABLES[fw].values():
        cls = spec.cls
        if cls is c.Opaque:
            continue
        if cls is c.Heartbeat:
            for state in c.AxisState:
                out.append(c.Heartbeat(0, state))
            out += [c.Heartbeat(0xFFFF_FFFF, 255, 0 if fw == c.FW_05 else 255, True),
                    c.Heartbeat(c.WATCHDOG_TIMER_EXPIRED, 1, 0 if fw == c.FW_05 else 3)]
            if fw == c.FW_05:
                out += [c.Heartbeat(0x800, 8, 0, True, True, False, True),
                        c.Heartbeat(0x4000, 1, 0, False, False, True, False)]
            continue
        if cls is c.SetInputPos:
            out += [c.SetInputPos(x, v, t) for x, v, t in
                    ((0.0, 0.0, 0.0), (1.5, 0.25, -1.0), (-3e38, 32.767, -32.768),
                     (0.1, -0.001, 0.002))]
            continue
        if cls is c.Address:
            out += [c.Address(n, s) for n, s in ((0, 0), (63, (1 << 48) - 1), (5, 0x1234_5678))]
            continue
        if cls in (c.Reboot, c.ClearErrors):
            out += [cls(v) for v in ((0,) if not spec.fmt else (0, 1, 2, 255))]
            continue
        codes = spec.fmt.lstrip("<")
        if not codes:
            out.append(cls())
            continue
        if codes == "8B":
            codes = "B" * 8
        columns = [FLOATS if k == "f" else _ints(k) for k in codes]
        n = max(len(col) for col in columns)
        for j in range(n):
            out.append(cls(*(col[(j + k) % len(col)] for k, col in enumerate(columns))))
    return out


def _wire(fw: str, m: c.CanMessage) -> list[float | int]:
    """The codec message's values in the order of the DBC signals (by start bit)."""
    if isinstance(m, c.Heartbeat):
        if fw == c.FW_05:
            return [m.axis_error, m.axis_state, int(m.motor_error_flag),
                    int(m.encoder_error_flag), int(m.controller_error_flag),
                    int(m.trajectory_done)]
        return [m.axis_error, m.axis_state, m.procedure_result, int(m.trajectory_done)]
    if isinstance(m, c.SetInputPos):
        return [f32(m.pos_turns), round(m.vel_ff_turns_s * 1000) * 0.001,
                round(m.torque_ff_nm * 1000) * 0.001]
    if isinstance(m, c.Sync):
        return [m.seq]
    if fw == c.FW_05 and isinstance(m, c.Reboot | c.ClearErrors):
        return []
    values = [getattr(m, f.name) for f in dataclasses.fields(m)]
    return [f32(v) if isinstance(v, float) else int(v) for v in values]


def _signals(dbm: Any) -> list[str]:
    return [s.name for s in sorted(dbm.signals, key=lambda s: s.start)]


def _check(dbm: Any, fw: str, node: int, msg: c.CanMessage) -> None:
    arb, data = c.encode(node, msg, fw)
    want = dict(zip(_signals(dbm), _wire(fw, msg), strict=True))
    padded = bytes(data).ljust(dbm.length, b"\0")
    got = dbm.decode(padded, decode_choices=False)
    assert set(got) == set(want)
    for name, value in want.items():
        if isinstance(msg, c.SetInputPos) and name != "Input_Pos":
            assert got[name] == pytest.approx(value, abs=1e-9), name
        elif isinstance(msg, c.EncoderCount):
            # ODrive's 0.5.6 DBC declares the counts unsigned; the firmware sends int32
            assert got[name] == value & 0xFFFF_FFFF, name
            want[name] = got[name]
        else:
            assert got[name] == value, f"{name}: dbc {got[name]!r} != codec {value!r}"
    # the other way: the bytes cantools makes decode with the codec to the same message
    raw = dbm.encode(want, scaling=True, strict=False)
    assert raw[:len(data)] == data or isinstance(msg, c.SetInputPos)
    got_node, back = c.decode(arb, raw, False, fw)
    assert got_node == (node if arb != c.SYNC_ID else c.BROADCAST_NODE)
    if isinstance(msg, c.SetInputPos):
        assert isinstance(back, c.SetInputPos)
        assert back.pos_turns == f32(msg.pos_turns)
        assert back.vel_ff_turns_s == pytest.approx(msg.vel_ff_turns_s, abs=5e-4)
        assert back.torque_ff_nm == pytest.approx(msg.torque_ff_nm, abs=5e-4)
    elif fw == c.FW_05 and isinstance(msg, c.Heartbeat):
        assert back == c.Heartbeat(msg.axis_error, msg.axis_state, 0, msg.trajectory_done,
                                   msg.motor_error_flag, msg.encoder_error_flag,
                                   msg.controller_error_flag)
    else:
        assert c.encode(node, back, fw) == (arb, data)  # type: ignore[arg-type]


# ------------------------------------------------------------------ 0.5: ODrive's DBC


def test_odrive_dbc_messages_are_our_05_table(odrive_db: Any) -> None:
    axis0 = {m.frame_id: m.name.removeprefix("Axis0_")
             for m in odrive_db.messages if m.name.startswith("Axis0_")}
    assert axis0, "no Axis0_* messages in ODrive's DBC"
    for cmd, name in axis0.items():
        assert cmd in c.TABLES[c.FW_05], f"{name} (0x{cmd:02X}) missing from the 0.5 table"
        assert c.cmd_name(cmd, c.FW_05) == name
    # what we have beyond ODrive's file: Estop and the startup-config no-op, both handled
    # by can_simple.cpp at fw-v0.5.6 but absent from its DBC
    assert set(c.TABLES[c.FW_05]) - set(axis0) == {c.Cmd.ESTOP, c.Cmd.SET_AXIS_STARTUP_CONFIG}
    # node N's messages are node 0's + N << 5 (nodes 0..7 in the file)
    for n in range(8):
        for cmd, name in axis0.items():
            assert odrive_db.get_message_by_frame_id(n << 5 | cmd).name == f"Axis{n}_{name}"


@pytest.mark.parametrize("node", [0, 3, 7])
@pytest.mark.parametrize("msg", _samples(c.FW_05), ids=repr)
def test_odrive_05_dbc_agrees_with_codec(odrive_db: Any, node: int, msg: c.CanMessage) -> None:
    if isinstance(msg, c.SetAxisStartupConfig | c.Estop):
        pytest.skip("not in ODrive's DBC")
    arb, _ = c.encode(node, msg, c.FW_05)
    dbm = odrive_db.get_message_by_frame_id(arb)
    _check(dbm, c.FW_05, node, msg)


def test_odrive_05_value_tables(odrive_db: Any) -> None:
    hb = odrive_db.get_message_by_name("Axis0_Heartbeat")
    states = {int(k): str(v) for k, v in hb.get_signal_by_name("Axis_State").choices.items()}
    assert states == {s.value: s.name for s in c.AxisState}
    errors = {int(k): str(v) for k, v in hb.get_signal_by_name("Axis_Error").choices.items()}
    assert {k: v for k, v in errors.items() if k} == c.AXIS_ERROR_NAMES[c.FW_05]
    assert errors[c.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED_V05] == "WATCHDOG_TIMER_EXPIRED"
    assert errors[c.AXIS_ERROR_ESTOP_REQUESTED_V05] == "ESTOP_REQUESTED"
    mode = odrive_db.get_message_by_name("Axis0_Set_Controller_Mode")
    inputs = {int(k): str(v) for k, v in mode.get_signal_by_name("Input_Mode").choices.items()}
    assert inputs == {m.value: m.name for m in c.InputMode}
    controls = {int(k): str(v).removesuffix("_CONTROL")
                for k, v in mode.get_signal_by_name("Control_Mode").choices.items()}
    assert controls == {m.value: m.name for m in c.ControlMode}


def test_odrive_05_dbc_heartbeat_is_not_the_06_layout(odrive_db: Any) -> None:
    """The reason for a table per line: a 0.5 heartbeat with trajectory_done read as 0.6."""
    hb = odrive_db.get_message_by_name("Axis0_Heartbeat")
    raw = hb.encode({"Axis_Error": 0, "Axis_State": 1, "Motor_Error_Flag": 0,
                     "Encoder_Error_Flag": 1, "Controller_Error_Flag": 0,
                     "Trajectory_Done_Flag": 1})
    assert c.decode(0x001, raw, fw=c.FW_05)[1] == c.Heartbeat(0, 1, 0, True,
                                                               encoder_error_flag=True)
    as06 = c.decode(0x001, raw, fw=c.FW_06)[1]
    assert isinstance(as06, c.Heartbeat)
    assert as06.trajectory_done is True and as06.procedure_result == 0  # byte 6 bit 0
    raw = hb.encode({"Axis_Error": 0, "Axis_State": 1, "Motor_Error_Flag": 0,
                     "Encoder_Error_Flag": 0, "Controller_Error_Flag": 0,
                     "Trajectory_Done_Flag": 1})
    as06 = c.decode(0x001, raw, fw=c.FW_06)[1]
    assert isinstance(as06, c.Heartbeat) and as06.trajectory_done is False


# ------------------------------------------------------------------ 0.6: our DBC


def test_our_dbc_covers_the_06_table(our_db: Any) -> None:
    ids = {m.frame_id: m.name for m in our_db.messages}
    want = {cmd for cmd, s in c.TABLES[c.FW_06].items() if s.cls is not c.Opaque}
    assert set(ids) == want | {c.SYNC_ID}
    for cmd in want:
        assert ids[cmd] == c.cmd_name(cmd, c.FW_06)


@pytest.mark.parametrize("node", [0, 3, 63])
@pytest.mark.parametrize("msg", _samples(c.FW_06) + [c.Sync(0), c.Sync(0xFFFF_FFFF)],
                         ids=repr)
def test_our_06_dbc_agrees_with_codec(our_db: Any, node: int, msg: c.CanMessage) -> None:
    arb, data = c.encode(node, msg, c.FW_06)
    dbm = our_db.get_message_by_frame_id(arb if arb == c.SYNC_ID else arb & 0x1F)
    assert dbm.length == len(data)
    _check(dbm, c.FW_06, node, msg)


def test_our_dbc_value_tables(our_db: Any) -> None:
    hb = our_db.get_message_by_name("Heartbeat")
    states = {int(k): str(v) for k, v in hb.get_signal_by_name("Axis_State").choices.items()}
    assert states == {s.value: s.name for s in c.AxisState}
    mode = our_db.get_message_by_name("Set_Controller_Mode")
    for sig, enum in (("Input_Mode", c.InputMode), ("Control_Mode", c.ControlMode)):
        choices = {int(k): str(v) for k, v in mode.get_signal_by_name(sig).choices.items()}
        assert choices == {m.value: m.name for m in enum}


def test_non_finite_floats_never_reach_the_wire() -> None:
    for fw in c.FW_LINES:
        with pytest.raises(c.FrameError):
            c.encode(1, c.SetInputPos(math.nan), fw)
        with pytest.raises(c.FrameError):
            c.encode(1, c.SetLimits(1.0, math.inf), fw)
