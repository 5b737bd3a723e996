"""A bare ``rbfbot sim`` behaves like factory-fresh ODrives, as ODrive's examples expect.

Real child processes: ``python -m sim_target.main`` hosting its own python-can-remote bus
(``--start-bus-server`` on a free port) and a host joining it, written from ODrive's CAN
protocol page and its published ``can_simple.py`` example (read, not copied): set the axis
to closed loop, wait for a heartbeat reporting it, then stream Set_Input_Vel every 100 ms
while printing the cyclic encoder estimates.

Measured on the wall clock (marked ``realtime``): the factory rates (encoder estimates
every 10 ms, heartbeats every 100 ms) with generous bounds, real time until the first SYNC
and lockstep after it. Every child is terminated and reaped whatever the outcome.
"""

from __future__ import annotations

import math
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from rig_common import no_leftovers  # noqa: F401 (autouse fixture)

from hal.can_remote_server import free_port

REPO = Path(__file__).resolve().parents[2]
WAIT_S = 15.0

pytestmark = [pytest.mark.subprocess, pytest.mark.realtime]


def start_sim(children: list[subprocess.Popen[bytes]], tmp_path: Path,
              *extra: str) -> tuple[subprocess.Popen[bytes], str]:
    port = free_port()
    url = f"ws://127.0.0.1:{port}/"
    args = [sys.executable, "-m", "sim_target.main", "--bus", "can", "--scenario", "setpoint",
            "--start-bus-server", "--channel", url, *extra]
    with open(tmp_path / "sim.err", "wb") as err:
        proc = subprocess.Popen(args, cwd=REPO, stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=err)
    children.append(proc)
    deadline = time.monotonic() + WAIT_S
    while "hosting the CAN bus" not in (tmp_path / "sim.err").read_text():
        assert proc.poll() is None, (tmp_path / "sim.err").read_text()
        assert time.monotonic() < deadline, "the target did not start its bus server"
        time.sleep(0.05)
    return proc, url


def join(url: str) -> can.BusABC:
    deadline = time.monotonic() + WAIT_S
    while True:
        try:
            return can.Bus(interface="remote", channel=url)
        except OSError:
            assert time.monotonic() < deadline
            time.sleep(0.1)


def collect(bus: can.BusABC, seconds: float) -> list[can.Message]:
    out = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is not None:
            out.append(msg)
    return out


def count(frames: list[can.Message], arb: int) -> int:
    return sum(1 for m in frames if m.arbitration_id == arb)


def stop(proc: subprocess.Popen[bytes]) -> int:
    proc.send_signal(signal.SIGTERM)
    return proc.wait(WAIT_S)


@pytest.mark.timeout(60)
def test_bare_sim_runs_in_real_time_at_factory_rates_until_a_sync(
        children: list[subprocess.Popen[bytes]], tmp_path: Path) -> None:
    proc, url = start_sim(children, tmp_path)
    bus = join(url)
    try:
        collect(bus, 0.3)  # settle
        frames = collect(bus, 2.0)
        # factory: encoder estimates every 10 ms, heartbeats every 100 ms, both nodes
        for node in (0, 1):
            assert 140 <= count(frames, node << 5 | 0x09) <= 220, count(frames, node << 5 | 9)
            assert 14 <= count(frames, node << 5 | 0x01) <= 22
        hb = next(m for m in frames if m.arbitration_id == 0x001)
        err, state, result, flags = struct.unpack("<IBBB", bytes(hb.data[:7]))
        assert (err, state, result, flags) == (0, 1, 0, 1)  # idle, trajectory done
        # the first SYNC switches to lockstep for good: then nothing moves without SYNC
        bus.send(can.Message(arbitration_id=0x080, data=struct.pack("<I", 0),
                             is_extended_id=False))
        deadline = time.monotonic() + WAIT_S
        while "lockstep from now on" not in (tmp_path / "sim.err").read_text():
            assert time.monotonic() < deadline
            time.sleep(0.05)
        collect(bus, 0.3)
        assert collect(bus, 0.5) == []
        bus.send(can.Message(arbitration_id=0x080, data=struct.pack("<I", 1),
                             is_extended_id=False))
        answer = collect(bus, 0.5)
        assert sorted(m.arbitration_id for m in answer) == [0x009, 0x029]
    finally:
        bus.shutdown()
    assert stop(proc) == 0
    err = (tmp_path / "sim.err").read_text()
    assert "mode=realtime until SYNC" in err and "watchdog=off" in err and "odrive_fw=0.6" in err


@pytest.mark.timeout(60)
@pytest.mark.parametrize("fw", ["0.6", "0.5"])
def test_doc_velocity_client_on_a_board_configured_for_velocity(
        children: list[subprocess.Popen[bytes]], tmp_path: Path, fw: str) -> None:
    """The can_simple.py flow: the example assumes a board configured for velocity control;
    here that configuration is the bus file's ``target`` section, as a user would set it
    with odrivetool. Watchdog on at 0.5 s: the 100 ms setpoint rhythm keeps it fed."""
    bus_file = tmp_path / "velocity_board.yaml"
    bus_file.write_text(
        f'transport: can\nodrive_fw: "{fw}"\nnode_ids: [0, 1]\ndirections: [1, -1]\n'
        "lockstep: false\ncan:\n  interface: remote\n  channel: ws://127.0.0.1:1/\n"
        "target:\n  control_mode: velocity\n  watchdog_enabled: true\n"
        "  watchdog_timeout_s: 0.5\n")
    proc, url = start_sim(children, tmp_path, "--bus-config", str(bus_file), "--realtime")
    bus = join(url)
    node = 0
    try:
        # the drive is there once it sends (the target joins its own bus after hosting it)
        deadline = time.monotonic() + WAIT_S
        while (msg := bus.recv(1.0)) is None or msg.arbitration_id != (node << 5 | 0x01):
            assert time.monotonic() < deadline, "no heartbeat from the drive"
        while bus.recv(timeout=0) is not None:  # flush, as the example does
            pass
        bus.send(can.Message(arbitration_id=node << 5 | 0x07, data=struct.pack("<I", 8),
                             is_extended_id=False))
        deadline = time.monotonic() + WAIT_S
        while True:
            assert time.monotonic() < deadline, "no heartbeat reporting closed loop"
            msg = bus.recv(1.0)
            if msg is not None and msg.arbitration_id == (node << 5 | 0x01):
                _, state = struct.unpack("<IB", bytes(msg.data[:5]))
                if state == 8:
                    break
        t0 = time.monotonic()
        samples: list[tuple[float, float]] = []
        next_send = t0
        while time.monotonic() - t0 < 3.0:
            now = time.monotonic()
            if now >= next_send:
                setpoint = 1.0 if now - t0 < 1.5 else -0.5
                bus.send(can.Message(arbitration_id=node << 5 | 0x0D,
                                     data=struct.pack("<ff", setpoint, 0.0),
                                     is_extended_id=False))
                next_send += 0.1
            msg = bus.recv(max(0.0, min(0.01, next_send - time.monotonic())))
            if msg is not None and msg.arbitration_id == (node << 5 | 0x09):
                _, vel = struct.unpack("<ff", bytes(msg.data))
                samples.append((time.monotonic() - t0, vel))
        hb = None
        while hb is None:
            msg = bus.recv(1.0)
            assert msg is not None
            if msg.arbitration_id == (node << 5 | 0x01):
                hb = struct.unpack("<IB", bytes(msg.data[:5]))
    finally:
        bus.shutdown()
    assert hb == (0, 8)  # still in closed loop, no error: the watchdog was fed
    assert len(samples) > 200  # about 100 estimates a second
    before = [v for t, v in samples if 1.0 < t < 1.5]
    after = [v for t, v in samples if 2.5 < t < 3.0]
    assert before and after
    assert sum(before) / len(before) == pytest.approx(1.0, abs=0.15)
    assert sum(after) / len(after) == pytest.approx(-0.5, abs=0.15)
    assert all(math.isfinite(v) for _, v in samples)
    assert stop(proc) == 0
