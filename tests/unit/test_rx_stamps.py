"""Receive-time stamps, one source per node and the electrical bounds, deterministically.

:class:`ScriptedDrives` is an :class:`~hal.odrive.backend_base.OdriveDrives` whose transport
is a list of messages, each with the receive time on a bus clock the test moves by hand;
the loop clock is a number the test passes to ``poll``. No thread, no wall clock: every
figure here is exact.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from firmware_py.core.config import ConfigError, build
from firmware_py.daemon.safety import (
    FaultKind,
    LoopFigures,
    SafetyConfig,
    SafetyState,
    SafetySupervisor,
)
from hal.interface import DriveSet
from hal.odrive.backend_base import RX_FUTURE_TOLERANCE_S, OdriveDrives, electrical_every

P = 0.002  # 500 Hz
#: The bus clock (python-can: time.time()) is this far from the loop clock (monotonic).
BUS_OFFSET = 1.7e9


class ScriptedDrives(OdriveDrives):
    """Messages ``(kind, wheel, values, rx_s)`` queued by the test, delivered by _rx_once."""

    def __init__(self, *, lockstep: bool = False, **kw: float) -> None:
        super().__init__((0, 1), (1, -1), period_s=P, lockstep=lockstep,
                         heartbeat_period_s=0.1, **kw)  # type: ignore[arg-type]
        self.bus_now = BUS_OFFSET
        self.queue: list[tuple[str, int, tuple[float, ...], float | None]] = []
        self.sent: list[tuple[str, int]] = []

    def _bus_clock(self) -> float:
        return self.bus_now

    def _rx_once(self, timeout_s: float) -> bool:
        if not self.queue:
            return False
        kind, i, v, rx = self.queue.pop(0)
        if kind == "hb":
            self._on_heartbeat(i, int(v[0]), int(v[1]), rx)
        elif kind == "fb":
            self._on_encoder(i, v[0], v[1], rx)
        else:
            self._on_electrical(i, bus_voltage_v=v[0], iq_measured_a=v[1], rx_s=rx)
        return True

    def _request_electrical(self) -> None:
        self.sent += [("electrical", 0), ("electrical", 1)]

    def _tx_controller_mode(self, i: int, control_mode: int, input_mode: int) -> None: ...
    def _tx_clear_errors(self, i: int) -> None: ...
    def _tx_state(self, i: int, state: int) -> None: ...
    def _tx_limits(self, i: int, vel_limit_turns_s: float, current_limit_a: float) -> None: ...
    def _tx_estop(self, i: int) -> None: ...
    def _tx_sync(self, seq: int) -> None: ...
    def _close_transport(self) -> None: ...

    def _tx_torque(self, i: int, torque_nm: float) -> None:
        self.sent.append(("torque", i))

    def push(self, kind: str, i: int, *values: float, at: float | None) -> None:
        """A message received at loop time ``at`` (mapped onto the bus clock)."""
        self.queue.append((kind, i, values, None if at is None else at + BUS_OFFSET))


def running(cfg: SafetyConfig | None = None, t_s: float = 0.0, **kw: float) -> SafetySupervisor:
    sup = SafetySupervisor(cfg, **kw)
    sup.begin_connect(t_s)
    sup.connected(t_s)
    sup.armed(t_s, 0)
    return sup


def fresh_cycle(d: ScriptedDrives, t: float) -> None:
    """Both wheels: a closed-loop heartbeat (every 0.1 s) and an estimate, received at t."""
    for i in (0, 1):
        if round(t / P) % 50 == 0:
            d.push("hb", i, 0, 8, at=t)
        d.push("fb", i, 0.0, 0.0, at=t)


# --------------------------------------------------------------------------- receive time


def test_a_host_stall_makes_feedback_as_old_as_it_is() -> None:
    """Frames arrived early, then nothing, and the host polled 300 ms late: the stamps are
    the receive times, so the feedback is 0.3 s old and the supervisor faults on it; with
    poll-time stamps (lockstep) the same frames would look fresh."""
    d = ScriptedDrives()
    sup = running()
    loop = LoopFigures(P, realtime=False)
    t = 0.0
    for k in range(20):  # normal cycles: received 0.5 ms before each poll
        t = k * P
        fresh_cycle(d, t - 0.0005)
        d.bus_now = t + BUS_OFFSET
        d.poll(t)
        assert sup.screen_feedback(t, d.state) and sup.check(t, d.state, (), loop)
    arrived = t + 0.0005
    d.push("fb", 0, 0.0, 0.0, at=arrived)
    d.push("fb", 1, 0.0, 0.0, at=arrived)
    stall = arrived + 0.3
    d.bus_now = stall + BUS_OFFSET
    d.poll(stall)
    # (the bus clock has float64 resolution near 1.7e9 s: 0.24 us)
    assert [fb.stamp_s for fb in d.state.feedback] == [pytest.approx(arrived, abs=1e-6)] * 2
    assert d.state.feedback[0].age_s(stall) == pytest.approx(0.3, abs=1e-6)
    sup.screen_feedback(stall, d.state)
    assert not sup.check(stall, d.state, (), loop)
    f = next(f for f in sup.faults if f.kind is FaultKind.FEEDBACK_STALE)
    assert f.figures["age_s"] == pytest.approx(0.3, abs=1e-6)
    # the same frames in lockstep: stamped at the poll, fresh
    ls = ScriptedDrives(lockstep=True)
    ls.push("fb", 0, 0.0, 0.0, at=arrived)
    ls.poll(stall)
    assert ls.state.feedback[0].stamp_s == stall


def test_the_offset_follows_the_loop_clock_whatever_its_origin() -> None:
    for origin in (0.0, 12345.678):
        d = ScriptedDrives()
        d.push("fb", 0, 1.0, 0.0, at=origin - 0.004)
        d.bus_now = BUS_OFFSET + origin
        d.poll(origin)
        assert d.state.feedback[0].stamp_s == pytest.approx(origin - 0.004, abs=1e-6)


@pytest.mark.parametrize("rx", [math.inf, math.nan, -math.inf, 1.0, 0.0,
                                BUS_OFFSET + 10.0, BUS_OFFSET - 61.0])
def test_an_absurd_or_future_receive_time_is_never_fresh(rx: float) -> None:
    """Non-finite, 1970, in the future or older than a minute: dropped, counted, never
    fresh; a heartbeat's error bits still latch."""
    d = ScriptedDrives()
    d.queue += [("fb", 0, (5.0, 0.0), rx), ("hb", 1, (0x800, 8), rx)]
    d.bus_now = BUS_OFFSET
    d.poll(0.0)
    st = d.state.stats
    assert (st.bad_stamps, st.dropped, st.received) == (2, 2, 0)
    fb = d.state.feedback[0]
    assert (fb.pos_turns, fb.stamp_s, fb.seq) == (0.0, -math.inf, 0)
    hb = d.state.status[1]
    assert hb.stamp_s == -math.inf and hb.latched_error == 0x800
    sup = running(t_s=0.0)
    assert not sup.check(0.1, d.state, (), LoopFigures(P, realtime=False))
    kinds = {f.kind for f in sup.faults}
    assert FaultKind.FEEDBACK_STALE in kinds and FaultKind.DRIVE_ERROR in kinds


def test_slightly_late_clocks_are_clamped_to_the_poll_and_stamps_never_go_back() -> None:
    d = ScriptedDrives()
    d.bus_now = BUS_OFFSET + 1.0
    d.queue.append(("fb", 0, (1.0, 0.0), BUS_OFFSET + 1.0 + 0.5 * RX_FUTURE_TOLERANCE_S))
    d.poll(1.0)
    assert d.state.feedback[0].stamp_s == 1.0 and d.state.stats.bad_stamps == 0
    d.push("fb", 0, 1.0, 0.0, at=0.9)  # older than the previous one: clamped, still new
    d.bus_now = BUS_OFFSET + 1.002
    d.poll(1.002)
    fb = d.state.feedback[0]
    assert fb.stamp_s == 1.0 and fb.seq == 2


def test_a_transport_without_receive_times_stamps_at_the_poll() -> None:
    d = ScriptedDrives()
    d.push("fb", 0, 1.0, 0.0, at=None)
    d.poll(3.0)
    assert d.state.feedback[0].stamp_s == 3.0
    off = ScriptedDrives(rx_timestamps=False)  # type: ignore[arg-type]
    off.push("fb", 0, 1.0, 0.0, at=2.0)
    off.poll(3.0)
    assert off.state.feedback[0].stamp_s == 3.0


# --------------------------------------------------------------------------- one source


def test_contradicting_frames_in_one_cycle_are_counted() -> None:
    d = ScriptedDrives()
    d.push("hb", 0, 0, 8, at=0.0)
    d.push("hb", 0, 0, 8, at=0.0)          # a duplicate: no contradiction
    d.push("hb", 1, 0, 8, at=0.0)
    d.push("hb", 1, 0x800, 1, at=0.0005)  # another state and error 0.5 ms later
    d.push("fb", 0, 1.0, 2.0, at=0.0)
    d.push("fb", 0, 1.0 + 2.0 * 0.004, 2.0, at=0.0)  # what 2 turns/s explain
    d.push("fb", 1, -1.0, 0.0, at=0.0)
    d.push("fb", 1, 3.0, 0.0, at=0.0)     # -1 turn then 3: no speed explains it
    d.poll(0.001)
    s = d.state
    assert [st.conflicts for st in s.status] == [0, 1]
    assert [fb.conflicts for fb in s.feedback] == [0, 1]
    assert s.stats.conflicts == 2 and s.stats.malformed == 0
    assert s.status[1].latched_error == 0x800
    # one heartbeat per cycle, however different, is no contradiction
    d.push("hb", 0, 0x800, 1, at=0.001)
    d.poll(0.002)
    assert s.status[0].conflicts == 0


def test_connect_and_arm_state_changes_are_not_contradictions() -> None:
    d = ScriptedDrives()
    for i in (0, 1):
        d.push("hb", i, 0, 1, at=None)
        d.push("hb", i, 0, 8, at=None)
    d.connect(0.0)  # outside a cycle
    assert d.state.status[0].conflicts == 0 and d.state.status[0].axis_state == 8


def test_a_second_source_faults_with_zero_torque_and_no_odometry() -> None:
    d = ScriptedDrives()
    sup = running()
    loop = LoopFigures(P, realtime=False)
    fresh_cycle(d, 0.0)
    d.poll(0.0)
    assert sup.screen_feedback(0.0, d.state) and sup.check(0.0, d.state, (), loop)
    for i in (0, 1):
        d.push("fb", i, 0.0, 0.0, at=None)
    d.push("fb", 0, 0.3, 0.0, at=None)  # a spoofed estimate in the same cycle
    d.poll(P)
    assert not sup.screen_feedback(P, d.state)  # the odometry skips this cycle
    assert not sup.check(P, d.state, (), loop)
    assert sup.gate(1.0, 1.0) == (0.0, 0.0) and sup.idle_pending
    f = sup.last_fault
    assert f is not None and f.kind is FaultKind.SECOND_SOURCE and f.wheel == 0
    assert f.figures["feedback_conflicts"] == 1 and sup.fault_count == 1


def test_frames_faster_than_the_drive_sends_them_fault() -> None:
    """Heartbeats every 0.1 s are fine; a second sender doubling them is caught within a
    few heartbeat periods; a late cycle that finds a queue of them is not a fault."""
    def run(extra: int, stall_at: int | None = None) -> tuple[SafetySupervisor, float]:
        d = ScriptedDrives()
        sup = running()
        loop = LoopFigures(P, realtime=False)
        for i in (0, 1):
            d.push("hb", i, 0, 8, at=0.0)
        for k in range(1, 2001):
            t = k * P
            if stall_at is not None and stall_at - 100 < k < stall_at:
                continue  # the host stalls 200 ms: no poll; the frames queue up
            if k == stall_at:
                for j in range(1, 100):
                    fresh_cycle(d, t - 0.2 + j * P)
            fresh_cycle(d, t)
            if k % 50 == 0:
                for _ in range(extra):
                    d.push("hb", 1, 0, 8, at=t)
            d.bus_now = t + BUS_OFFSET
            d.poll(t)
            sup.screen_feedback(t, d.state)
            if not sup.check(t, d.state, (), loop):
                return sup, t
        return sup, math.nan

    sup, t = run(0)
    assert math.isnan(t) and sup.fault_count == 0
    sup, t = run(0, stall_at=500)
    assert math.isnan(t) and sup.fault_count == 0
    sup, t = run(1)
    f = sup.last_fault
    assert f is not None and f.kind is FaultKind.SECOND_SOURCE and f.wheel == 1
    assert "heartbeats arrive faster" in f.message
    # 0.5 heartbeats too many a period; 4 early + 50 % of 0.5 s (2.5) allowed
    assert 0.5 < t <= 1.5


# --------------------------------------------------------------------------- electrical


def test_electrical_poll_rides_on_the_command_path_at_a_low_rate() -> None:
    d = ScriptedDrives(electrical_poll_s=0.1)
    assert d.electrical_every == 50 == electrical_every(0.1, P)
    assert electrical_every(0.0, P) == 0 and electrical_every(1e-9, P) == 2
    for _ in range(100):
        d.send_torques(0.0, 0.0)
    assert d.sent.count(("electrical", 0)) == 2
    d.poll(0.0)  # polling never asks
    assert d.sent.count(("electrical", 0)) == 2


@pytest.mark.parametrize("volts, iq, bad", [
    (24.0, 10.0, ""), (24.0, -97.0, ""), (7.9, 0.0, "bus voltage 7.9 V"),
    (60.5, 0.0, "bus voltage 60.5 V"), (24.0, 99.0, "Iq measured 99 A"),
    (24.0, -1e30, "Iq measured"), (math.inf, 0.0, "bus voltage inf"),
    (24.0, math.inf, "Iq measured inf")])
def test_electrical_bounds(volts: float, iq: float, bad: str) -> None:
    """Torque limit 2 Nm, torque constant 8.27/270: |Iq| <= 1.5 x 65.3 A = 97.9 A."""
    d = ScriptedDrives()
    sup = running(torque_limit_nm=2.0)
    assert sup.current_limit_a == pytest.approx(1.5 * 2.0 * 270.0 / 8.27)
    loop = LoopFigures(P, realtime=False)
    fresh_cycle(d, 0.0)
    d.push("el", 0, volts, iq, at=0.0)
    d.poll(0.0)
    ok = sup.screen_feedback(0.0, d.state)
    allowed = sup.check(0.0, d.state, (), loop)
    assert ok == allowed == (not bad)
    if bad:
        f = sup.last_fault
        assert f is not None and f.kind is FaultKind.FEEDBACK_IMPLAUSIBLE and f.wheel == 0
        assert bad in f.message and sup.state is SafetyState.FAULT
        assert not sup.odometry_hold  # the encoders are not in doubt


def test_an_old_electrical_reading_is_checked_once() -> None:
    s = DriveSet()
    sup = running(torque_limit_nm=2.0)
    s.electrical[0].bus_voltage_v, s.electrical[0].seq = 24.0, 1
    assert sup.screen_feedback(0.0, s)
    s.electrical[0].bus_voltage_v = 99.0  # changed without a new reading: not looked at
    assert sup.screen_feedback(0.001, s)


def test_new_safety_keys_have_ranges_and_clean_errors() -> None:
    with pytest.raises(ConfigError, match=r"f\.yaml: safety\.bus_voltage_min_v: 50 is not "
                                          r"below bus_voltage_max_v \(40\)"):
        build(SafetyConfig, {"bus_voltage_min_v": 50.0, "bus_voltage_max_v": 40.0}, "f.yaml",
              "safety")
    for key, value in (("current_margin", 0.5), ("frame_rate_burst", 0),
                       ("torque_constant_nm_per_a", 0.0), ("bus_voltage_max_v", 1e9),
                       ("frame_rate_margin", -1.0)):
        with pytest.raises(ConfigError, match=rf"f\.yaml: safety\.{key}: .*allowed"):
            build(SafetyConfig, {key: value}, "f.yaml", "safety")
    cfg = build(SafetyConfig, {"current_margin": 2.0}, "f.yaml", "safety")
    assert cfg == replace(SafetyConfig(), current_margin=2.0)


def test_new_bus_keys_have_ranges_and_clean_errors(tmp_path: Path) -> None:
    from hal.bus_config import load_bus

    for text, key in (("heartbeat_period_s: 20\n", "heartbeat_period_s"),
                      ("electrical_poll_s: -1\n", "electrical_poll_s"),
                      ("encoder_period_s: 1e400\n", "encoder_period_s"),
                      ("can:\n  rx_timestamps: kernel\n", "can.rx_timestamps")):
        f = tmp_path / "bus.yaml"
        f.write_text("transport: can\n" + text)
        with pytest.raises(ConfigError, match=rf"bus\.yaml: {key}: .*(allowed|finite)"):
            load_bus(str(f))
