"""Tests of the ODrive CAN backend against a scripted fake drive on python-can buses.

The fake drive is a thread on its own bus instance (``virtual``, or ``remote`` through a real
RemoteBusServer child process). It decodes every host frame with the codec, records it, and
answers like a drive: heartbeats, closed loop on request, encoder estimates after SYNC.
A *barrier* (an extended-ID marker frame from a probe bus, which the fake records in bus
order) makes "the fake has seen everything the host sent so far" deterministic.
"""

from __future__ import annotations

import itertools
import math
import os
import socket
import struct
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import closing
from pathlib import Path

import can
import pytest
from rig_common import no_leftovers, stop_thread  # noqa: F401 (autouse fixture)

from hal.bus_config import BusConfig, CanSpec
from hal.can_remote_server import RemoteBusServer, RemoteServerError, port_is_free
from hal.errors import BusError, DriveArmError, DriveConnectError
from hal.factory import open_drives
from hal.odrive import can_codec as codec
from hal.odrive.backend_base import DEFAULT_BUS_ERROR_LIMIT
from hal.odrive.can_backend import OdriveCanDrives

DT = 0.01
MARKER_ID = 0x1ABC_DE00  # extended ID: never an ODrive frame
NODES = (0, 1)


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def script_pos(seq: int, node: int) -> float:
    """Encoder position [turns] the fake reports for node ``node`` after SYNC ``seq``."""
    return f32(0.125 * (seq + 1) * (node + 1))


def script_vel(seq: int, node: int) -> float:
    return f32(-0.5 * (seq + 1) + node)


class FakeDrive:
    """Two scripted ODrive nodes answering on ``bus`` from a thread."""

    def __init__(self, bus: can.BusABC, probe: can.BusABC, node_ids: tuple[int, int] = NODES,
                 heartbeat_period_s: float | None = None, quiet: bool = False) -> None:
        self.bus = bus
        self.probe = probe
        self.node_ids = node_ids
        self.heartbeat_period_s = heartbeat_period_s
        #: quiet: no heartbeat at start or on a state change, only answers to RTR requests
        #: (like the SIL target in lockstep, whose cyclic heartbeat runs on simulated time).
        self.quiet = quiet
        self.state = {n: int(codec.AxisState.IDLE) for n in node_ids}
        self.errors = {n: 0 for n in node_ids}
        #: node -> error bits that Clear_Errors cannot clear and that refuse closed loop.
        self.sticky_errors: dict[int, int] = {}
        self.answer_sync = True
        self.host: list[tuple[int, object]] = []  # decoded host frames (node, message)
        self.host_raw: list[tuple[int, bytes]] = []
        self.host_t: list[float] = []  # time.monotonic() at which each host frame arrived
        self.sent_raw: list[tuple[int, bytes]] = []
        self.markers: set[int] = set()
        self._marker_seq = itertools.count(1)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-can-drive", daemon=True)

    # -- test side
    def start(self) -> FakeDrive:
        if not self.quiet:
            for n in self.node_ids:
                self._heartbeat(n)
        self._thread.start()
        return self

    def stop(self) -> None:
        stop_thread(self._stop, self._thread)

    def barrier(self, timeout_s: float = 5.0) -> None:
        """Return once the fake has processed every frame sent before this call."""
        k = next(self._marker_seq)
        self.probe.send(can.Message(arbitration_id=MARKER_ID, data=k.to_bytes(4, "little"),
                                    is_extended_id=True))
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                if k in self.markers:
                    return
            assert time.monotonic() < deadline, "fake drive did not reach the barrier"
            time.sleep(0.001)

    def host_frames(self) -> list[tuple[int, object]]:
        with self._lock:
            return list(self.host)

    def commands(self) -> list[tuple[int, object]]:
        """Host frames other than RTR requests."""
        return [f for f in self.host_frames() if not isinstance(f[1], codec.Request)]

    def requests(self) -> list[tuple[int, object]]:
        return [f for f in self.host_frames() if isinstance(f[1], codec.Request)]

    def push_encoders(self, values: dict[int, tuple[float, float]]) -> None:
        for n, (p, v) in values.items():
            self._send(codec.encode(n, codec.EncoderEstimates(p, v)))

    # -- drive side
    def _send(self, frame: tuple[int, bytes]) -> None:
        arb, data = frame
        self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        with self._lock:
            self.sent_raw.append((arb, bytes(data)))

    def _heartbeat(self, n: int) -> None:
        self._send(codec.encode(n, codec.Heartbeat(self.errors[n], self.state[n])))

    def _run(self) -> None:
        next_hb = time.monotonic()
        while not self._stop.is_set():
            if self.heartbeat_period_s is not None and time.monotonic() >= next_hb:
                next_hb = time.monotonic() + self.heartbeat_period_s
                for n in self.node_ids:
                    self._heartbeat(n)
            msg = self.bus.recv(0.002)
            if msg is None:
                continue
            if msg.is_extended_id and msg.arbitration_id == MARKER_ID:
                with self._lock:
                    self.markers.add(int.from_bytes(msg.data, "little"))
                continue
            node, m = codec.decode(msg.arbitration_id, msg.data, msg.is_remote_frame)
            with self._lock:
                self.host.append((node, m))
                self.host_raw.append((msg.arbitration_id, bytes(msg.data)))
                self.host_t.append(time.monotonic())
            self._react(node, m)

    def _react(self, node: int, m: object) -> None:
        if isinstance(m, codec.Sync):
            if self.answer_sync:
                for n in self.node_ids:
                    self._send(codec.encode(n, codec.EncoderEstimates(
                        script_pos(m.seq, n), script_vel(m.seq, n))))
            return
        if node not in self.state:
            return
        if isinstance(m, codec.Request):
            if m.cmd == codec.Cmd.HEARTBEAT:
                self._heartbeat(node)
            elif m.cmd == codec.Cmd.GET_ENCODER_ESTIMATES:
                self._send(codec.encode(node, codec.EncoderEstimates(
                    script_pos(-1, node), script_vel(-1, node))))
            elif m.cmd == codec.Cmd.GET_BUS_VOLTAGE_CURRENT:
                self._send(codec.encode(node, codec.BusVoltageCurrent(24.0, 0.5 + node)))
            elif m.cmd == codec.Cmd.GET_IQ:
                self._send(codec.encode(node, codec.Iq(1.0 + node, 1.5 + node)))
        elif isinstance(m, codec.ClearErrors):
            self.errors[node] = self.sticky_errors.get(node, 0)
        elif isinstance(m, codec.SetAxisState):
            if m.requested_state == codec.AxisState.CLOSED_LOOP_CONTROL and self.errors[node]:
                self.state[node] = int(codec.AxisState.IDLE)
            else:
                self.state[node] = m.requested_state
            if not self.quiet:
                self._heartbeat(node)
        elif isinstance(m, codec.Estop):
            self.state[node] = int(codec.AxisState.IDLE)
            self.errors[node] |= codec.ESTOP_REQUESTED
            if not self.quiet:
                self._heartbeat(node)


def bus_config(channel: str, *, lockstep: bool = True, interface: str = "virtual",
               directions: tuple[int, int] = (1, -1), fw: str = "0.6") -> BusConfig:
    return BusConfig(transport="can", node_ids=NODES, directions=directions, lockstep=lockstep,
                     odrive_fw=fw,
                     can=CanSpec(interface=interface, channel=channel, bitrate=1_000_000))


class Rig:
    """Owns every bus, fake and backend of a test, and closes them all."""

    def __init__(self) -> None:
        self.channel = f"hal-can-{uuid.uuid4().hex}"
        self.fakes: list[FakeDrive] = []
        self.closers: list[Callable[[], None]] = []

    def virtual(self) -> can.BusABC:
        bus = can.Bus(interface="virtual", channel=self.channel)
        self.closers.append(bus.shutdown)
        return bus

    def drives(self, *, lockstep: bool = True, log_path: str | None = None,
               fw: str = "0.6") -> OdriveCanDrives:
        d = OdriveCanDrives(bus_config(self.channel, lockstep=lockstep, fw=fw), DT,
                            log_path=log_path)
        self.closers.append(d.close)
        return d

    def fake(self, quiet: bool = False) -> FakeDrive:
        f = FakeDrive(self.virtual(), self.virtual(), quiet=quiet)
        self.fakes.append(f)
        return f.start()

    def close(self) -> None:
        try:
            for f in self.fakes:
                f.stop()
        finally:
            for c in reversed(self.closers):
                c()


@pytest.fixture
def rig() -> Iterator[Rig]:
    with closing(Rig()) as r:
        yield r


def armed_pair(rig: Rig, *, lockstep: bool = True) -> tuple[OdriveCanDrives, FakeDrive]:
    drives = rig.drives(lockstep=lockstep)
    fake = rig.fake()
    drives.connect(2.0)
    drives.arm(2.0)
    return drives, fake


# --------------------------------------------------------------------------- connect / arm


def test_connect_and_arm_sequence(rig: Rig) -> None:
    drives = rig.drives()
    fake = rig.fake()
    drives.connect(2.0)
    fake.barrier()
    assert fake.commands() == []  # connecting sends no command (at most heartbeat requests)
    assert [s.axis_state for s in drives.state.status] == [1, 1]
    drives.arm(2.0)
    fake.barrier()
    expected: list[tuple[int, object]] = []
    for n in NODES:
        expected += [(n, codec.SetControllerMode(1, 1)), (n, codec.ClearErrors(0)),
                     (n, codec.SetAxisState(8))]
    assert fake.commands() == expected
    raw = [r for r, (_, m) in zip(fake.host_raw, fake.host_frames())
           if not isinstance(m, codec.Request)]
    assert raw[:3] == [(0x00B, bytes([1, 0, 0, 0, 1, 0, 0, 0])), (0x018, b"\x00"),
                       (0x007, bytes([8, 0, 0, 0]))]
    assert raw[3][0] == 1 << 5 | 0x0B
    assert all(m == codec.Request(n, codec.Cmd.HEARTBEAT) for n, m in fake.requests())
    assert drives.armed
    assert [s.axis_state for s in drives.state.status] == [8, 8]
    assert drives.state.stats.sent == 6 + len(fake.requests())
    assert drives.state.stats.malformed == 0


def test_realtime_arm_feeds_the_watchdog_until_confirmed(rig: Rig) -> None:
    """Real time: the closed-loop confirmation comes with the next cyclic heartbeat (100 ms
    on ODrive defaults), as long as a 100 ms watchdog; arm sends 0 Nm meanwhile."""
    drives = rig.drives(lockstep=False)
    fake = FakeDrive(rig.virtual(), rig.virtual(), heartbeat_period_s=0.1, quiet=True)
    rig.fakes.append(fake)
    fake.start()
    drives.connect(2.0)
    drives.arm(2.0)
    t_armed = time.monotonic()
    fake.barrier()
    frames = list(zip(fake.host_frames(), fake.host_t))
    t_state = max(t for (_, m), t in frames if isinstance(m, codec.SetAxisState))
    assert drives.armed
    assert fake.requests() == []  # real drives: cyclic heartbeats, nothing is requested
    for node in NODES:
        feeds = [(m, t) for (n, m), t in frames
                 if n == node and isinstance(m, codec.SetInputTorque) and t >= t_state]
        assert feeds and all(m.torque_nm == 0.0 for m, _ in feeds)
        # from the closed-loop request to the confirmation, the watchdog (100 ms) is fed
        # at least every 50 ms (the HAL feeds every 10 ms; the rest is slack for load)
        stamps = [t_state] + [t for _, t in feeds] + [t_armed]
        assert max(b - a for a, b in zip(stamps, stamps[1:])) < 0.05, node


def test_lockstep_connect_and_arm_ask_for_heartbeats(rig: Rig) -> None:
    drives = rig.drives()
    fake = rig.fake(quiet=True)  # heartbeats only on request
    drives.connect(2.0)
    drives.arm(2.0)
    assert drives.armed
    fake.barrier()
    reqs = fake.requests()
    assert len(reqs) >= 4 and len(reqs) % 2 == 0
    assert reqs[:2] == [(0, codec.Request(0, codec.Cmd.HEARTBEAT)),
                        (1, codec.Request(1, codec.Cmd.HEARTBEAT))]
    assert {raw for raw, (_, m) in zip(fake.host_raw, fake.host_frames())
            if isinstance(m, codec.Request)} == {(0x001, b""), (0x021, b"")}
    # ...but only while connecting/arming: then, once, the initial encoder estimates for
    # cycle 0 (no SYNC yet), and nothing else while polling
    n = len(fake.host_frames())
    for k in range(10):
        drives.poll(k * DT)
        assert drives.wait_feedback(k * DT, 0, 1.0)
    fake.barrier()
    assert fake.host_frames()[n:] == [(0, codec.Request(0, codec.Cmd.GET_ENCODER_ESTIMATES)),
                                      (1, codec.Request(1, codec.Cmd.GET_ENCODER_ESTIMATES))]
    fb = drives.state.feedback
    assert (fb[0].pos_turns, fb[1].pos_turns) == (script_pos(-1, 0), -script_pos(-1, 1))
    assert fb[0].stamp_s == 0.0


def test_realtime_connect_only_listens(rig: Rig) -> None:
    drives = rig.drives(lockstep=False)
    fake = rig.fake(quiet=True)
    with pytest.raises(DriveConnectError):
        drives.connect(0.1)
    fake.barrier()
    assert fake.host_frames() == []
    assert drives.state.stats.sent == 0


def test_connect_timeout_names_missing_drive(rig: Rig) -> None:
    drives = rig.drives()
    with pytest.raises(DriveConnectError, match=r"right drive \(node 0\) and left drive"):
        drives.connect(0.05)
    FakeDrive(rig.virtual(), rig.virtual(), node_ids=(0, 7)).start().stop()  # one heartbeat
    with pytest.raises(DriveConnectError) as ei:
        drives.connect(0.05)
    assert "left drive (node 1)" in str(ei.value)
    assert "right" not in str(ei.value)


def test_arm_failure_reports_drive_and_error_bits(rig: Rig) -> None:
    drives = rig.drives()
    fake = rig.fake()
    fake.sticky_errors[1] = codec.WATCHDOG_TIMER_EXPIRED
    fake.errors[1] = codec.WATCHDOG_TIMER_EXPIRED
    drives.connect(2.0)
    t0 = time.monotonic()
    with pytest.raises(DriveArmError) as ei:
        drives.arm(0.15)
    assert time.monotonic() - t0 >= 0.15
    text = str(ei.value)
    assert "left drive (node 1)" in text
    assert "0x01000000" in text and "WATCHDOG_TIMER_EXPIRED" in text
    assert "IDLE" in text
    assert "right drive" not in text  # the right one armed
    assert not drives.armed
    assert drives.state.status[0].axis_state == 8


# --------------------------------------------------------------------------- signs, feedback


def test_direction_signs_both_ways(rig: Rig) -> None:
    drives, fake = armed_pair(rig)
    drives.send_torques(0.5, 0.25)
    drives.send_torques(math.nan, math.inf)
    fake.barrier()
    torques = [(n, m.torque_nm) for n, m in fake.commands()
               if isinstance(m, codec.SetInputTorque)]
    assert torques == [(0, 0.5), (1, -0.25), (0, 0.0), (1, 0.0)]
    assert drives.nonfinite_torques == 2
    fake.push_encoders({0: (1.5, 2.0), 1: (3.0, -4.0)})
    drives.poll(7.0)
    fb = drives.state.feedback
    assert (fb[0].pos_turns, fb[0].vel_turns_s, fb[0].stamp_s) == (1.5, 2.0, 7.0)
    assert (fb[1].pos_turns, fb[1].vel_turns_s, fb[1].stamp_s) == (-3.0, 4.0, 7.0)


def test_torque_is_zero_until_armed(rig: Rig) -> None:
    drives = rig.drives()
    fake = rig.fake()
    drives.connect(2.0)
    drives.send_torques(1.0, -1.0)
    fake.barrier()
    assert [m for _, m in fake.commands()] == [codec.SetInputTorque(0.0)] * 2


def test_lockstep_wait_feedback(rig: Rig) -> None:
    drives, fake = armed_pair(rig)
    fb = drives.state.feedback
    for k in range(5):
        assert drives.wait_feedback(k * DT, k, 2.0)
        if k == 0:  # cycle 0 asked for the initial estimates (RTR), once
            assert (fb[0].pos_turns, fb[1].vel_turns_s) == (script_pos(-1, 0),
                                                            -script_vel(-1, 1))
        else:
            assert (fb[0].pos_turns, fb[0].vel_turns_s) == (script_pos(k - 1, 0),
                                                            script_vel(k - 1, 0))
            assert (fb[1].pos_turns, fb[1].vel_turns_s) == (-script_pos(k - 1, 1),
                                                            -script_vel(k - 1, 1))
            assert fb[0].stamp_s == fb[1].stamp_s == k * DT
        drives.send_torques(0.1 * k, 0.2)
        drives.sync(k)
    fake.barrier()
    cycles = fake.commands()[6:]
    assert len(cycles) == 15
    for k in range(5):
        n0, t0 = cycles[3 * k]
        n1, t1 = cycles[3 * k + 1]
        assert (n0, n1) == (0, 1)
        assert isinstance(t0, codec.SetInputTorque) and isinstance(t1, codec.SetInputTorque)
        assert t0.torque_nm == f32(0.1 * k) and t1.torque_nm == f32(-0.2)
        assert cycles[3 * k + 2] == (codec.BROADCAST_NODE, codec.Sync(k))
    assert drives.wait_feedback(5 * DT, 5, 2.0)
    assert drives.state.stats.timeouts == 0
    enc_requests = [(n, m) for n, m in fake.requests() if m.cmd != codec.Cmd.HEARTBEAT]
    assert enc_requests == [(0, codec.Request(0, codec.Cmd.GET_ENCODER_ESTIMATES)),
                            (1, codec.Request(1, codec.Cmd.GET_ENCODER_ESTIMATES))]
    # the drive stops answering: one counted timeout, no exception
    fake.answer_sync = False
    drives.sync(5)
    t0 = time.monotonic()
    assert not drives.wait_feedback(6 * DT, 6, 0.05)
    assert time.monotonic() - t0 >= 0.05
    assert drives.state.stats.timeouts == 1
    assert fb[0].pos_turns == script_pos(4, 0)


def test_sync_seq_wraps_to_u32(rig: Rig) -> None:
    drives, fake = armed_pair(rig)
    drives.sync(2**32 + 3)
    fake.barrier()
    assert fake.commands()[-1] == (codec.BROADCAST_NODE, codec.Sync(3))


# --------------------------------------------------------------------------- bad input


def test_malformed_frames_counted_and_dropped(rig: Rig) -> None:
    drives = rig.drives()
    probe = rig.virtual()
    before = (drives.state.feedback[1].pos_turns, drives.state.feedback[1].stamp_s)
    bad = [
        (0x001, bytes(4)),                                    # heartbeat with DLC 4
        (0x01E, bytes(8)),                                    # unknown cmd 0x1E
        (0x029, struct.pack("<ff", math.nan, 1.0)),           # node 1 encoder, NaN pos
        (0x029, struct.pack("<ff", 1.0, math.inf)),           # node 1 encoder, inf vel
        (0x009, bytes(3)),                                    # node 0 encoder, DLC 3
        (0x00E, struct.pack("<f", math.nan)),                 # NaN torque (another host)
    ]
    for arb, data in bad:
        probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    arb, data = codec.encode(0, codec.EncoderEstimates(0.75, -0.5))
    probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    drives.poll(1.0)  # must not raise
    st = drives.state.stats
    assert st.malformed == 6
    assert dict(drives.malformed_reasons) == {"dlc": 2, "unknown_id": 1, "non_finite": 3}
    assert st.received == 1 and st.dropped == 0
    assert (drives.state.feedback[1].pos_turns, drives.state.feedback[1].stamp_s) == before
    assert drives.state.feedback[0].pos_turns == 0.75
    assert drives.state.status[0].stamp_s == -math.inf  # the bad heartbeat changed nothing


@pytest.mark.parametrize("fw", ["0.6", "0.5"])
def test_valid_odrive_messages_we_do_not_use_are_ignored_not_malformed(
        rig: Rig, fw: str) -> None:
    drives = rig.drives(fw=fw)
    probe = rig.virtual()
    if fw == "0.6":
        frames = [codec.encode(0, codec.GetError(0, 0), fw),
                  codec.encode(0, codec.Temperature(30.0, 40.0), fw),
                  codec.encode(1, codec.Powers(1.0, 2.0), fw),
                  codec.encode(0, codec.Opaque(0x05, bytes(8)), fw),   # TxSdo
                  codec.encode(0, codec.SetInputTorque(0.0), fw),       # another host
                  codec.encode(0, codec.GetVersion(), fw)]
        names = {"Get_Error": 1, "Get_Temperature": 1, "Get_Powers": 1,
                 "TxSdo": 1, "Set_Input_Torque": 1, "Get_Version": 1}
    else:
        frames = [codec.encode(0, codec.MotorError(0x10), fw),
                  codec.encode(1, codec.EncoderCount(100, 100), fw),
                  codec.encode(0, codec.AdcVoltage(3.3), fw),
                  codec.encode(1, codec.ControllerError(1), fw),
                  codec.encode(1, codec.SensorlessEstimates(1.0, 2.0), fw)]
        names = {"Get_Motor_Error": 1, "Get_Encoder_Count": 1, "Get_ADC_Voltage": 1,
                 "Get_Controller_Error": 1, "Get_Sensorless_Estimates": 1}
    frames.append(codec.encode_request(1, codec.Cmd.GET_IQ, fw))  # another host asking
    names["Get_Iq request"] = 1
    for arb, data in frames:
        probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False,
                               is_remote_frame=not data))
    arb, data = codec.encode(0, codec.Heartbeat(0, 8, 0, True), fw)
    probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    drives.poll(1.0)
    st = drives.state.stats
    assert st.malformed == 0 and dict(drives.malformed_reasons) == {}
    assert dict(drives.ignored) == names
    assert st.dropped == len(frames) and st.received == 1
    assert drives.state.status[0].axis_state == 8
    # the Set_Input_Torque to our node 0 came from another master
    assert st.foreign_commands == (1 if fw == "0.6" else 0)


def test_05_heartbeat_errors_and_clear_errors_payload(rig: Rig) -> None:
    drives = rig.drives(fw="0.5")
    probe = rig.virtual()
    arb, data = codec.encode(1, codec.Heartbeat(codec.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED_V05,
                                                1, 0, True), "0.5")
    probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    drives.poll(0.5)
    assert drives.state.status[1].axis_error == 0x800
    assert "WATCHDOG_TIMER_EXPIRED" in drives._describe(1)
    drives._tx_clear_errors(0)  # 0.5: Clear_Errors has no payload
    msg = probe.recv(2.0)
    assert msg is not None and msg.arbitration_id == 0x018 and msg.dlc == 0


def test_kernel_filters_only_on_socketcan(rig: Rig) -> None:
    from hal.odrive.can_backend import KERNEL_FILTER_INTERFACES, node_filters

    assert KERNEL_FILTER_INTERFACES == {"socketcan"}
    assert node_filters((0, 5)) == [
        {"can_id": 0x000, "can_mask": 0x7E0, "extended": False},
        {"can_id": 0x0A0, "can_mask": 0x7E0, "extended": False}]
    # virtual bus: no software filters from us (they would stall the non-blocking drain)
    assert rig.drives().bus.filters is None


def test_frames_from_other_nodes_ignored(rig: Rig) -> None:
    drives = rig.drives()
    probe = rig.virtual()
    frames = [codec.encode(5, codec.Heartbeat(0, 8)),
              codec.encode(5, codec.EncoderEstimates(9.0, 9.0)),
              codec.encode(0, codec.SetInputTorque(1.0)),   # a command, not feedback
              codec.encode_sync(1)]
    for arb, data in frames:
        probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    probe.send(can.Message(arbitration_id=0x0000_0021, data=bytes(8), is_extended_id=True))
    drives.poll(0.5)
    st = drives.state.stats
    assert (st.dropped, st.received, st.malformed) == (5, 0, 0)
    assert [s.stamp_s for s in drives.state.status] == [-math.inf, -math.inf]
    assert [f.stamp_s for f in drives.state.feedback] == [-math.inf, -math.inf]
    with pytest.raises(DriveConnectError):
        drives.connect(0.02)


# --------------------------------------------------------------------------- watchdog


def test_watchdog_fed_only_by_send_torques(rig: Rig) -> None:
    drives, fake = armed_pair(rig, lockstep=False)
    fake.barrier()
    n_host, n_sent = len(fake.host_frames()), drives.state.stats.sent
    for k in range(20):
        drives.poll(k * DT)
    drives.sync(0)  # real-time mode: a mark only, no frame
    fake.push_encoders({0: (1.0, 0.0), 1: (2.0, 0.0)})
    assert drives.wait_feedback(0.3, 1, 2.0)
    drives.sync(1)
    assert not drives.wait_feedback(0.31, 2, 0.02)  # no fresh feedback: timeout, still silent
    fake.barrier()
    assert len(fake.host_frames()) == n_host
    assert drives.state.stats.sent == n_sent
    drives.send_torques(0.2, 0.2)
    fake.barrier()
    assert [m for _, m in fake.host_frames()[n_host:]] == [
        codec.SetInputTorque(f32(0.2)), codec.SetInputTorque(f32(-0.2))]


# --------------------------------------------------------------------------- disarm / estop


def test_disarm_zero_torque_before_idle_and_estop(rig: Rig) -> None:
    drives, fake = armed_pair(rig)
    drives.send_torques(0.3, 0.3)
    drives.disarm()
    fake.barrier()
    assert fake.commands()[-4:] == [(0, codec.SetInputTorque(0.0)),
                                       (1, codec.SetInputTorque(0.0)),
                                       (0, codec.SetAxisState(1)), (1, codec.SetAxisState(1))]
    assert not drives.armed
    drives.estop()
    fake.barrier()
    assert fake.commands()[-2:] == [(0, codec.Estop()), (1, codec.Estop())]
    assert fake.host_raw[-1] == (1 << 5 | 0x02, b"")
    drives.poll(1.0)
    assert all(s.axis_error & codec.ESTOP_REQUESTED for s in drives.state.status)


# --------------------------------------------------------------------------- bus errors


def test_bus_errors_raise_only_after_consecutive_failures(rig: Rig,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    drives, fake = armed_pair(rig)

    def broken_send(msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("tx buffer full")

    def broken_recv(timeout: float | None = None) -> can.Message | None:
        raise can.CanOperationError("rx failed")

    good_send = drives.bus.send
    monkeypatch.setattr(drives.bus, "send", broken_send)
    drives.send_torques(0.1, 0.1)      # 2 consecutive failures: counted, not raised
    drives.sync(0)                     # 3: counted, never raised from sync
    with pytest.raises(BusError, match="5 consecutive"):
        drives.send_torques(0.1, 0.1)  # 5: the limit
    assert drives.state.stats.bus_errors == 5
    monkeypatch.setattr(drives.bus, "send", good_send)
    drives.send_torques(0.1, 0.1)      # a success resets the streak
    assert drives.state.stats.bus_errors == 5
    monkeypatch.setattr(drives.bus, "send", broken_send)
    for _ in range(2):
        drives.send_torques(0.0, 0.0)  # 2, 4: below the limit
    with pytest.raises(BusError):
        drives.send_torques(0.0, 0.0)  # 6
    assert drives.state.stats.bus_errors == 11
    monkeypatch.setattr(drives.bus, "send", good_send)
    monkeypatch.setattr(drives.bus, "recv", broken_recv)
    drives.poll(1.0)                   # receive failures never raise here
    assert not drives.wait_feedback(1.0, 1, 0.02)
    assert isinstance(drives.last_io_error, can.CanOperationError)
    assert drives.state.stats.bus_errors >= 11 + 5
    with pytest.raises(BusError):
        drives.send_torques(0.0, 0.0)  # sends work, but receiving has failed 5+ times
    fake.barrier()


# --------------------------------------------------------------------------- logging


@pytest.mark.parametrize("suffix", [".asc", ".log"])
def test_can_log_round_trip(rig: Rig, tmp_path: Path, suffix: str) -> None:
    path = str(tmp_path / ("bus" + suffix))
    drives = rig.drives(log_path=path)
    fake = rig.fake()
    drives.connect(2.0)
    drives.arm(2.0)
    for k in range(3):
        drives.wait_feedback(k * DT, k, 2.0)
        drives.send_torques(0.25 * k, -0.5)
        drives.sync(k)
    drives.wait_feedback(3 * DT, 3, 2.0)
    drives.disarm()
    fake.barrier()
    drives.poll(4 * DT)
    drives.close()
    logged = list(can.LogReader(path))
    tx = [(m.arbitration_id, bytes(m.data)) for m in logged if not m.is_rx]
    rx = [(m.arbitration_id, bytes(m.data)) for m in logged
          if m.is_rx and not m.is_extended_id]
    markers = [m for m in logged if m.is_extended_id]
    assert tx == fake.host_raw
    assert rx == fake.sent_raw
    assert len([m for m in logged if not m.is_rx and not m.is_remote_frame]) == 6 + 3 * 3 + 4
    assert sum(m.is_remote_frame for m in logged) == len(fake.requests())
    # the barrier's marker frame was received (and logged) too, with its extended ID
    assert [(m.arbitration_id, m.is_rx) for m in markers] == [(MARKER_ID, True)]
    stamps = sorted({round(m.timestamp, 6) for m in logged})
    assert set(stamps) <= {round(k * DT, 6) for k in range(5)}  # the loop clock, not wall time


# --------------------------------------------------------------------------- remote server


def test_remote_server_refuses_a_port_in_use() -> None:
    """A second server on a busy port fails clearly instead of silently joining the bus of
    whatever listens there."""
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        assert not port_is_free(port)
        with pytest.raises(RemoteServerError, match=f"port {port} .* in use"):
            RemoteBusServer("x", port).start()
    assert port_is_free(port)


def test_remote_server_child_process_exchange_and_reaped() -> None:
    channel = f"hal-remote-{uuid.uuid4().hex}"
    pid = None
    with pytest.raises(RuntimeError, match="body failed"):
        with RemoteBusServer(channel) as server:
            pid = server.pid
            assert server.url.startswith("ws://127.0.0.1:") and server.is_running()
            a = can.Bus(interface="remote", channel=server.url, bitrate=1_000_000)
            try:
                b = can.Bus(interface="remote", channel=server.url, bitrate=1_000_000)
                try:
                    a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02\x03",
                                       is_extended_id=False))
                    got = b.recv(5.0)
                    assert got is not None and got.arbitration_id == 0x123
                    assert bytes(got.data) == b"\x01\x02\x03"
                    b.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
                    back = a.recv(5.0)
                    assert back is not None and back.arbitration_id == 0x7FF
                    assert back.dlc == 0
                finally:
                    b.shutdown()
            finally:
                a.shutdown()
            raise RuntimeError("body failed")
    assert pid is not None
    assert server.process is None and server.returncode is not None
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # reaped, not a zombie


def test_bus_server_gone_under_a_live_hal() -> None:
    """The interface's own exceptions (python-can-remote: a closed websocket, a broken pipe)
    are transport failures like can.CanError: counted, BusError after the limit, close()
    quiet - never an exception the loop does not expect."""
    server = RemoteBusServer(f"hal-gone-{uuid.uuid4().hex}").start()
    try:
        d = OdriveCanDrives(bus_config(server.url, lockstep=False, interface="remote"), DT)
    finally:
        server.stop()
    try:
        d.poll(0.0)  # receive fails: counted
        with pytest.raises(BusError, match="consecutive transport failures"):
            for _ in range(10):
                d.send_torques(0.1, 0.1)
        assert d.state.stats.bus_errors >= DEFAULT_BUS_ERROR_LIMIT
        assert d.last_io_error is not None
    finally:
        d.close()  # does not raise either


def test_drives_over_remote_server(rig: Rig) -> None:
    with RemoteBusServer(f"hal-remote-{uuid.uuid4().hex}") as server:
        host_bus_cfg = bus_config(server.url, interface="remote")
        drives = OdriveCanDrives(host_bus_cfg, DT)
        rig.closers.append(drives.close)
        fake_bus = can.Bus(interface="remote", channel=server.url)
        probe = can.Bus(interface="remote", channel=server.url)
        fake = FakeDrive(fake_bus, probe)
        try:
            fake.start()
            drives.connect(5.0)
            drives.arm(5.0)
            for k in range(3):
                assert drives.wait_feedback(k * DT, k, 5.0)
                drives.send_torques(0.1, 0.1)
                drives.sync(k)
            assert drives.wait_feedback(3 * DT, 3, 5.0)
            assert drives.state.feedback[1].pos_turns == -script_pos(2, 1)
            drives.disarm()
            fake.barrier()
        finally:
            fake.stop()
            drives.close()
            fake_bus.shutdown()
            probe.shutdown()
    assert server.returncode is not None


# --------------------------------------------------------------------------- factory


def test_factory(rig: Rig) -> None:
    d = open_drives(bus_config(rig.channel), DT)
    rig.closers.append(d.close)
    assert isinstance(d, OdriveCanDrives) and d.lockstep and d.directions == (1, -1)
    d2 = open_drives(bus_config("ignored"), DT, can_channel=rig.channel)
    rig.closers.append(d2.close)
    assert isinstance(d2, OdriveCanDrives) and d2.channel == rig.channel
    with pytest.raises(ValueError, match="plant"):
        open_drives(BusConfig(transport="inprocess"), DT)
    with pytest.raises(ValueError):
        open_drives(bus_config(rig.channel), DT, serial_port="/dev/null")
    d.close()
    d.close()  # twice is fine
    with pytest.raises(BusError):
        d.send_torques(0.0, 0.0)


def _vcan0_missing() -> str | None:
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return f"the kernel has no CAN sockets (AF_CAN: {exc})"
    if not Path("/sys/class/net/vcan0").exists():
        return "no vcan0 interface"
    return None


@pytest.mark.skipif(_vcan0_missing() is not None, reason=str(_vcan0_missing()))
def test_kernel_filters_on_vcan0_pass_only_our_nodes() -> None:
    cfg = BusConfig(transport="can", node_ids=NODES, lockstep=False,
                    can=CanSpec(interface="socketcan", channel="vcan0"))
    drives = OdriveCanDrives(cfg, DT)
    other = can.Bus(interface="socketcan", channel="vcan0")
    try:
        assert drives.bus.filters == [
            {"can_id": n << 5, "can_mask": 0x7E0, "extended": False} for n in NODES]
        for node in (5, 9, NODES[0]):
            arb, data = codec.encode(node, codec.EncoderEstimates(1.0, 2.0))
            other.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        time.sleep(0.05)
        drives.poll(0.0)
        # the kernel dropped nodes 5 and 9: nothing of theirs reached Python
        assert drives.state.stats.dropped == 0 and drives.state.stats.received == 1
    finally:
        other.shutdown()
        drives.close()


def test_error_bits_latch_until_clear_errors(rig: Rig) -> None:
    """A heartbeat's error bits stay in ``latched_error`` when a later heartbeat (a second
    sender's, spoofing OK) says none, until the HAL clears the drive's errors."""
    drives = rig.drives()
    probe = rig.virtual()
    for err in (0x800, 0x0):
        arb, data = codec.encode(1, codec.Heartbeat(err, 8, 0, True))
        probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    drives.poll(0.5)
    st = drives.state.status[1]
    assert st.axis_error == 0 and st.latched_error == 0x800
    drives.clear_errors()
    assert st.latched_error == 0


def test_a_stale_error_heartbeat_in_flight_during_arming_does_not_stay_latched(
        rig: Rig) -> None:
    """Re-arming after a drive error: a heartbeat the drive sent before it processed the
    Clear_Errors (still on the wire) must not re-latch the cleared error once a newer
    status confirms CLOSED_LOOP (the race that re-faulted a re-arm under load)."""
    drives = rig.drives()
    fake = rig.fake()
    drives.connect(2.0)
    drives.clear_errors()
    probe = rig.virtual()
    arb, data = codec.encode(1, codec.Heartbeat(0x400, int(codec.AxisState.IDLE), 0, True))
    probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    drives.arm(2.0)
    fake.barrier()
    st = drives.state.status[1]
    assert st.axis_state == codec.AxisState.CLOSED_LOOP_CONTROL
    assert st.latched_error == 0 and st.axis_error == 0


# --------------------------------------------------------------------------- receive times


def test_realtime_frames_are_stamped_with_their_receive_time(rig: Rig) -> None:
    """python-can's msg.timestamp, mapped onto the loop clock: frames that arrived 0.3 s
    before a late poll are 0.3 s old there, and the supervisor calls that stale; in
    lockstep the poll's now_s stamps them (plant time)."""
    from firmware_py.daemon.safety import FaultKind, LoopFigures, SafetySupervisor

    drives = rig.drives(lockstep=False)
    probe = rig.virtual()
    for n in NODES:
        for msg in (codec.Heartbeat(0, 8), codec.EncoderEstimates(0.5, 0.0)):
            arb, data = codec.encode(n, msg)
            probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    time.sleep(0.3)
    drives.poll(100.0)  # the loop clock's origin is its own
    ages = [100.0 - fb.stamp_s for fb in drives.state.feedback]
    assert all(0.29 <= a <= 0.5 for a in ages), ages
    sup = SafetySupervisor()
    sup.begin_connect(99.0)
    sup.connected(99.0)
    sup.armed(99.0, 0)
    assert not sup.check(100.0, drives.state, (), LoopFigures(DT, realtime=False))
    stale = [f for f in sup.faults if f.kind is FaultKind.FEEDBACK_STALE]
    assert [f.wheel for f in stale] == [0, 1] and stale[0].figures["age_s"] >= 0.29
    ls = rig.drives(lockstep=True)
    arb, data = codec.encode(0, codec.EncoderEstimates(0.5, 0.0))
    probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    time.sleep(0.05)
    ls.poll(7.0)
    assert ls.state.feedback[0].stamp_s == 7.0


def test_future_or_absurd_frame_timestamps_are_counted_never_fresh(rig: Rig) -> None:
    drives = rig.drives(lockstep=False)
    probe = can.Bus(interface="virtual", channel=rig.channel, preserve_timestamps=True)
    rig.closers.append(probe.shutdown)
    now = time.time()
    for ts in (now + 3600.0, 1.0, now - 120.0):
        arb, data = codec.encode(0, codec.EncoderEstimates(9.0, 0.0))
        probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False,
                               timestamp=ts))
    arb, data = codec.encode(1, codec.Heartbeat(0x800, 8))
    probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False,
                           timestamp=now + 3600.0))
    arb, data = codec.encode(1, codec.EncoderEstimates(0.25, 0.0))
    probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False,
                           timestamp=time.time()))
    drives.poll(5.0)
    st = drives.state.stats
    assert (st.bad_stamps, st.malformed, st.received) == (4, 0, 5)
    fb = drives.state.feedback
    assert fb[0].stamp_s == -math.inf and fb[0].pos_turns == 0.0  # never fresh, never used
    assert fb[1].pos_turns == -0.25 and 4.9 < fb[1].stamp_s <= 5.0
    hb = drives.state.status[1]
    assert hb.stamp_s == -math.inf and hb.latched_error == 0x800  # the error still latches


def test_contradictions_and_foreign_nodes_are_counted_apart(rig: Rig) -> None:
    drives = rig.drives()
    probe = rig.virtual()
    frames = [codec.encode(0, codec.Heartbeat(0, 8)), codec.encode(0, codec.Heartbeat(0, 8)),
              codec.encode(1, codec.Heartbeat(0, 8)), codec.encode(1, codec.Heartbeat(0, 1)),
              codec.encode(0, codec.EncoderEstimates(1.0, 0.0)),
              codec.encode(0, codec.EncoderEstimates(1.5, 0.0)),
              codec.encode(7, codec.EncoderEstimates(1.5, 0.0))]
    for arb, data in frames:
        probe.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    drives.poll(1.0)
    st = drives.state.stats
    assert (st.conflicts, st.foreign, st.dropped, st.malformed) == (2, 1, 1, 0)
    assert [s.conflicts for s in drives.state.status] == [0, 1]
    assert [f.conflicts for f in drives.state.feedback] == [1, 0]


def test_electrical_readings_polled_from_the_command_path(rig: Rig) -> None:
    drives, fake = armed_pair(rig)
    assert drives.electrical_every == 10  # 0.1 s at DT = 0.01
    n0 = len(fake.requests())
    for _ in range(9):
        drives.send_torques(0.0, 0.0)
    fake.barrier()
    assert len(fake.requests()) == n0
    drives.send_torques(0.0, 0.0)
    fake.barrier()
    asked = [(n, m.cmd) for n, m in fake.requests()[n0:]]  # type: ignore[attr-defined]
    C = codec.Cmd
    assert asked == [(0, C.GET_BUS_VOLTAGE_CURRENT), (0, C.GET_IQ),
                     (1, C.GET_BUS_VOLTAGE_CURRENT), (1, C.GET_IQ)]
    deadline = time.monotonic() + 5.0
    el = drives.state.electrical
    while el[1].seq < 2:
        assert time.monotonic() < deadline
        drives.poll(1.0)
        time.sleep(0.002)
    assert (el[0].bus_voltage_v, el[0].bus_current_a, el[0].iq_measured_a) == (24.0, 0.5, 1.5)
    # the left drive is mirrored: its currents are stored in the wheel frame
    assert (el[1].iq_setpoint_a, el[1].iq_measured_a, el[1].bus_current_a) == (-2.0, -2.5, 1.5)
    assert drives.state.stats.malformed == 0
