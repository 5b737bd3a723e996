"""Tests of the SIL target front-ends (sim_target.frontends.can_target / serial_target / main).

In-process tests drive :class:`CanTarget` on a python-can ``virtual`` bus from a test-side
host that speaks through the codec. Child-process tests start ``python -m sim_target.main``
for real (serial over a pty; CAN over a python-can-remote server child process). All tests
are lockstep and make no timing assertions; timeouts only bound waiting.
"""

from __future__ import annotations

import itertools
import math
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest
import serial

from hal.bus_config import load_bus
from hal.can_remote_server import free_port
from hal.odrive import ascii_codec
from hal.odrive import can_codec as codec
from sim_target.frontends.can_target import CanTarget
from sim_target.frontends.faults import FaultSpec, parse_fault
from sim_target.frontends.frontend_base import STOP_MAX_SECONDS, Deadlines
from sim_target.odrive.axis import AxisError
from sim_target.odrive.target_spec import load_target_spec
from sim_target.physics.spec import PlantScenario, load_plant_scenario
from sim_target.target_core import TargetCore

REPO = Path(__file__).resolve().parents[2]
RIGHT, LEFT = 0, 1  # node ids of the bus files (and axis indices)
CL = codec.AxisState.CLOSED_LOOP_CONTROL
IDLE = codec.AxisState.IDLE
WAIT_S = 15.0  # upper bound for any wait on a child process (never reached when healthy)

Frames = list[tuple[int, codec.CanMessage]]


@pytest.fixture(scope="module")
def scenario() -> PlantScenario:
    # Starts at rest, so wheel motion comes from the commanded torque only.
    return load_plant_scenario("setpoint")


# --------------------------------------------------------------------------- in-process


class Host:
    """Test-side host on a virtual bus; pumps the in-process target after each send."""

    def __init__(self, bus: can.BusABC, target: CanTarget) -> None:
        self.bus = bus
        self.target = target
        self.seq = itertools.count()

    def send_raw(self, arb: int, data: bytes = b"", rtr: bool = False, dlc: int | None = None,
                 extended: bool = False) -> None:
        self.bus.send(can.Message(arbitration_id=arb, data=data, is_remote_frame=rtr,
                                  dlc=len(data) if dlc is None else dlc,
                                  is_extended_id=extended))
        self.pump()

    def send(self, node: int, msg: codec.CanMessage) -> None:
        self.send_raw(*codec.encode(node, msg))

    def request(self, node: int, cmd: codec.Cmd, rtr: bool = True) -> None:
        arb, data = codec.encode_request(node, cmd)
        self.send_raw(arb, data, rtr=rtr)

    def pump(self) -> None:
        while self.target.poll(0.0):
            pass

    def drain(self) -> Frames:
        out: Frames = []
        while (msg := self.bus.recv(0.0)) is not None:
            assert not msg.is_remote_frame
            node, m = codec.decode(msg.arbitration_id, bytes(msg.data))
            assert not isinstance(m, codec.Request)
            out.append((node, m))
        return out

    def sync(self) -> Frames:
        self.send_raw(*codec.encode_sync(next(self.seq)))
        return self.drain()

    def arm(self, nodes: tuple[int, ...] = (RIGHT, LEFT)) -> None:
        for n in nodes:
            self.send(n, codec.SetControllerMode(codec.ControlMode.TORQUE,
                                                 codec.InputMode.PASSTHROUGH))
            self.send(n, codec.ClearErrors())
            self.send(n, codec.SetAxisState(CL))

    def cycle(self, right_nm: float | None, left_nm: float | None) -> Frames:
        """One control cycle: torques (None = not sent), then SYNC; the frames it caused."""
        if right_nm is not None:
            self.send(RIGHT, codec.SetInputTorque(right_nm))
        if left_nm is not None:
            self.send(LEFT, codec.SetInputTorque(left_nm))
        return self.sync()

    def until_heartbeat(self, right_nm: float | None, left_nm: float | None,
                        limit: int = 300) -> dict[int, codec.Heartbeat]:
        for _ in range(limit):
            hbs = heartbeats(self.cycle(right_nm, left_nm))
            if hbs:
                return hbs
        raise AssertionError("no heartbeat")

    def ask(self, node: int, cmd: codec.Cmd, rtr: bool = True) -> codec.CanMessage:
        self.request(node, cmd, rtr)
        frames = self.drain()
        assert len(frames) == 1 and frames[0][0] == node, frames
        return frames[0][1]


def heartbeats(frames: Frames) -> dict[int, codec.Heartbeat]:
    return {n: m for n, m in frames if isinstance(m, codec.Heartbeat)}


def encoders(frames: Frames) -> list[tuple[int, codec.EncoderEstimates]]:
    return [(n, m) for n, m in frames if isinstance(m, codec.EncoderEstimates)]


@pytest.fixture
def rig(scenario: PlantScenario) -> Iterator[tuple[Host, CanTarget]]:
    channel = f"sil-test-{uuid.uuid4().hex}"
    cfg = load_bus("can_remote")
    core = TargetCore(scenario, load_target_spec("can_remote"), cfg.node_ids, cfg.directions)
    target_bus = can.Bus(interface="virtual", channel=channel)
    host_bus = can.Bus(interface="virtual", channel=channel)
    target = CanTarget(core, target_bus, scenario.period_s, lockstep=True)
    try:
        yield Host(host_bus, target), target
    finally:
        target.close()
        host_bus.shutdown()


def test_first_sync_sends_encoders_then_heartbeats(rig: tuple[Host, CanTarget]) -> None:
    host, target = rig
    assert host.drain() == []  # nothing before the first SYNC in lockstep
    frames = host.sync()
    assert [(n, type(m)) for n, m in frames] == [
        (RIGHT, codec.EncoderEstimates), (LEFT, codec.EncoderEstimates),
        (RIGHT, codec.Heartbeat), (LEFT, codec.Heartbeat)]
    assert all(m.axis_state == IDLE for m in heartbeats(frames).values())
    # Heartbeats then every 0.1 s of simulated time = every 100 SYNCs.
    hb_syncs = [k for k in range(2, 202) if heartbeats(host.sync())]
    assert hb_syncs == [101, 201]
    assert target.syncs == 201 and target.sync_gaps == 0
    assert target.core.t_s == pytest.approx(0.201)


def test_arm_sequence_reports_closed_loop(rig: tuple[Host, CanTarget]) -> None:
    host, _ = rig
    host.arm()
    hbs = heartbeats(host.cycle(0.0, 0.0))
    assert set(hbs) == {RIGHT, LEFT}
    for hb in hbs.values():
        assert (hb.axis_state, hb.axis_error, hb.procedure_result) == (CL, 0, 0)


@pytest.mark.parametrize(("right_nm", "left_nm", "wheel_signs"), [
    (0.5, -0.5, (1, 1)),   # left motor is mirrored: negative drive torque = forward
    (0.5, 0.5, (1, -1)),   # positive torque on the left drive rolls that wheel backwards
])
def test_torque_moves_wheels_in_commanded_direction(
        rig: tuple[Host, CanTarget], right_nm: float, left_nm: float,
        wheel_signs: tuple[int, int]) -> None:
    host, target = rig
    host.arm()
    first = encoders(host.cycle(right_nm, left_nm))
    for _ in range(200):
        last = encoders(host.cycle(right_nm, left_nm))
        assert [n for n, _ in last] == [RIGHT, LEFT]  # one estimate per drive, in order
    for (_, a), (_, b), torque in zip(first, last, (right_nm, left_nm)):
        # In the DRIVE frame each encoder follows its own drive's torque sign.
        assert math.copysign(1.0, b.pos_turns - a.pos_turns) == math.copysign(1.0, torque)
        assert b.vel_turns_s * torque > 0.0
    phi_r, phi_l = target.core.plant.wheel_angles  # wheel frame: + is forward
    assert (math.copysign(1, phi_r), math.copysign(1, phi_l)) == wheel_signs


def test_watchdog_expires_without_setpoints_and_recovers(rig: tuple[Host, CanTarget]) -> None:
    host, target = rig
    host.arm()
    for _ in range(10):
        host.cycle(0.2, -0.2)  # last feed at t = 0.009 s
    seen: list[dict[int, codec.Heartbeat]] = []
    for _ in range(200):  # SYNCs alone, up to t = 0.21 s: they must not feed the watchdog
        hbs = heartbeats(host.sync())
        if hbs:
            seen.append(hbs)
    assert [hbs[RIGHT].axis_state for hbs in seen] == [CL, IDLE]  # t = 0.101, 0.201 s
    for hb in seen[-1].values():
        assert hb.axis_state == IDLE
        assert hb.axis_error & codec.WATCHDOG_TIMER_EXPIRED
    err = host.ask(RIGHT, codec.Cmd.GET_ERROR)
    assert isinstance(err, codec.GetError)
    assert err.active_errors & codec.WATCHDOG_TIMER_EXPIRED
    assert err.disarm_reason == codec.WATCHDOG_TIMER_EXPIRED
    # Re-arming without clearing is refused; Clear_Errors + Set_Axis_State recovers.
    host.send(RIGHT, codec.SetAxisState(CL))
    assert target.core.axes[RIGHT].state == IDLE
    for n in (RIGHT, LEFT):
        host.send(n, codec.ClearErrors())
        host.send(n, codec.SetAxisState(CL))
    hbs = host.until_heartbeat(0.2, -0.2)
    for hb in hbs.values():
        assert (hb.axis_state, hb.axis_error) == (CL, 0)


def test_estop_disarms_one_axis(rig: tuple[Host, CanTarget]) -> None:
    host, _ = rig
    host.arm()
    host.cycle(0.1, -0.1)
    host.send(LEFT, codec.Estop())
    hbs = host.until_heartbeat(0.1, -0.1)
    assert hbs[RIGHT].axis_state == CL and hbs[RIGHT].axis_error == 0
    assert hbs[LEFT].axis_state == IDLE
    assert hbs[LEFT].axis_error & codec.ESTOP_REQUESTED
    err = host.ask(LEFT, codec.Cmd.GET_ERROR, rtr=False)  # empty data frame form
    assert isinstance(err, codec.GetError)
    assert err.disarm_reason == codec.ESTOP_REQUESTED


def test_requests_answered_without_feeding_watchdog(rig: tuple[Host, CanTarget]) -> None:
    host, target = rig
    host.arm()
    for _ in range(20):
        last = encoders(host.cycle(0.5, None))  # left drive armed with zero torque
    ax = target.core.axes[RIGHT]
    enc = host.ask(RIGHT, codec.Cmd.GET_ENCODER_ESTIMATES)
    assert isinstance(enc, codec.EncoderEstimates)
    assert enc == last[0][1]  # same values as the cyclic estimate after the last SYNC
    iq = host.ask(RIGHT, codec.Cmd.GET_IQ, rtr=False)
    assert isinstance(iq, codec.Iq)
    kt = ax.config.torque_constant_nm_per_a
    assert iq.setpoint_a == pytest.approx(0.5 / kt, rel=1e-6)
    bus = host.ask(RIGHT, codec.Cmd.GET_BUS_VOLTAGE_CURRENT)
    assert isinstance(bus, codec.BusVoltageCurrent)
    assert bus.voltage_v == 24.0
    assert bus.current_a == pytest.approx(0.5 * 2 * math.pi * enc.vel_turns_s / 24.0, rel=1e-4)
    assert bus.current_a > 0.0
    tq = host.ask(RIGHT, codec.Cmd.GET_TORQUES)
    assert isinstance(tq, codec.Torques)
    assert (tq.target_nm, tq.estimate_nm) == (pytest.approx(0.5), pytest.approx(0.5))
    assert host.ask(RIGHT, codec.Cmd.GET_ERROR) == codec.GetError(0, 0)
    # Only requests and SYNCs from now on: the watchdog must expire anyway.
    for _ in range(150):
        host.sync()
        for cmd in codec.REQUESTABLE:
            host.request(RIGHT, cmd)
        replies = host.drain()
        assert {type(m) for _, m in replies} - {codec.Heartbeat} == {
            codec.GetVersion, codec.GetError, codec.Address, codec.EncoderEstimates,
            codec.Iq, codec.Temperature, codec.BusVoltageCurrent, codec.Torques,
            codec.Powers}
    err = host.ask(RIGHT, codec.Cmd.GET_ERROR)
    assert isinstance(err, codec.GetError)
    assert err.active_errors & codec.WATCHDOG_TIMER_EXPIRED
    assert ax.state == IDLE
    assert target.requests == 5 + 150 * len(codec.REQUESTABLE) + 1
    assert target.malformed == 0


def test_malformed_frames_are_counted_and_dropped(rig: tuple[Host, CanTarget]) -> None:
    host, target = rig
    torque_id = codec.arbitration_id(RIGHT, codec.Cmd.SET_INPUT_TORQUE)
    state_id = codec.arbitration_id(LEFT, codec.Cmd.SET_AXIS_STATE)
    host.send_raw(torque_id, b"\x00\x00\x80")                         # dlc
    host.send_raw(torque_id, b"\x00\x00\xc0\x7f")                     # NaN torque
    host.send_raw(state_id, rtr=True, dlc=4)                          # RTR on a Set_*
    host.send_raw(codec.SYNC_ID, b"\x01\x00")                         # short SYNC
    host.send_raw(codec.SYNC_ID, rtr=True, dlc=4)                     # RTR SYNC
    assert target.malformed == 5
    assert target.malformed_reasons == {"dlc": 2, "non_finite": 1, "rtr": 2}
    # An unknown command: not malformed, answered as the firmware does (not at all).
    host.send_raw(codec.arbitration_id(RIGHT, 0x1E), b"\x01")
    assert target.unknown == 1 and target.malformed == 5
    # Not ours: other node ids, extended ids, drive->host payloads; not malformed.
    host.send_raw(codec.arbitration_id(7, codec.Cmd.SET_INPUT_TORQUE), b"\xff")
    host.send_raw(torque_id, b"\x00\x00\x00\x3f", extended=True)
    host.send(RIGHT, codec.Heartbeat(0, 8))
    assert target.ignored == 3 and target.malformed == 5
    # Decodes, but the axis refuses the value.
    host.send(LEFT, codec.SetAxisState(99))
    assert target.rejected_commands == 1
    assert host.drain() == [] and target.syncs == 0 and target.core.t_s == 0.0
    assert len(host.sync()) == 4  # still serving: 2 estimates + 2 heartbeats


def test_fault_injection_methods(rig: tuple[Host, CanTarget]) -> None:
    host, target = rig
    host.arm()
    for _ in range(5):
        host.cycle(0.5, -0.5)
    target.faults.freeze_feedback("right")
    frozen = target.core.encoders[RIGHT]
    seen_left = set()
    for _ in range(20):
        enc = dict(encoders(host.cycle(0.5, -0.5)))
        assert (enc[RIGHT].pos_turns, enc[RIGHT].vel_turns_s) == pytest.approx(frozen)
        seen_left.add(enc[LEFT].pos_turns)
    assert len(seen_left) > 1  # the other drive's feedback keeps moving
    assert target.core.encoders[RIGHT] != frozen  # ... and so does the plant
    requested = host.ask(RIGHT, codec.Cmd.GET_ENCODER_ESTIMATES)
    assert isinstance(requested, codec.EncoderEstimates)
    assert requested.pos_turns == pytest.approx(frozen[0])

    target.faults.stop_heartbeats(LEFT)
    assert not target.faults.heartbeats_enabled("left")
    hbs = host.until_heartbeat(0.5, -0.5)
    assert set(hbs) == {RIGHT}
    host.request(LEFT, codec.Cmd.HEARTBEAT)  # requested heartbeats stop too
    assert host.drain() == []
    assert isinstance(host.ask(RIGHT, codec.Cmd.HEARTBEAT), codec.Heartbeat)

    target.faults.inject_error("right")
    hbs = host.until_heartbeat(0.5, -0.5)
    assert hbs[RIGHT].axis_state == IDLE
    assert hbs[RIGHT].axis_error == AxisError.INJECTED_FAULT
    assert target.core.axes[LEFT].state == CL
    target.faults.inject_error(LEFT, codec.WATCHDOG_TIMER_EXPIRED)
    assert target.core.axes[LEFT].errors == codec.WATCHDOG_TIMER_EXPIRED
    with pytest.raises(ValueError):
        target.faults.inject_error("middle")


def test_scheduled_faults_take_effect_at_simulated_time(rig: tuple[Host, CanTarget]) -> None:
    host, target = rig
    host.arm()
    target.faults.schedule(parse_fault("drive_error:left@0.05"))
    target.faults.schedule(parse_fault("heartbeat_stop:right@0.05"))
    target.faults.schedule(parse_fault("feedback_freeze:right@0.02"))
    target.faults.schedule(FaultSpec("drive_error", RIGHT, 0.0, 0x10))  # due now: at once
    assert target.core.axes[RIGHT].errors == 0x10
    assert len(target.faults.pending) == 3
    for _ in range(49):
        host.cycle(None, -0.2)
    assert target.core.axes[LEFT].state == CL  # t = 0.049 s
    assert len(target.faults.pending) == 2
    host.cycle(None, -0.2)  # t = 0.050 s
    assert target.faults.pending == ()
    assert target.core.axes[LEFT].errors == AxisError.INJECTED_FAULT
    assert not target.faults.heartbeats_enabled(RIGHT)


def test_parse_fault() -> None:
    assert parse_fault("drive_error:right@5.0") == FaultSpec(
        "drive_error", RIGHT, 5.0, AxisError.INJECTED_FAULT)
    assert parse_fault("heartbeat_stop:left@3") == FaultSpec("heartbeat_stop", LEFT, 3.0)
    assert parse_fault(" feedback_freeze:right@2.5e-1 ") == FaultSpec(
        "feedback_freeze", RIGHT, 0.25)
    assert parse_fault("drive_error:left:0x1000000@1.5").bits == 0x0100_0000
    assert parse_fault("drive_error:left:8").at_s == 0.0
    assert str(parse_fault("drive_error:left:8@1.5")) == "drive_error:left:0x8@1.5"
    for bad in ("bogus:right@1", "drive_error:middle@1", "heartbeat_stop:left:5@1",
                "drive_error:right@-1", "drive_error:right:0@1", "drive_error@1", "",
                "drive_error:right@1@2", "drive_error:right:0x100000000@1"):
        with pytest.raises(ValueError):
            parse_fault(bad)


def test_deadlines_catch_up_and_skip_with_a_fake_clock() -> None:
    now = [100.0]
    dl = Deadlines(0.001, lambda: now[0], max_catchup_s=0.01)
    assert dl.take_due() == 0
    assert dl.timeout() == pytest.approx(0.001)
    now[0] += 0.0035
    assert dl.take_due() == 3  # late: catch up one period at a time
    assert dl.timeout() == pytest.approx(0.0005)
    now[0] += 5.0
    assert dl.take_due() == 10  # stalled: at most max_catchup_s of periods
    assert dl.skipped > 4000
    assert dl.take_due() == 0


def test_realtime_mode_with_a_fake_clock(scenario: PlantScenario) -> None:
    channel = f"sil-test-{uuid.uuid4().hex}"
    cfg = load_bus("can_remote")
    core = TargetCore(scenario, load_target_spec("can_remote"), cfg.node_ids, cfg.directions)
    now = [0.0]

    def clock() -> float:
        now[0] += 0.0004
        return now[0]

    with can.Bus(interface="virtual", channel=channel) as host_bus:
        target = CanTarget(core, can.Bus(interface="virtual", channel=channel),
                           scenario.period_s, lockstep=False, clock=clock)
        try:
            host_bus.send(can.Message(arbitration_id=codec.SYNC_ID, data=b"\0\0\0\0",
                                      is_extended_id=False))
            assert target.run(max_seconds=0.02) == STOP_MAX_SECONDS
        finally:
            target.close()
        frames = []
        while (msg := host_bus.recv(0.0)) is not None:
            frames.append(codec.decode(msg.arbitration_id, bytes(msg.data)))
    assert core.steps == 20 and target.ignored_syncs == 1
    n_enc = sum(isinstance(m, codec.EncoderEstimates) for _, m in frames)
    assert n_enc == 2 * core.steps  # the fake clock wakes the target once per period
    assert sum(isinstance(m, codec.Heartbeat) for _, m in frames) == 2  # at t = 0.001 s only


# --------------------------------------------------------------------------- child processes


def spawn(procs: list[subprocess.Popen[bytes]], args: list[str], log_dir: Path,
          name: str) -> subprocess.Popen[bytes]:
    with open(log_dir / f"{name}.out", "wb") as out, open(log_dir / f"{name}.err", "wb") as err:
        p = subprocess.Popen(args, cwd=REPO, stdin=subprocess.DEVNULL, stdout=out, stderr=err)
    procs.append(p)
    return p


def sim_args(*extra: str) -> list[str]:
    return [sys.executable, "-m", "sim_target.main", "--scenario", "setpoint", *extra]


def wait_for(pred: Callable[[], bool], what: str, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + WAIT_S
    while not pred():
        assert proc.poll() is None, f"{what}: child exited with {proc.returncode}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def sigterm(proc: subprocess.Popen[bytes]) -> int:
    proc.send_signal(signal.SIGTERM)
    return proc.wait(WAIT_S)


class SerialHost:
    """ASCII host on the pty with pyserial; replies parsed by the codec's LineReader."""

    def __init__(self, path: str) -> None:
        self.port = serial.Serial(path, baudrate=921600, timeout=0.05)
        self.reader = ascii_codec.LineReader()
        self.pending: list[ascii_codec.Line] = []

    def send(self, text: str, with_checksum: bool = True) -> None:
        self.port.write(ascii_codec.frame_line(text, with_checksum))

    def replies(self, n: int) -> list[ascii_codec.Line]:
        deadline = time.monotonic() + WAIT_S
        while len(self.pending) < n:
            assert time.monotonic() < deadline, f"timed out waiting for {n} replies"
            self.pending += self.reader.feed(self.port.read(max(1, self.port.in_waiting)))
        out, self.pending = self.pending[:n], self.pending[n:]
        return out

    def ask(self, text: str, with_checksum: bool = True) -> str:
        self.send(text, with_checksum)
        (line,) = self.replies(1)
        assert line.checksummed == with_checksum
        return line.text


def test_serial_child_process(children: list[subprocess.Popen[bytes]], tmp_path: Path) -> None:
    pty_file = tmp_path / "sim.pty"
    # our daemon's bus file: lockstep from the start, checksums required
    proc = spawn(children, sim_args("--bus", "serial", "--bus-config", "serial_pty",
                                    "--pty-file", str(pty_file)), tmp_path, "sim")
    wait_for(pty_file.exists, "the pty file", proc)
    path = pty_file.read_text()
    assert path.endswith("\n") and path.strip().startswith("/dev/")
    host = SerialHost(path.strip())
    try:
        for ax in (0, 1):
            host.send(f"w axis{ax}.controller.config.control_mode 1")
            host.send(f"w axis{ax}.controller.config.input_mode 1")
        host.send("sc")
        for ax in (0, 1):
            host.send(f"w axis{ax}.requested_state 8")
        assert host.ask("r axis0.current_state") == "8"
        assert host.ask("r axis1.current_state") == "8"
        positions = []
        for k in range(100):
            host.send("c 0 0.5")
            host.send("c 1 -0.5")
            host.send(f"y {k}")
            host.send("f 0")
            host.send("f 1")
            replies = host.replies(2)
            assert all(r.checksummed for r in replies)
            positions.append([ascii_codec.parse_feedback_reply(r.text) for r in replies])
        (p0r, _), (p0l, _) = positions[0]
        (p1r, v1r), (p1l, v1l) = positions[-1]
        assert p1r > p0r and v1r > 0.0  # right drive: positive torque, positive turns
        assert p1l < p0l and v1l < 0.0  # left drive (mirrored): negative torque
        assert host.ask("r axis0.current_state") == "8"  # 'c' kept the watchdog fed

        # Error replies, with and without checksum.
        assert host.ask("f 7") == ascii_codec.REPLY_INVALID_MOTOR
        assert host.ask("r axis5.current_state") == ascii_codec.REPLY_INVALID_MOTOR
        assert host.ask("r axis0.no_such_thing") == ascii_codec.REPLY_INVALID_PROPERTY
        assert host.ask("w axis0.current_state 1") == ascii_codec.REPLY_INVALID_PROPERTY
        assert host.ask("w axis0.controller.config.control_mode 9") == \
            ascii_codec.REPLY_INVALID_FORMAT
        assert host.ask("q 1") == ascii_codec.REPLY_INVALID_FORMAT
        assert float(host.ask("r vbus_voltage")) == 24.0

        # Garbage, an overlong line, a bad checksum, a line without the required checksum:
        # all dropped silently; the next valid request is answered.
        host.port.write(b"\x00\xff\x80 garbage\n" + b"x" * 400 + b"\n" + b"f 0*1\n")
        host.send("r axis0.current_state", with_checksum=False)
        assert host.ask("r axis1.controller.config.input_mode") == "1"
        before = ascii_codec.parse_feedback_reply(host.ask("f 0"))
        host.send("y 100")
        after = ascii_codec.parse_feedback_reply(host.ask("f 0"))
        assert before == positions[-1][0] and after != before
        assert sigterm(proc) == 0  # while the host still has the port open
    finally:
        host.port.close()
    assert (tmp_path / "sim.out").read_text() == path
    err = (tmp_path / "sim.err").read_text()
    assert "rbfbot sim: bus=serial" in err and "mode=lockstep" in err
    assert not pty_file.exists()


def test_serial_child_exits_when_host_disconnects(
        children: list[subprocess.Popen[bytes]], tmp_path: Path) -> None:
    pty_file = tmp_path / "sim.pty"
    proc = spawn(children, sim_args("--bus", "serial", "--pty-file", str(pty_file)),
                 tmp_path, "sim")
    wait_for(pty_file.exists, "the pty file", proc)
    host = SerialHost(pty_file.read_text().strip())
    try:
        assert host.ask("r axis0.current_state") == "1"
    finally:
        host.port.close()
    assert proc.wait(WAIT_S) == 0
    assert "host_disconnected" in (tmp_path / "sim.err").read_text()


def test_config_errors_exit_2(children: list[subprocess.Popen[bytes]], tmp_path: Path) -> None:
    for i, extra in enumerate((["--scenario", "no_such_scenario"],
                               ["--bus", "serial", "--fault", "heartbeat_stop:left@1"],
                               ["--fault", "explode:right"])):
        proc = spawn(children, sim_args(*extra), tmp_path, f"bad{i}")
        assert proc.wait(WAIT_S) == 2
        assert (tmp_path / f"bad{i}.err").read_text().strip()


def accepts(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


class RemoteHost:
    """Host on the python-can-remote server."""

    def __init__(self, url: str) -> None:
        self.bus = can.Bus(interface="remote", channel=url)
        self.seq = itertools.count()

    def send(self, node: int, msg: codec.CanMessage) -> None:
        arb, data = codec.encode(node, msg)
        self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))

    def sync(self) -> None:
        arb, data = codec.encode_sync(next(self.seq))
        self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))

    def recv(self, timeout: float) -> tuple[int, codec.CanMessage] | None:
        msg = self.bus.recv(timeout)
        if msg is None:
            return None
        node, m = codec.decode(msg.arbitration_id, bytes(msg.data), msg.is_remote_frame)
        assert not isinstance(m, codec.Request)
        return node, m

    def recv_until(self, pred: Callable[[Frames], bool]) -> Frames:
        frames: Frames = []
        deadline = time.monotonic() + WAIT_S
        while not pred(frames):
            assert time.monotonic() < deadline, f"timed out; got {frames}"
            got = self.recv(0.1)
            if got is not None:
                frames.append(got)
        return frames


def test_can_child_over_remote_server(children: list[subprocess.Popen[bytes]],
                                      tmp_path: Path) -> None:
    port = free_port()
    server = spawn(children, [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", "sil",
                              "-H", "127.0.0.1", "-p", str(port)], tmp_path, "server")
    wait_for(lambda: accepts(port), "the python-can-remote server", server)
    url = f"ws://127.0.0.1:{port}/"
    proc = spawn(children, sim_args("--bus", "can", "--channel", url, "--lockstep"),
                 tmp_path, "sim")
    host = RemoteHost(url)
    try:
        # SYNCs reach the target only once it has connected; wait for its first answer.
        deadline = time.monotonic() + WAIT_S
        first: Frames = []
        while not encoders(first):
            assert proc.poll() is None and time.monotonic() < deadline, "target not answering"
            host.sync()
            got = host.recv(0.2)
            first += [got] if got is not None else []
        first += host.recv_until(lambda f: set(heartbeats(first + f)) == {RIGHT, LEFT})
        assert all(hb.axis_state == IDLE for hb in heartbeats(first).values())
        while host.recv(0.3) is not None:  # drain answers to SYNCs still in flight
            pass

        for n in (RIGHT, LEFT):
            host.send(n, codec.SetControllerMode(codec.ControlMode.TORQUE,
                                                 codec.InputMode.PASSTHROUGH))
            host.send(n, codec.ClearErrors())
            host.send(n, codec.SetAxisState(CL))
        states: dict[int, int] = {}
        start: list[tuple[int, codec.EncoderEstimates]] = []
        last: list[tuple[int, codec.EncoderEstimates]] = []
        for _ in range(150):
            host.send(RIGHT, codec.SetInputTorque(0.5))
            host.send(LEFT, codec.SetInputTorque(-0.5))
            host.sync()
            frames = host.recv_until(lambda f: len(encoders(f)) == 2)
            last = encoders(frames)
            assert [n for n, _ in last] == [RIGHT, LEFT]
            start = start or last
            states.update({n: hb.axis_state for n, hb in heartbeats(frames).items()})
        assert states == {RIGHT: CL, LEFT: CL}  # heartbeats arrived, reporting closed loop
        assert last[0][1].pos_turns > start[0][1].pos_turns
        assert last[1][1].pos_turns < start[1][1].pos_turns
    finally:
        host.bus.shutdown()
    assert sigterm(proc) == 0
    err = (tmp_path / "sim.err").read_text()
    assert "rbfbot sim: bus=can" in err and url in err
    server.terminate()
    server.wait(WAIT_S)


#: What this module needs (see the markers in pyproject.toml).
pytestmark = [pytest.mark.subprocess]
