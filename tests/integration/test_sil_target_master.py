"""The SIL target refuses a second master (sim_target.frontends.master_guard).

In-process: a :class:`CanTarget` on a python-can ``virtual`` channel with TWO host buses
(two senders, as two clients of one python-can-remote server), and a :class:`SerialTarget`
fed interleaved lines. Lockstep, deterministic; the real-time rule is checked on the guard
with explicit receive times.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import uuid
from collections.abc import Iterator

import can
import pytest

from hal.odrive import ascii_codec
from hal.odrive import can_codec as codec
from sim_target.frontends.can_target import CanTarget
from sim_target.frontends.master_guard import WINDOW_PERIODS, MasterGuard
from sim_target.frontends.serial_target import SerialTarget
from sim_target.odrive.axis import AxisError
from sim_target.odrive.target_spec import TargetSpec, load_target_spec
from sim_target.physics.spec import PlantScenario, load_plant_scenario
from sim_target.target_core import TargetCore

RIGHT, LEFT = 0, 1
CL = codec.AxisState.CLOSED_LOOP_CONTROL
IDLE = codec.AxisState.IDLE
PERIOD_S = 0.001
GUARD_LOG = "sim_target.frontends.master_guard"


@pytest.fixture(scope="module")
def scenario() -> PlantScenario:
    return load_plant_scenario("setpoint")


class Master:
    """One sender on the shared virtual channel; pumps the in-process target after sends."""

    def __init__(self, bus: can.BusABC, target: CanTarget, fw: str, seq0: int = 0) -> None:
        self.bus, self.target, self.fw = bus, target, fw
        self.seq = itertools.count(seq0)

    def send(self, node: int, msg: codec.CanMessage) -> None:
        arb, data = codec.encode(node, msg, self.fw)
        self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        while self.target.poll(0.0):
            pass

    def drain(self) -> list[tuple[int, codec.CanMessage | codec.Request]]:
        out = []
        while (msg := self.bus.recv(0.0)) is not None:
            out.append(codec.decode(msg.arbitration_id, bytes(msg.data),
                                    msg.is_remote_frame, self.fw))
        return out

    def sync(self) -> None:
        self.send(0, codec.Sync(next(self.seq) & 0xFFFF_FFFF))

    def arm(self) -> None:
        for n in (RIGHT, LEFT):
            self.send(n, codec.SetControllerMode(codec.ControlMode.TORQUE,
                                                 codec.InputMode.PASSTHROUGH))
            self.send(n, codec.ClearErrors())
            self.send(n, codec.SetAxisState(CL))

    def torques(self, k: int, scale: float = 1.0) -> None:
        self.send(RIGHT, codec.SetInputTorque(scale * (0.1 + 0.001 * (k % 50))))
        self.send(LEFT, codec.SetInputTorque(-scale * (0.1 + 0.001 * (k % 50))))


@pytest.fixture
def two_masters(scenario: PlantScenario, request: pytest.FixtureRequest
                ) -> Iterator[tuple[Master, Master, CanTarget]]:
    fw = getattr(request, "param", "0.6")
    channel = f"sil-master-{uuid.uuid4().hex}"
    spec = load_target_spec("can_remote")
    core = TargetCore(scenario, spec, (RIGHT, LEFT), (1, -1), fw)
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(3)]
    target = CanTarget(core, buses[0], PERIOD_S, lockstep=True)
    try:
        yield Master(buses[1], target, fw), Master(buses[2], target, fw, 1000), target
    finally:
        target.close()
        for b in buses[1:]:
            b.shutdown()


def _states(target: CanTarget) -> tuple[int, int]:
    return target.core.axes[0].state, target.core.axes[1].state


@pytest.mark.parametrize("two_masters", ["0.6", "0.5"], indirect=True)
def test_second_setpoint_stream_disarms_both_until_clear(
        two_masters: tuple[Master, Master, CanTarget], caplog: pytest.LogCaptureFixture
) -> None:
    a, b, target = two_masters
    bit = AxisError.SYSTEM_LEVEL if a.fw == "0.6" else 0x1
    a.arm()
    for k in range(300):  # one master alone: never refused
        a.torques(k)
        a.sync()
    assert _states(target) == (CL, CL) and target.second_master_trips == 0
    caplog.set_level(logging.WARNING, logger=GUARD_LOG)
    tripped_at = None
    for k in range(300, 340):  # a second master joins, sending its own torques each period
        a.torques(k)
        b.torques(k, scale=-3.0)
        a.sync()
        if tripped_at is None and target.second_master_trips:
            tripped_at = k
    assert tripped_at is not None and tripped_at - 300 <= 10  # within a few periods
    assert target.second_master_trips == 1  # counted once, logged once
    lines = [r.getMessage() for r in caplog.records if "second master" in r.getMessage()]
    assert len(lines) == 1 and f"0x{bit:X}" in lines[0] and "setpoint_rate" in lines[0]
    assert target.second_master_refused > 0
    for ax in target.core.axes:
        assert ax.state == IDLE and ax.torque_output_nm == 0.0 and ax.errors & bit
    a.drain()
    for _ in range(101):
        a.sync()  # heartbeats report it
    hbs = {n: m for n, m in a.drain() if isinstance(m, codec.Heartbeat)}
    assert set(hbs) == {RIGHT, LEFT}
    for hb in hbs.values():
        assert hb.axis_state == IDLE and hb.axis_error & bit
    # Re-arming without a clear is refused; setpoints are dropped.
    a.send(RIGHT, codec.SetAxisState(CL))
    a.torques(0)
    assert _states(target) == (IDLE, IDLE)
    # An explicit clear from the master (and the second one gone): back to normal.
    a.arm()
    for k in range(300):
        a.torques(k)
        a.sync()
    assert _states(target) == (CL, CL) and target.second_master_trips == 1
    assert target.core.axes[0].torque_output_nm != 0.0
    assert sum("accepted again" in r.getMessage() for r in caplog.records) == 1


def test_two_lockstep_masters_trip_on_interleaved_syncs(
        two_masters: tuple[Master, Master, CanTarget]) -> None:
    a, b, target = two_masters
    a.arm()
    for k in range(50):
        a.torques(k)
        a.sync()
    for k in range(50, 80):  # each master: its torques, then its SYNC (never two per period)
        a.torques(k)
        a.sync()
        b.torques(k, scale=0.5)
        b.sync()
    assert target.second_master_trips == 1
    assert target.master_guard is not None and "sync_interleave" in target.master_guard.reason
    assert _states(target) == (IDLE, IDLE)


def test_one_master_over_a_faulty_link_is_not_refused(
        two_masters: tuple[Master, Master, CanTarget]) -> None:
    """Duplicated frames, setpoints delayed past a SYNC, reordered, lost and duplicated
    SYNCs, a restarted master: all one master, never refused."""
    a, _, target = two_masters
    a.arm()
    held: list[tuple[int, codec.CanMessage]] = []
    for k in range(2000):
        r = codec.SetInputTorque(0.1 + 0.001 * (k % 50))
        if k % 7 == 0:
            held.append((RIGHT, r))  # delayed: arrives in the next period
        else:
            a.send(RIGHT, r)
        for node, m in held if k % 7 == 1 else ():
            a.send(node, m)
        if k % 7 == 1:
            held.clear()
        a.send(LEFT, codec.SetInputTorque(-0.2))
        if k % 11 == 0:
            a.send(LEFT, codec.SetInputTorque(-0.2))  # duplicated
        if k % 13 == 5:
            next(a.seq)  # a lost SYNC
        elif k % 17 == 3:
            s = next(a.seq)  # two SYNCs swapped
            t = next(a.seq)
            a.send(0, codec.Sync(t))
            a.send(0, codec.Sync(s))
            continue
        elif k % 19 == 0:
            s = next(a.seq)
            a.send(0, codec.Sync(s))
            a.send(0, codec.Sync(s))  # duplicated
            continue
        if k == 1000:
            a.seq = itertools.count(0)  # the master restarted
        a.sync()
    assert target.second_master_trips == 0, target.master_guard and target.master_guard.reason
    assert _states(target) == (CL, CL)


def test_single_master_check_can_be_turned_off(scenario: PlantScenario) -> None:
    channel = f"sil-master-{uuid.uuid4().hex}"
    spec = dataclasses.replace(load_target_spec("can_remote"), single_master=False)
    core = TargetCore(scenario, spec, (RIGHT, LEFT), (1, -1), "0.6")
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(3)]
    target = CanTarget(core, buses[0], PERIOD_S, lockstep=True)
    try:
        a, b = Master(buses[1], target, "0.6"), Master(buses[2], target, "0.6", 1000)
        a.arm()
        for k in range(200):
            a.torques(k)
            b.torques(k, 2.0)
            a.sync()
            b.sync()
        assert target.master_guard is None and target.second_master_trips == 0
        assert _states(target) == (CL, CL)
    finally:
        target.close()
        for bus in buses[1:]:
            bus.shutdown()


def test_realtime_rule_counts_receive_times() -> None:
    g = MasterGuard(PERIOD_S)
    t = 100.0
    for k in range(5000):  # one master at the control rate, with jitter and bursts
        jitter = 0.0009 if k % 10 == 0 else 0.0
        assert g.setpoint(0, ("c", k), lockstep=False, wall_s=t + k * PERIOD_S + jitter) is None
    assert not g.tripped
    reason = None
    for k in range(5000, 5600):  # a second master at the same rate
        tk = t + k * PERIOD_S
        reason = reason or g.setpoint(0, ("c", k), lockstep=False, wall_s=tk)
        reason = reason or g.setpoint(0, ("c2", k), lockstep=False, wall_s=tk + 0.0004)
    assert reason is not None and reason.startswith("setpoint_rate") and g.trips == 1
    g.reset()
    assert not g.tripped


def test_realtime_burst_after_a_stall_is_not_a_second_master() -> None:
    """A bus server stalled for 0.4 s stamps the queue (400 setpoints at 1 kHz) at once:
    over the rate for less than a window, then one master again."""
    g = MasterGuard(PERIOD_S)
    t, k = 100.0, 0
    for _ in range(3):
        for _ in range(1000):
            assert g.setpoint(0, k, lockstep=False, wall_s=t) is None
            k, t = k + 1, t + PERIOD_S
        t += 0.4
        for _ in range(400):  # the stall's queue, delivered within 4 ms
            assert g.setpoint(0, k, lockstep=False, wall_s=t) is None
            k, t = k + 1, t + 0.00001
    assert not g.tripped


def test_guard_window_allows_the_expected_count_only() -> None:
    g = MasterGuard(PERIOD_S)
    for k in range(3 * WINDOW_PERIODS):
        assert g.setpoint(1, k, lockstep=True, wall_s=0.0) is None
        g.sync(k)
    assert g.repeats == 0
    for _ in range(10):  # the same value again and again is a duplicated frame, not counted
        assert g.setpoint(1, -1, lockstep=True, wall_s=0.0) is None
        assert g.setpoint(1, -1, lockstep=True, wall_s=0.0) is None
    assert g.repeats >= 10 and not g.tripped


def test_serial_interleaved_writers_disarm_until_sc(scenario: PlantScenario) -> None:
    """Two processes with the pty open: whole lines interleave; the same rule applies."""
    core = TargetCore(scenario, TargetSpec(control_mode="torque"), (0, 1), (1, -1), "0.6")
    target = SerialTarget(core, None, PERIOD_S, lockstep=True)
    try:
        def send(text: str) -> None:
            target.feed(ascii_codec.frame_line(text))

        send("w axis0.requested_state 8")
        send("w axis1.requested_state 8")
        for k in range(200):
            send(f"c 0 {0.1 + 0.001 * (k % 50):g}")
            send(f"c 1 {-0.1 - 0.001 * (k % 50):g}")
            send(f"y {k}")
        assert _states(target) == (CL, CL)
        for k in range(200, 230):
            send(f"c 0 {0.1 + 0.001 * (k % 50):g}")
            send(f"c 0 {-0.5 - 0.001 * (k % 50):g}")  # the other writer's line
            send(f"y {k}")
        assert target.second_master_trips == 1
        assert _states(target) == (IDLE, IDLE)
        assert all(ax.errors & AxisError.SYSTEM_LEVEL for ax in core.axes)
        send("sc")
        send("w axis0.requested_state 8")
        send("w axis1.requested_state 8")
        send("c 0 0.1")
        send("y 230")
        assert _states(target) == (CL, CL)
        assert target.stats()["second_master_trips"] == 1
    finally:
        target.close()


def test_setpoints_before_the_first_sync_do_not_count_against_lockstep() -> None:
    """The README recipe: a daemon arms (setpoints on the target's real-time clock), then
    goes lockstep; the marks on wall time must not stay in the lockstep window."""
    from sim_target.frontends.master_guard import MasterGuard

    g = MasterGuard(0.002)
    for i in range(8):  # arming: a few different setpoints, wall time ~ 1e4 s
        assert g.setpoint(0, ("torque", 0.01 * i), lockstep=False, wall_s=1e4 + 0.002 * i) is None
    for k in range(300):  # then exactly one setpoint per SYNC period
        assert g.setpoint(0, ("torque", 0.5 + 1e-3 * k), lockstep=True, wall_s=0.0) is None
        assert g.sync(k) is None
    assert not g.tripped
