"""Our CAN codec against our own DBC and against ODrive's DBC, decoded with cantools.

Every frame our codec encodes (for node 0, and for node 3 with the ID mapped back to node
0's, since both DBC files list node-0 IDs) is decoded by cantools and the signal values
must equal the codec's own values (floats after float32 rounding, compared exactly since
both sides unpack the same float32 bits).

ODrive's file (``/work/shared/odrive/odrive-cansimple.dbc``, an early 0.5 layout) is only
compared where it has the message with the same meaning:

* Heartbeat: ODrive's file declares Axis_State as a 32-bit signal at bit 32, covering our
  u8 axis_state @4, u8 procedure_result @5 and u8 flags @6. So the plain comparison of
  axis_state is made only for heartbeats with procedure_result=0 and flags=0; for the
  others we assert the 32-bit value is exactly state | result << 8 | flags << 16.
* Get_Bus_Voltage_Current: the 0.5 file's ID 23 (Get_Vbus_Voltage) has only the voltage.
* Not compared: Estop, Clear_Errors, Get_Torques and SYNC (absent from the file), Get_Error
  (ID 3 is 0.5's Get_Motor_Error there, a different meaning).
* ODrive's file pads Set_Axis_State / Set_Input_Torque to DLC 8 while we send 4 bytes, so
  those are decoded with ``allow_truncated`` (and also padded to 8, as a 0.5 sender does).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cantools
import pytest

from hal.odrive import can_codec as c

OUR_DBC = Path(__file__).resolve().parents[2] / "hal" / "odrive" / "dbc" / "rbfbot_odrive.dbc"
ODRIVE_DBC = Path(__file__).resolve().parents[3] / "shared" / "odrive" / "odrive-cansimple.dbc"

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


FLOAT_PAIRS = [(0.0, -0.0), (1.5, -2.25), (0.1, -123.456789), (F32_MAX, -F32_MAX), (-1e-30, 3e38)]
U32S = [0, 1, 8, 0x0100_0000, 0xFFFF_FFFF]


def _samples() -> list[c.CanMessage]:
    out: list[c.CanMessage] = [c.Estop(), c.ClearErrors(0), c.ClearErrors(1), c.ClearErrors(255)]
    for x, y in FLOAT_PAIRS:
        out += [
            c.EncoderEstimates(x, y),
            c.SetInputVel(x, y),
            c.SetInputTorque(x),
            c.SetInputTorque(y),
            c.Iq(x, y),
            c.BusVoltageCurrent(x, y),
            c.Torques(x, y),
        ]
    for u in U32S:
        out += [
            c.GetError(u, 0xFFFF_FFFF - u),
            c.SetAxisState(u),
            c.SetControllerMode(u, 0xFFFF_FFFF - u),
            c.Sync(u),
        ]
    out += [c.SetControllerMode(c.ControlMode.TORQUE, c.InputMode.PASSTHROUGH)]
    for state in c.AxisState:
        out.append(c.Heartbeat(0, state, 0, False))
    out += [
        c.Heartbeat(0xFFFF_FFFF, 255, 0, False),
        c.Heartbeat(c.WATCHDOG_TIMER_EXPIRED, c.AxisState.IDLE, 0, False),
        c.Heartbeat(0, c.AxisState.CLOSED_LOOP_CONTROL, 7, False),
        c.Heartbeat(0, c.AxisState.CLOSED_LOOP_CONTROL, 0, True),
        c.Heartbeat(0x1234_5678, 255, 255, True),
    ]
    return out


SAMPLES = _samples()

# our DBC: message name and the signal values each message must decode to
OURS: dict[type, tuple[str, Callable[[Any], dict[str, int | float]]]] = {
    c.Heartbeat: (
        "Heartbeat",
        lambda m: {
            "Axis_Error": m.axis_error,
            "Axis_State": m.axis_state,
            "Procedure_Result": m.procedure_result,
            "Trajectory_Done_Flag": int(m.trajectory_done),
            "Trajectory_Done_Flag_V05": 0,
        },
    ),
    c.Estop: ("Estop", lambda m: {}),
    c.GetError: (
        "Get_Error",
        lambda m: {"Active_Errors": m.active_errors, "Disarm_Reason": m.disarm_reason},
    ),
    c.SetAxisState: ("Set_Axis_State", lambda m: {"Axis_Requested_State": m.requested_state}),
    c.EncoderEstimates: (
        "Get_Encoder_Estimates",
        lambda m: {"Pos_Estimate": f32(m.pos_turns), "Vel_Estimate": f32(m.vel_turns_s)},
    ),
    c.SetControllerMode: (
        "Set_Controller_Mode",
        lambda m: {"Control_Mode": m.control_mode, "Input_Mode": m.input_mode},
    ),
    c.SetInputVel: (
        "Set_Input_Vel",
        lambda m: {"Input_Vel": f32(m.vel_turns_s), "Input_Torque_FF": f32(m.torque_ff_nm)},
    ),
    c.SetInputTorque: ("Set_Input_Torque", lambda m: {"Input_Torque": f32(m.torque_nm)}),
    c.Iq: (
        "Get_Iq",
        lambda m: {"Iq_Setpoint": f32(m.setpoint_a), "Iq_Measured": f32(m.measured_a)},
    ),
    c.BusVoltageCurrent: (
        "Get_Bus_Voltage_Current",
        lambda m: {"Bus_Voltage": f32(m.voltage_v), "Bus_Current": f32(m.current_a)},
    ),
    c.ClearErrors: ("Clear_Errors", lambda m: {"Identify": m.identify}),
    c.Torques: (
        "Get_Torques",
        lambda m: {"Torque_Target": f32(m.target_nm), "Torque_Estimate": f32(m.estimate_nm)},
    ),
    c.Sync: ("Sync", lambda m: {"Sync_Seq": m.seq}),
}


def _odrive_expect(m: c.CanMessage) -> tuple[str, dict[str, int | float]] | None:
    """ODrive-DBC message name and expected signals, or None where the file lacks it."""
    if isinstance(m, c.Heartbeat):
        flags = int(m.trajectory_done)
        return "Heartbeat", {
            "Axis_Error": m.axis_error,
            # 32-bit signal over bytes 4..7; equals axis_state iff result = flags = 0
            "Axis_State": m.axis_state | m.procedure_result << 8 | flags << 16,
        }
    if isinstance(m, c.SetAxisState):
        return "Set_Axis_State", {"Axis_Requested_State": m.requested_state}
    if isinstance(m, c.EncoderEstimates):
        return "Get_Encoder_Estimates", {
            "Pos_Estimate": f32(m.pos_turns),
            "Vel_Estimate": f32(m.vel_turns_s),
        }
    if isinstance(m, c.SetControllerMode):
        return "Set_Controller_Mode", {"Control_Mode": m.control_mode, "Input_Mode": m.input_mode}
    if isinstance(m, c.SetInputVel):
        return "Set_Input_Vel", {
            "Input_Vel": f32(m.vel_turns_s),
            "Input_Torque_FF": f32(m.torque_ff_nm),
        }
    if isinstance(m, c.SetInputTorque):
        return "Set_Input_Torque", {"Input_Torque": f32(m.torque_nm)}
    if isinstance(m, c.Iq):
        return "Get_Iq", {"Iq_Setpoint": f32(m.setpoint_a), "Iq_Measured": f32(m.measured_a)}
    if isinstance(m, c.BusVoltageCurrent):
        return "Get_Vbus_Voltage", {"Vbus_Voltage": f32(m.voltage_v)}
    return None


def _node0_id(arb: int) -> int:
    """Map a node-N arbitration ID to the node-0 ID the DBC files list (SYNC is bus-wide)."""
    return arb if arb == c.SYNC_ID else arb & 0x1F


def _assert_same(got: dict[str, Any], want: dict[str, int | float]) -> None:
    assert set(want) <= set(got), f"signals missing: {set(want) - set(got)}"
    for name, value in want.items():
        assert got[name] == value, f"{name}: dbc {got[name]!r} != codec {value!r}"
        assert isinstance(got[name], float) == isinstance(value, float), name


@pytest.mark.parametrize("node", [0, 3])
@pytest.mark.parametrize("msg", SAMPLES, ids=repr)
def test_our_dbc_decodes_codec_frames(our_db: Any, node: int, msg: c.CanMessage) -> None:
    name, expect = OURS[type(msg)]
    arb, data = c.encode(node, msg)
    dbm = our_db.get_message_by_frame_id(_node0_id(arb))
    assert dbm.name == name
    assert dbm.length == len(data)
    got = dbm.decode(data, decode_choices=False)
    want = expect(msg)
    assert set(got) == set(want)
    _assert_same(got, want)
    # and the other way: cantools-encoded bytes are exactly ours and decode with the codec
    assert dbm.encode(want) == data
    got_node, back = c.decode(arb, dbm.encode(want))
    assert back == c.decode(arb, data)[1]
    assert got_node == (c.BROADCAST_NODE if isinstance(msg, c.Sync) else node)


ODRIVE_SAMPLES = [m for m in SAMPLES if _odrive_expect(m) is not None]


def test_odrive_comparison_exclusions() -> None:
    excluded = {type(m) for m in SAMPLES} - {type(m) for m in ODRIVE_SAMPLES}
    assert excluded == {c.Estop, c.ClearErrors, c.Torques, c.Sync, c.GetError}


@pytest.mark.parametrize("node", [0, 3])
@pytest.mark.parametrize("msg", ODRIVE_SAMPLES, ids=repr)
def test_odrive_dbc_decodes_codec_frames(odrive_db: Any, node: int, msg: c.CanMessage) -> None:
    spec = _odrive_expect(msg)
    assert spec is not None
    name, want = spec
    arb, data = c.encode(node, msg)
    dbm = odrive_db.get_message_by_frame_id(_node0_id(arb))
    assert dbm.name == name
    _assert_same(dbm.decode(data, decode_choices=False, allow_truncated=True), want)
    padded = data + bytes(8 - len(data))  # how a 0.5-era sender frames it
    _assert_same(dbm.decode(padded, decode_choices=False), want)
    if isinstance(msg, c.Heartbeat) and msg.procedure_result == 0 and not msg.trajectory_done:
        assert dbm.decode(data, decode_choices=False)["Axis_State"] == msg.axis_state


def test_odrive_heartbeat_samples_cover_plain_states() -> None:
    plain = [
        m
        for m in SAMPLES
        if isinstance(m, c.Heartbeat) and m.procedure_result == 0 and not m.trajectory_done
    ]
    assert {m.axis_state for m in plain} >= set(c.AxisState)


def test_odrive_dbc_ids_match_our_cmds(odrive_db: Any) -> None:
    for name, cmd in [
        ("Heartbeat", c.Cmd.HEARTBEAT),
        ("Set_Axis_State", c.Cmd.SET_AXIS_STATE),
        ("Get_Encoder_Estimates", c.Cmd.GET_ENCODER_ESTIMATES),
        ("Set_Controller_Mode", c.Cmd.SET_CONTROLLER_MODE),
        ("Set_Input_Vel", c.Cmd.SET_INPUT_VEL),
        ("Set_Input_Torque", c.Cmd.SET_INPUT_TORQUE),
        ("Get_Iq", c.Cmd.GET_IQ),
        ("Get_Vbus_Voltage", c.Cmd.GET_BUS_VOLTAGE_CURRENT),
    ]:
        assert odrive_db.get_message_by_name(name).frame_id == cmd, name


def test_our_dbc_covers_every_message(our_db: Any) -> None:
    ids = {m.frame_id: m.name for m in our_db.messages}
    assert set(ids) == {int(cmd) for cmd in c.Cmd} | {c.SYNC_ID}
    assert {ids[_node0_id(c.encode(0, m)[0])] for m in SAMPLES} == set(ids.values())
    assert {name for name, _ in OURS.values()} == set(ids.values())
    for m in our_db.messages:
        assert not m.is_extended_frame
        for s in m.signals:
            assert s.byte_order == "little_endian", (m.name, s.name)
            assert s.is_float == (s.length == 32 and s.is_signed), (m.name, s.name)


@pytest.mark.parametrize(
    ("message", "signal", "enum"),
    [
        ("Heartbeat", "Axis_State", c.AxisState),
        ("Set_Axis_State", "Axis_Requested_State", c.AxisState),
        ("Set_Controller_Mode", "Control_Mode", c.ControlMode),
        ("Set_Controller_Mode", "Input_Mode", c.InputMode),
    ],
)
def test_value_tables_match_enums(our_db: Any, message: str, signal: str, enum: type) -> None:
    sig = our_db.get_message_by_name(message).get_signal_by_name(signal)
    assert {k: str(v) for k, v in sig.choices.items()} == {int(e): e.name for e in enum}


def test_our_dbc_documents_node_offset() -> None:
    text = OUR_DBC.read_text()
    assert "node 0" in text and "N << 5" in text


def test_heartbeat_05_flag_in_our_dbc(our_db: Any) -> None:
    data = struct.pack("<IBBBB", 0, 8, 0, 0, 0x80)
    got = our_db.get_message_by_name("Heartbeat").decode(data, decode_choices=False)
    assert got["Trajectory_Done_Flag_V05"] == 1 and got["Trajectory_Done_Flag"] == 0
    assert c.decode(c.Cmd.HEARTBEAT, data)[1].trajectory_done is True
