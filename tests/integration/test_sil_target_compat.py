"""Compatibility suite: the SIL target against clients written from ODrive's documentation.

The clients here know nothing of our codec: they build frames with ``struct`` as ODrive's
CAN protocol page describes them (``node_id << 5 | cmd_id``, little-endian fields) and
decode what comes back with cantools, from ODrive's own DBC for the 0.5 line
(``odrive-cansimple-0.5.6.dbc``, fw-v0.5.6) and from our DBC for the 0.6 line (which
follows the 0.6 layouts of ODrive's ``can_simple_messages.hpp``; ``test_dbc_compat``
checks it against the codec). Each test runs on both firmware lines where the message
exists on both.

In-process and deterministic: one :class:`CanTarget` on a python-can ``virtual`` bus in
lockstep, with factory settings (:class:`TargetSpec` defaults) unless a test configures the
drive as a user would; time moves only on SYNC, one 1 ms period each. The ASCII client
talks to a :class:`SerialTarget` over a real pty the same way (time moves on ``y``).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import select
import struct
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from sim_target.frontends.can_dispatch import REBOOT_GAP_S
from sim_target.frontends.can_target import CanTarget
from sim_target.frontends.serial_target import SerialTarget
from sim_target.odrive.endpoints import main as endpoints_main
from sim_target.odrive.target_spec import TargetSpec
from sim_target.physics.spec import PlantScenario, load_plant_scenario
from sim_target.target_core import TargetCore

REPO = Path(__file__).resolve().parents[2]
DBC = {"0.5": REPO.parent / "shared" / "odrive" / "odrive-cansimple-0.5.6.dbc",
       "0.6": REPO / "hal" / "odrive" / "dbc" / "rbfbot_odrive.dbc"}
SYNC_ID = 0x080  # our lockstep extension
FW = ["0.5", "0.6"]
PERIOD_S = 0.001

# Command ids from ODrive's CAN protocol documentation.
GET_VERSION, HEARTBEAT, ESTOP, GET_ERROR = 0x00, 0x01, 0x02, 0x03
ADDRESS, SET_AXIS_STATE = 0x06, 0x07
GET_ENCODER_ESTIMATES, GET_ENCODER_COUNT, SET_CONTROLLER_MODE = 0x09, 0x0A, 0x0B
SET_INPUT_POS, SET_INPUT_VEL, SET_INPUT_TORQUE, SET_LIMITS = 0x0C, 0x0D, 0x0E, 0x0F
SET_TRAJ_VEL_LIMIT, SET_TRAJ_ACCEL_LIMITS, SET_TRAJ_INERTIA, GET_IQ = 0x11, 0x12, 0x13, 0x14
REBOOT, GET_BUS_VOLTAGE_CURRENT, CLEAR_ERRORS, SET_ABS_POS_OR_LINEAR_COUNT = 0x16, 0x17, 0x18, 0x19
SET_POS_GAIN, SET_VEL_GAINS, GET_TORQUES_OR_ADC = 0x1A, 0x1B, 0x1C
IDLE, CLOSED_LOOP, FULL_CALIBRATION = 1, 8, 3
TORQUE_CONTROL, VELOCITY_CONTROL, POSITION_CONTROL = 1, 2, 3
PASSTHROUGH, VEL_RAMP, POS_FILTER, TRAP_TRAJ = 1, 2, 3, 5
WATCHDOG_BIT = {"0.5": 0x800, "0.6": 0x0100_0000}
ESTOP_BIT = {"0.5": 0x4000, "0.6": 0x0200_0000}
BROADCAST = 0x3F


@pytest.fixture(scope="module")
def scenario() -> PlantScenario:
    return load_plant_scenario("setpoint")  # the robot at rest


@pytest.fixture(scope="module")
def dbcs() -> dict[str, Any]:
    for path in DBC.values():
        if not path.is_file():
            pytest.skip(f"DBC not found: {path}")
    return {fw: cantools.database.load_file(p) for fw, p in DBC.items()}


class DocClient:
    """A host written from ODrive's docs: raw frames out, cantools-decoded frames in."""

    def __init__(self, bus: can.BusABC, target: CanTarget, db: Any, fw: str) -> None:
        self.bus, self.target, self.db, self.fw = bus, target, db, fw
        self.seq = itertools.count()

    def _name(self, cmd: int) -> str:
        m = self.db.get_message_by_frame_id(cmd)
        return m.name.removeprefix("Axis0_")

    def send(self, node: int, cmd: int, data: bytes = b"", rtr: bool = False) -> None:
        self.bus.send(can.Message(arbitration_id=node << 5 | cmd, data=data,
                                  is_remote_frame=rtr, is_extended_id=False))
        while self.target.poll(0.0):
            pass

    def bus_frames(self) -> list[can.Message]:
        """Everything received, undecoded (for messages no DBC describes, such as TxSdo)."""
        out = []
        while (msg := self.bus.recv(0.0)) is not None:
            out.append(msg)
        return out

    def frames(self) -> list[tuple[int, str, dict[str, Any]]]:
        """Everything received: ``(node, message name, signals)``."""
        out = []
        while (msg := self.bus.recv(0.0)) is not None:
            node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 0x1F
            dbm = self.db.get_message_by_frame_id(cmd)
            data = bytes(msg.data).ljust(dbm.length, b"\0")
            out.append((node, dbm.name.removeprefix("Axis0_"),
                        dbm.decode(data, decode_choices=False)))
        return out

    def sync(self, n: int = 1) -> list[tuple[int, str, dict[str, Any]]]:
        out = []
        for _ in range(n):
            self.send(SYNC_ID >> 5, SYNC_ID & 0x1F, struct.pack("<I", next(self.seq)))
            out += self.frames()
        return out

    def ask(self, node: int, cmd: int) -> dict[str, Any] | None:
        self.send(node, cmd, rtr=True)
        got = [(n, name, sig) for n, name, sig in self.frames() if n == node]
        assert len(got) <= 1, got
        if not got:
            return None
        assert got[0][1] == self._name(cmd)
        return got[0][2]

    def heartbeat(self, node: int) -> dict[str, Any]:
        sig = self.ask(node, HEARTBEAT)
        assert sig is not None
        return sig

    def encoder(self, node: int) -> tuple[float, float]:
        sig = self.ask(node, GET_ENCODER_ESTIMATES)
        assert sig is not None
        return sig["Pos_Estimate"], sig["Vel_Estimate"]

    def arm(self, node: int, control_mode: int, input_mode: int = PASSTHROUGH) -> None:
        self.send(node, SET_CONTROLLER_MODE, struct.pack("<II", control_mode, input_mode))
        self.send(node, SET_AXIS_STATE, struct.pack("<I", CLOSED_LOOP))
        assert self.heartbeat(node)["Axis_State"] == CLOSED_LOOP


@pytest.fixture
def make(scenario: PlantScenario, dbcs: dict[str, Any]) -> Iterator[Any]:
    made: list[tuple[can.BusABC, CanTarget]] = []

    def build(fw: str, **spec: Any) -> DocClient:
        channel = f"compat-{uuid.uuid4().hex}"
        core = TargetCore(scenario, dataclasses.replace(TargetSpec(), **spec), (0, 1),
                          (1, -1), fw)
        target = CanTarget(core, can.Bus(interface="virtual", channel=channel), PERIOD_S,
                           lockstep=True)
        bus = can.Bus(interface="virtual", channel=channel)
        made.append((bus, target))
        return DocClient(bus, target, dbcs[fw], fw)

    yield build
    for bus, target in made:
        bus.shutdown()
        target.close()


# --------------------------------------------------------------------------- bring-up


@pytest.mark.parametrize("fw", FW)
def test_factory_drive_powers_up_idle_in_position_control(make: Any, fw: str) -> None:
    host = make(fw)
    frames = host.sync()
    names = sorted(name for _, name, _ in frames)
    # first SYNC: encoder estimates and heartbeats of both nodes
    assert names == ["Get_Encoder_Estimates"] * 2 + ["Heartbeat"] * 2
    hb = host.heartbeat(0)
    assert hb["Axis_State"] == IDLE and hb["Axis_Error"] == 0
    assert hb["Trajectory_Done_Flag"] == 1
    ax = host.target.core.axes[0]
    assert (int(ax.control_mode), int(ax.input_mode)) == (POSITION_CONTROL, PASSTHROUGH)
    assert not ax.config.watchdog_enabled


@pytest.mark.parametrize("fw", FW)
def test_position_cascade_reaches_the_setpoint_and_holds(make: Any, fw: str) -> None:
    host = make(fw)
    start = host.encoder(0)[0]
    host.arm(0, POSITION_CONTROL)
    host.send(0, SET_INPUT_POS, struct.pack("<fhh", start + 1.0, 0, 0))
    host.sync(6000)  # factory gains on a whole robot: settles in about 5 s
    pos, vel = host.encoder(0)
    assert pos == pytest.approx(start + 1.0, abs=0.01) and abs(vel) < 0.05
    assert host.heartbeat(0)["Axis_State"] == CLOSED_LOOP


@pytest.mark.parametrize("fw", FW)
def test_velocity_control_follows_and_set_limits_clamps(make: Any, fw: str) -> None:
    host = make(fw)
    host.arm(0, VELOCITY_CONTROL)
    host.send(0, SET_INPUT_VEL, struct.pack("<ff", 1.0, 0.0))
    host.sync(4000)
    assert host.encoder(0)[1] == pytest.approx(1.0, abs=0.02)
    host.send(0, SET_LIMITS, struct.pack("<ff", 0.5, 10.0))  # vel_limit 0.5 turns/s
    host.send(0, SET_INPUT_VEL, struct.pack("<ff", 1.5, 0.0))
    host.sync(4000)
    assert host.encoder(0)[1] == pytest.approx(0.5, abs=0.02)
    assert host.target.core.axes[0].config.current_limit_a == 10.0


@pytest.mark.parametrize("fw", FW)
def test_vel_ramp_slews_at_the_configured_rate(make: Any, fw: str) -> None:
    host = make(fw)
    host.arm(0, VELOCITY_CONTROL, VEL_RAMP)  # factory vel_ramp_rate: 1 turn/s^2
    host.send(0, SET_INPUT_VEL, struct.pack("<ff", 1.0, 0.0))
    host.sync(500)
    assert host.target.core.axes[0].vel_setpoint_turns_s == pytest.approx(0.5, abs=0.01)


@pytest.mark.parametrize("fw", FW)
def test_trap_traj_moves_and_reports_trajectory_done(make: Any, fw: str) -> None:
    host = make(fw)
    start = host.encoder(0)[0]
    host.send(0, SET_TRAJ_VEL_LIMIT, struct.pack("<f", 1.0).ljust(8, b"\0"))
    host.send(0, SET_TRAJ_ACCEL_LIMITS, struct.pack("<ff", 2.0, 2.0))
    host.send(0, SET_TRAJ_INERTIA, struct.pack("<f", 0.0).ljust(8, b"\0"))
    host.arm(0, POSITION_CONTROL, TRAP_TRAJ)
    host.send(0, SET_INPUT_POS, struct.pack("<fhh", start + 2.0, 0, 0))
    host.sync(200)
    assert host.heartbeat(0)["Trajectory_Done_Flag"] == 0  # under way
    assert host.encoder(0)[1] > 0.1
    host.sync(1300)  # 0.5 s up, 1.5 s cruise, 0.5 s down: 2.5 s in all
    assert host.heartbeat(0)["Trajectory_Done_Flag"] == 0
    host.sync(1500)
    assert host.heartbeat(0)["Trajectory_Done_Flag"] == 1
    assert host.target.core.axes[0].pos_setpoint_turns == pytest.approx(start + 2.0)
    host.sync(4000)  # the position loop catches up with the end of the move
    assert host.encoder(0)[0] == pytest.approx(start + 2.0, abs=0.02)


@pytest.mark.parametrize("fw", FW)
def test_pos_filter_settles(make: Any, fw: str) -> None:
    host = make(fw)
    start = host.encoder(0)[0]
    host.arm(0, POSITION_CONTROL, POS_FILTER)
    host.send(0, SET_INPUT_POS, struct.pack("<fhh", start + 0.5, 0, 0))
    host.sync(300)
    ax = host.target.core.axes[0]
    assert start < ax.pos_setpoint_turns < start + 0.45  # filtered, not a step
    host.sync(4000)
    assert host.encoder(0)[0] == pytest.approx(start + 0.5, abs=0.01)


@pytest.mark.parametrize("fw", FW)
def test_gains_messages_set_the_gains(make: Any, fw: str) -> None:
    host = make(fw)
    host.send(0, SET_POS_GAIN, struct.pack("<f", 12.5).ljust(8, b"\0"))
    host.send(0, SET_VEL_GAINS, struct.pack("<ff", 0.25, 0.75))
    cfg = host.target.core.axes[0].config
    assert (cfg.pos_gain, cfg.vel_gain_nm_per_turn_s, cfg.vel_integrator_gain_nm_per_turn) == (
        12.5, 0.25, 0.75)
    # a bad value changes nothing and is counted
    host.send(0, SET_POS_GAIN, struct.pack("<f", -1.0).ljust(8, b"\0"))
    assert host.target.core.axes[0].config.pos_gain == 12.5
    assert host.target.rejected_commands == 1


def test_set_absolute_position_06(make: Any) -> None:
    host = make("0.6")
    host.send(0, SET_ABS_POS_OR_LINEAR_COUNT, struct.pack("<f", 10.0))
    assert host.encoder(0)[0] == pytest.approx(10.0)
    host.sync(10)
    assert host.encoder(0)[0] == pytest.approx(10.0, abs=1e-3)


def test_set_linear_count_and_encoder_count_05(make: Any) -> None:
    host = make("0.5")
    host.send(0, SET_ABS_POS_OR_LINEAR_COUNT, struct.pack("<i", 8192 * 3).ljust(8, b"\0"))
    assert host.encoder(0)[0] == pytest.approx(3.0)
    sig = host.ask(0, GET_ENCODER_COUNT)
    assert sig is not None and sig["Shadow_Count"] == 8192 * 3 and sig["Count_in_CPR"] == 0


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize("fw", FW)
def test_estop_latches_until_clear_errors_then_rearm(make: Any, fw: str) -> None:
    host = make(fw)
    host.arm(0, VELOCITY_CONTROL)
    host.send(0, ESTOP)
    hb = host.heartbeat(0)
    assert hb["Axis_State"] == IDLE and hb["Axis_Error"] == ESTOP_BIT[fw]
    host.send(0, SET_AXIS_STATE, struct.pack("<I", CLOSED_LOOP))
    assert host.heartbeat(0)["Axis_State"] == IDLE  # refused while the error latches
    if fw == "0.6":
        err = host.ask(0, GET_ERROR)
        assert err == {"Active_Errors": ESTOP_BIT[fw], "Disarm_Reason": ESTOP_BIT[fw]}
        host.send(0, CLEAR_ERRORS, b"\x00")
    else:
        host.send(0, CLEAR_ERRORS)  # DLC 0 on 0.5
    assert host.heartbeat(0)["Axis_Error"] == 0
    host.arm(0, VELOCITY_CONTROL)


def test_05_clear_errors_clears_the_whole_board(make: Any) -> None:
    host = make("0.5")
    host.send(0, ESTOP)
    host.send(1, ESTOP)
    host.send(1, CLEAR_ERRORS)  # can_simple.cpp: odrv.clear_errors()
    assert host.heartbeat(0)["Axis_Error"] == 0 and host.heartbeat(1)["Axis_Error"] == 0


@pytest.mark.parametrize("fw", FW)
def test_calibration_goes_through_the_state(make: Any, fw: str) -> None:
    host = make(fw)
    host.send(0, SET_AXIS_STATE, struct.pack("<I", FULL_CALIBRATION))
    hb = host.heartbeat(0)
    assert hb["Axis_State"] == FULL_CALIBRATION
    if fw == "0.6":
        assert hb["Procedure_Result"] == 1  # BUSY
    host.sync(250)
    hb = host.heartbeat(0)
    assert hb["Axis_State"] == IDLE
    if fw == "0.6":
        assert hb["Procedure_Result"] == 0  # SUCCESS


# --------------------------------------------------------------------------- watchdog


@pytest.mark.parametrize("fw", FW)
def test_watchdog_feed_rule_per_line(make: Any, fw: str) -> None:
    host = make(fw, watchdog_enabled=True, watchdog_timeout_s=0.05)
    host.arm(0, VELOCITY_CONTROL)
    # Only requests for feedback, every 10 ms, for 0.2 s:
    for _ in range(20):
        host.sync(10)
        host.send(0, GET_ENCODER_ESTIMATES, rtr=True)
        host.frames()
    hb = host.heartbeat(0)
    if fw == "0.5":
        # fw-v0.5.6 feeds on every frame addressed to the axis, requests included
        assert hb["Axis_State"] == CLOSED_LOOP and hb["Axis_Error"] == 0
    else:
        assert hb["Axis_State"] == IDLE and hb["Axis_Error"] == WATCHDOG_BIT[fw]
    # Setpoints feed it on both lines.
    host2 = make(fw, watchdog_enabled=True, watchdog_timeout_s=0.05)
    host2.arm(0, VELOCITY_CONTROL)
    for _ in range(20):
        host2.sync(10)
        host2.send(0, SET_INPUT_VEL, struct.pack("<ff", 0.1, 0.0))
    assert host2.heartbeat(0)["Axis_State"] == CLOSED_LOOP
    host2.sync(60)
    hb = host2.heartbeat(0)
    assert hb["Axis_State"] == IDLE and hb["Axis_Error"] == WATCHDOG_BIT[fw]


# --------------------------------------------------------------------------- requests


@pytest.mark.parametrize("fw", FW)
def test_every_get_message_is_answered(make: Any, fw: str) -> None:
    host = make(fw)
    host.arm(0, TORQUE_CONTROL)
    host.send(0, SET_INPUT_TORQUE, struct.pack("<f", 0.5))
    host.sync(50)
    gets = [m.frame_id for m in host.db.messages
            if m.frame_id < 0x20 and m.senders and "ODrive" in m.senders[0]]
    assert gets
    for cmd in gets:
        assert host.ask(0, cmd) is not None, host._name(cmd)
    bus = host.ask(0, GET_BUS_VOLTAGE_CURRENT)
    assert bus is not None and bus["Bus_Voltage"] == 24.0 and bus["Bus_Current"] > 0.0
    iq = host.ask(0, GET_IQ)
    torque = host.target.core.axes[0].torque_output_nm  # 0.5 Nm, or less once the
    assert 0.0 < torque <= 0.5                             # torque-mode vel limit bites
    assert iq is not None and iq["Iq_Setpoint"] == pytest.approx(torque / (8.27 / 270.0),
                                                                  rel=1e-4)
    if fw == "0.6":
        tq = host.ask(0, GET_TORQUES_OR_ADC)
        assert tq == {"Torque_Target": pytest.approx(0.5),
                      "Torque_Estimate": pytest.approx(torque)}


def test_get_version_on_06_only(make: Any) -> None:
    host = make("0.6")
    ver = host.ask(1, GET_VERSION)
    assert ver is not None and (ver["Fw_Version_Major"], ver["Fw_Version_Minor"]) == (0, 6)
    host5 = make("0.5")
    host5.send(1, GET_VERSION, rtr=True)  # cmd 0 is CANopen NMT on 0.5: no answer
    assert host5.frames() == []
    assert host5.target.unknown == 1


@pytest.mark.parametrize("fw", FW)
def test_unknown_commands_get_no_answer(make: Any, fw: str) -> None:
    host = make(fw)
    host.send(0, 0x1E, rtr=True)
    host.send(0, 0x1E, bytes(8))
    assert host.frames() == [] and host.target.unknown == 2 and host.target.malformed == 0


# --------------------------------------------------------------------------- 0.6 discovery


def test_06_discovery_and_addressing(make: Any) -> None:
    host = make("0.6")
    host.send(BROADCAST, ADDRESS, rtr=True)  # as ODrive's enumeration example does
    found = {}
    for node, name, sig in host.frames():
        assert name == "Address" and node == sig["Node_ID"]
        found[sig["Serial_Number"]] = sig["Node_ID"]
    assert sorted(found.values()) == [0, 1] and len(found) == 2
    serial_left = next(s for s, n in found.items() if n == 1)
    # move the left drive to node 9, DLC 7 as the example sends it
    host.send(BROADCAST, ADDRESS, bytes([9]) + serial_left.to_bytes(6, "little"))
    assert host.target.node_ids == (0, 9)
    assert host.ask(9, HEARTBEAT) is not None and host.ask(1, HEARTBEAT) is None


# --------------------------------------------------------------------------- reboot


@pytest.mark.parametrize("fw", FW)
def test_reboot_is_a_heartbeat_gap_and_a_state_reset(make: Any, fw: str) -> None:
    host = make(fw)
    host.arm(0, VELOCITY_CONTROL)
    host.send(0, ESTOP)
    host.send(0, REBOOT, b"" if fw == "0.5" else b"\x00")
    gap_syncs = round(REBOOT_GAP_S / PERIOD_S)
    silent = host.sync(gap_syncs - 1)
    assert all(node != 0 for node, _, _ in silent)  # node 0 says nothing while rebooting
    if fw == "0.5":
        assert all(node != 1 for node, _, _ in silent)  # 0.5: the whole board reboots
    back = host.sync(2)
    assert any(node == 0 and name == "Heartbeat" for node, name, _ in back) or \
        host.heartbeat(0) is not None
    hb = host.heartbeat(0)
    assert hb["Axis_State"] == IDLE and hb["Axis_Error"] == 0
    ax = host.target.core.axes[0]
    assert int(ax.control_mode) == POSITION_CONTROL  # the saved (factory) mode again


def test_06_reboot_save_keeps_the_modes(make: Any) -> None:
    host = make("0.6")
    host.send(0, SET_CONTROLLER_MODE, struct.pack("<II", VELOCITY_CONTROL, VEL_RAMP))
    host.send(0, REBOOT, b"\x01")  # save configuration
    host.sync(round(REBOOT_GAP_S / PERIOD_S) + 1)
    ax = host.target.core.axes[0]
    assert (int(ax.control_mode), int(ax.input_mode)) == (VELOCITY_CONTROL, VEL_RAMP)
    host.send(0, REBOOT, b"\x02")  # erase configuration
    host.sync(round(REBOOT_GAP_S / PERIOD_S) + 1)
    assert (int(ax.control_mode), int(ax.input_mode)) == (POSITION_CONTROL, PASSTHROUGH)


def test_nan_setpoints_are_refused(make: Any) -> None:
    host = make("0.6")
    host.arm(0, VELOCITY_CONTROL)
    host.send(0, SET_INPUT_VEL, struct.pack("<ff", math.nan, 0.0))
    assert host.target.malformed == 1 and host.heartbeat(0)["Axis_State"] == CLOSED_LOOP


# --------------------------------------------------------------------------- ASCII


class AsciiClient:
    """A host written from ODrive's ASCII protocol page, on a real pty: lines out as a
    person or ODrive's Arduino library types them (no checksum unless asked), replies in."""

    def __init__(self, target: SerialTarget) -> None:
        assert target.slave_path is not None
        self.target = target
        self.fd = os.open(target.slave_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self.buf = b""

    def send(self, text: str, checksum: bool = False) -> None:
        line = text.encode()
        if checksum:
            cs = 0
            for b in line:
                cs ^= b
            line += b"*%d" % cs
        os.write(self.fd, line + b"\n")
        deadline = time.monotonic() + 5.0
        while self.target.reader.pending or not self._consumed():
            assert time.monotonic() < deadline, "target did not read the line"
            self.target._read()

    def _consumed(self) -> bool:
        r, _, _ = select.select([self.target.fd], [], [], 0.0)
        return not r

    def lines(self) -> list[str]:
        """Every complete reply line received so far (terminators stripped)."""
        self.target._flush()
        while True:
            try:
                chunk = os.read(self.fd, 4096)
            except BlockingIOError:
                break
            if not chunk:
                break
            self.buf += chunk
        *done, self.buf = self.buf.split(b"\r\n")
        return [d.decode() for d in done]

    def ask(self, text: str, checksum: bool = False) -> str:
        self.send(text, checksum)
        (reply,) = self.lines()
        return reply

    def step(self, n: int) -> None:
        for k in range(n):
            self.send(f"y {k}")

    def close(self) -> None:
        os.close(self.fd)


@pytest.fixture
def ascii_host(scenario: PlantScenario) -> Iterator[Any]:
    made: list[tuple[AsciiClient, SerialTarget]] = []

    def build(fw: str, **spec: Any) -> AsciiClient:
        core = TargetCore(scenario, dataclasses.replace(TargetSpec(), **spec), (0, 1),
                          (1, -1), fw)
        target = SerialTarget(core, None, PERIOD_S, lockstep=True,
                              checksums=core.spec.require_checksums)
        client = AsciiClient(target)
        made.append((client, target))
        return client

    yield build
    for client, target in made:
        client.close()
        target.close()


@pytest.mark.parametrize("fw", FW)
def test_ascii_checksums_are_optional_and_echoed(ascii_host: Any, fw: str) -> None:
    host = ascii_host(fw)
    assert host.ask("r axis0.current_state") == "1"
    reply = host.ask("r axis0.current_state", checksum=True)
    body, cs = reply.split("*")
    assert body == "1" and int(cs) == ord("1")
    host.send("r axis0.current_state*7")  # wrong checksum: dropped silently
    assert host.lines() == []
    assert host.ask("r vbus_voltage") == "24.000000"  # printf %f, as the firmware


@pytest.mark.parametrize("fw", FW)
def test_ascii_arduino_style_velocity_session(ascii_host: Any, fw: str) -> None:
    host = ascii_host(fw)
    host.send("w axis0.controller.config.control_mode 2")
    host.send("w axis0.requested_state 8")
    assert host.ask("r axis0.current_state") == "8"
    host.send("v 0 1.0 0.0")
    host.step(4000)
    vel = float(host.ask("r axis0.encoder.vel_estimate"))
    assert vel == pytest.approx(1.0, abs=0.02)
    pos, vel_f = (float(x) for x in host.ask("f 0").split())
    assert vel_f == pytest.approx(vel, abs=1e-6) and pos > 2.0
    errors = "axis0.error" if fw == "0.5" else "axis0.active_errors"
    assert host.ask(f"r {errors}") == "0"


@pytest.mark.parametrize("fw", FW)
def test_ascii_position_commands(ascii_host: Any, fw: str) -> None:
    host = ascii_host(fw)
    host.send("w axis0.requested_state 8")
    host.send("es 0 5.0")
    assert float(host.ask("r axis0.encoder.pos_estimate")) == pytest.approx(5.0, abs=1e-6)
    host.send("p 0 5.5")
    host.step(6000)
    assert float(host.ask("r axis0.encoder.pos_estimate")) == pytest.approx(5.5, abs=0.01)
    host.send("q 0 5.0 1.5 1.0")
    assert host.ask("r axis0.controller.config.vel_limit") == "1.500000"
    assert host.ask("r axis0.motor.config.torque_lim") == "1.000000"
    host.send("w axis0.trap_traj.config.accel_limit 2")
    host.send("w axis0.trap_traj.config.decel_limit 2")
    host.send("t 0 6.0")
    assert host.ask("r axis0.controller.config.input_mode") == "5"
    host.step(100)
    assert host.ask("r axis0.controller.trajectory_done") == "0"
    host.step(3000)
    assert host.ask("r axis0.controller.trajectory_done") == "1"
    host.step(4000)
    assert float(host.ask("r axis0.encoder.pos_estimate")) == pytest.approx(6.0, abs=0.02)


@pytest.mark.parametrize("fw", FW)
def test_ascii_info_errors_and_config(ascii_host: Any, fw: str) -> None:
    host = ascii_host(fw)
    host.send("i")
    info = host.lines()
    assert [line.split(":")[0] for line in info] == [
        "Hardware version", "Firmware version", "Serial number"]
    assert info[1].endswith("0.5.6" if fw == "0.5" else "0.6.10")
    assert host.ask("zz 1") == "unknown command"
    assert host.ask("p 0") == "invalid command format"
    assert host.ask("p 3 1.0") == "invalid motor"
    assert host.ask("r axis0.no_such") == "invalid property"
    host.send("h")
    assert len(host.lines()) >= 3
    # ss keeps the modes over sr; se brings back the factory ones
    host.send("w axis0.controller.config.control_mode 2")
    host.send("ss")
    host.send("sr")
    assert host.ask("r axis0.controller.config.control_mode") == "2"
    host.send("se")
    assert host.ask("r axis0.controller.config.control_mode") == "3"


def test_ascii_required_checksums_option(ascii_host: Any) -> None:
    host = ascii_host("0.6", require_checksums=True)  # stricter than the firmware
    host.send("r axis0.current_state")
    assert host.lines() == []
    assert host.ask("r axis0.current_state", checksum=True).startswith("1*")


def test_ascii_first_y_switches_a_bare_target_to_lockstep(scenario: PlantScenario) -> None:
    core = TargetCore(scenario, TargetSpec(), (0, 1), (1, -1), "0.6")
    target = SerialTarget(core, None, PERIOD_S, lockstep=False, auto_lockstep=True)
    host = AsciiClient(target)
    try:
        assert host.ask("r axis0.current_state") == "1"
        assert not target.lockstep and core.t_s == 0.0
        host.send("y 0")
        assert target.lockstep and not target.auto_lockstep
        assert core.t_s == pytest.approx(PERIOD_S) and target.syncs == 1
    finally:
        host.close()
        target.close()


def test_can_first_sync_switches_a_bare_target_to_lockstep(
        scenario: PlantScenario, dbcs: dict[str, Any]) -> None:
    channel = f"compat-{uuid.uuid4().hex}"
    core = TargetCore(scenario, TargetSpec(), (0, 1), (1, -1), "0.6")
    target = CanTarget(core, can.Bus(interface="virtual", channel=channel), PERIOD_S,
                       lockstep=False, auto_lockstep=True)
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        host = DocClient(bus, target, dbcs["0.6"], "0.6")
        frames = host.sync()
        assert target.lockstep and target.syncs == 1 and target.ignored_syncs == 0
        # from the first SYNC on, exactly as an explicit lockstep run: heartbeats included
        assert sorted(name for _, name, _ in frames) == (
            ["Get_Encoder_Estimates"] * 2 + ["Heartbeat"] * 2)
    finally:
        bus.shutdown()
        target.close()


# --------------------------------------------------------------------------- 0.6 SDO


RX_SDO, TX_SDO = 0x04, 0x05
SDO_FORMATS = {"bool": "?", "uint8": "B", "uint32": "I", "float": "f"}


@pytest.fixture(scope="module")
def endpoints_json(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    path = tmp_path_factory.mktemp("endpoints") / "flat_endpoints.json"
    assert endpoints_main([str(path)]) == 0
    data: dict[str, Any] = json.loads(path.read_text())
    return data


def _sdo_read(host: DocClient, node: int, ep: dict[str, Any]) -> Any:
    host.send(node, RX_SDO, struct.pack("<BHB", 0, ep["id"], 0))
    (got,) = [msg for msg in host.bus_frames() if msg.arbitration_id == (node << 5 | TX_SDO)]
    _, eid, _, value = struct.unpack_from("<BHB" + SDO_FORMATS[ep["type"]], got.data)
    assert eid == ep["id"]
    return value


def test_06_sdo_parameter_access_as_odrive_documents_it(
        make: Any, endpoints_json: dict[str, Any]) -> None:
    host = make("0.6")
    eps = endpoints_json["endpoints"]
    # the version check of ODrive's parameter-access example: Get_Version as an empty frame
    host.send(1, GET_VERSION, b"")
    ver = [sig for node, name, sig in host.frames() if name == "Get_Version"]
    assert len(ver) == 1
    v = ver[0]
    assert endpoints_json["fw_version"] == (
        f"{v['Fw_Version_Major']}.{v['Fw_Version_Minor']}.{v['Fw_Version_Revision']}")
    assert endpoints_json["hw_version"] == (
        f"{v['Hw_Version_Major']}.{v['Hw_Version_Minor']}.{v['Hw_Version_Variant']}")
    # write, then read back, a float (as can_restore_config does)
    ep = eps["axis0.controller.config.vel_integrator_limit"]
    host.send(1, RX_SDO, struct.pack("<BHBf", 1, ep["id"], 0, 1.234))
    assert host.bus_frames() == []  # 0.6.10: no write confirmation
    assert _sdo_read(host, 1, ep) == struct.unpack("<f", struct.pack("<f", 1.234))[0]
    assert host.target.core.axes[1].config.vel_integrator_limit_nm == pytest.approx(1.234)
    # integers and booleans; a value with more than 6 decimals comes back exactly
    assert _sdo_read(host, 0, eps["axis0.current_state"]) == IDLE
    host.send(0, RX_SDO, struct.pack("<BHBB", 1, eps["axis0.requested_state"]["id"], 0,
                                     CLOSED_LOOP))
    assert _sdo_read(host, 0, eps["axis0.current_state"]) == CLOSED_LOOP
    assert _sdo_read(host, 0, eps["axis0.config.enable_watchdog"]) is False
    kt = _sdo_read(host, 0, eps["axis0.motor.config.torque_constant"])
    assert kt == struct.unpack("<f", struct.pack("<f", 8.27 / 270.0))[0]
    assert _sdo_read(host, 0, eps["vbus_voltage"]) == 24.0
    # read-only, unknown ids and other opcodes: nothing happens, nothing is answered
    host.send(0, RX_SDO, struct.pack("<BHBB", 1, eps["axis0.current_state"]["id"], 0, 1))
    assert host.target.rejected_commands == 1
    host.send(0, RX_SDO, struct.pack("<BHB", 0, 60000, 0))
    host.send(0, RX_SDO, struct.pack("<BHB", 7, ep["id"], 0))
    assert host.bus_frames() == [] and host.target.unknown == 2
    assert _sdo_read(host, 0, eps["axis0.current_state"]) == CLOSED_LOOP


def test_endpoint_file_layout(endpoints_json: dict[str, Any]) -> None:
    eps = endpoints_json["endpoints"]
    ids = [e["id"] for e in eps.values()]
    assert len(set(ids)) == len(ids) and min(ids) == 1
    assert eps["axis0.controller.config.control_mode"] == {"id": eps[
        "axis0.controller.config.control_mode"]["id"], "type": "uint8", "access": "rw"}
    assert eps["vbus_voltage"]["access"] == "r"
    assert all(e["type"] in SDO_FORMATS or e["type"] == "function" for e in eps.values())
    assert eps["get_adc_voltage"]["inputs"] == [{"name": "arg0", "type": "uint8"}]
    assert eps["get_adc_voltage"]["outputs"] == [{"name": "ret0", "type": "float"}]
    assert eps["save_configuration"]["inputs"] == []


def test_06_sdo_function_calls(make: Any, endpoints_json: dict[str, Any]) -> None:
    host = make("0.6")
    eps = endpoints_json["endpoints"]
    adc = eps["get_adc_voltage"]
    host.send(0, RX_SDO, struct.pack("<BHBB", 1, adc["id"], 0, 1))  # gpio 1
    (got,) = host.bus_frames()
    assert got.arbitration_id == TX_SDO
    _, eid, _, volts = struct.unpack_from("<BHBf", got.data)
    assert (eid, volts) == (adc["id"], 0.0)
    # save_configuration: the modes survive a reboot; no answer (0.6.10)
    host.send(0, SET_CONTROLLER_MODE, struct.pack("<II", VELOCITY_CONTROL, VEL_RAMP))
    host.send(0, RX_SDO, struct.pack("<BHB", 1, eps["save_configuration"]["id"], 0))
    assert host.bus_frames() == []
    host.send(0, RX_SDO, struct.pack("<BHB", 1, eps["reboot"]["id"], 0))
    host.sync(round(REBOOT_GAP_S / PERIOD_S) + 1)
    ax = host.target.core.axes[0]
    assert (int(ax.control_mode), int(ax.input_mode)) == (VELOCITY_CONTROL, VEL_RAMP)
    host.send(0, ESTOP)
    host.send(0, RX_SDO, struct.pack("<BHB", 1, eps["clear_errors"]["id"], 0))
    assert host.heartbeat(0)["Axis_Error"] == 0
