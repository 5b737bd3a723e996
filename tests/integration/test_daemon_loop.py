"""ControlDaemon on InProcessDrives (a real plant) and SimClock, plus the daemon config, the
real-time helpers and one run of the daemon as a real child process."""

from __future__ import annotations

import gc
import json
import math
import os
import select
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from firmware_py.core.config import ConfigError
from firmware_py.daemon.clock import SimClock
from firmware_py.daemon.command_socket import (
    DisarmRequest,
    FollowRequest,
    GotoRequest,
    RearmRequest,
    RequestError,
    StatusRequest,
    StopRequest,
    send_request,
)
from firmware_py.daemon.daemon_config import DaemonConfig, load_daemon_config
from firmware_py.daemon.loop import ControlDaemon, read_run_log, resolve_for_daemon
from firmware_py.daemon.monitor import fetch_snapshot
from firmware_py.daemon.realtime import GcInSlack, apply_realtime, set_affinity
from firmware_py.daemon.safety import FaultKind, SafetyConfig, SafetyState
from firmware_py.daemon.telemetry import encode_line
from firmware_py.persistence import weights_file
from firmware_py.persistence.checkpoint_store import CheckpointStore
from firmware_py.sim.runner import make_inprocess
from firmware_py.sim.scenario import load_sim_scenario
from hal.inprocess import InProcessDrives
from hal.odrive.firmware import AxisState
from sim_target.physics.plant import Plant

REPO = Path(__file__).resolve().parents[2]
RATE = 500.0
P = 1.0 / RATE


class RecordingDrives(InProcessDrives):
    """InProcessDrives that records every write and IDLE request, with the cycle number."""

    def __init__(self, plant: Plant, period_s: float) -> None:
        super().__init__(plant, period_s)
        self.events: list[tuple[str, int, float, float]] = []
        self.cycle = 0
        self.on_send: Any = None
        #: The drives stop answering (no heartbeat, no feedback) while set.
        self.hb_stale = False
        #: Added to both encoder positions, turns (a discontinuity).
        self.pos_offset = 0.0

    def poll(self, now_s: float) -> None:
        if self.hb_stale:
            return
        super().poll(now_s)
        for fb in self.state.feedback:
            fb.pos_turns += self.pos_offset

    def torques(self) -> list[tuple[float, float]]:
        return [(e[2], e[3]) for e in self.events if e[0] == "send"]

    def sync(self, seq: int) -> None:
        super().sync(seq)
        self.cycle = seq + 1

    def send_torques(self, tau_r_nm: float, tau_l_nm: float) -> None:
        self.events.append(("send", self.cycle, tau_r_nm, tau_l_nm))
        if self.on_send is not None:
            self.on_send()
        super().send_torques(tau_r_nm, tau_l_nm)

    def disarm(self) -> None:
        self.events.append(("disarm", self.cycle, 0.0, 0.0))
        super().disarm()


def make_cfg(tmp: Path, **kw: Any) -> DaemonConfig:
    base: dict[str, Any] = dict(scenario="sinusoid_push", transport="inprocess", bus="",
                                rate_hz=RATE, weights_dir=str(tmp / "weights"),
                                checkpoint_interval_s=0.0,
                                command_socket=str(tmp / "c.sock"),
                                telemetry_socket=str(tmp / "t.sock"),
                                connect_wait_s=0.0)  # one attempt (the waiting: SIL tests)
    base.update(kw)
    return DaemonConfig(**base)


def make_daemon(cfg: DaemonConfig, clock: SimClock | None = None, sockets: bool = False,
                lockstep: bool = True, **kw: Any) -> tuple[ControlDaemon, RecordingDrives, Plant]:
    """In lockstep the plant advances per sync; ``lockstep=False`` runs the daemon as in real
    time (on the given clock), the plant then standing still."""
    res = resolve_for_daemon(cfg, load_sim_scenario(cfg.scenario))
    plant, _ = make_inprocess(res)
    drives = RecordingDrives(plant, res.period_s)
    daemon = ControlDaemon(cfg, drives, res, clock or SimClock(), lockstep=lockstep,
                           sockets=sockets, truth=lambda: plant.pose, **kw)
    return daemon, drives, plant


def run_cycles(d: ControlDaemon, n: int) -> None:
    for _ in range(n):
        d.cycle()


# --------------------------------------------------------------------------- tracking


def test_tracks_a_scenario_in_running_state(tmp_path: Path) -> None:
    d, drives, plant = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    assert d.supervisor.state is SafetyState.INIT
    assert d.start()
    assert d.supervisor.state is SafetyState.RUNNING
    assert [t[2] for t in d.supervisor.transitions] == ["CONNECTING", "ARMING", "RUNNING"]
    run_cycles(d, int(4.0 * RATE))  # 4 simulated seconds
    assert d.supervisor.state is SafetyState.RUNNING
    snap = d.snapshot()
    assert snap["state"] == "RUNNING"
    assert snap["errors"]["pos_m"] < 0.01
    assert max(snap["rms_err_m"]["trend"]) < 0.01
    assert snap["loop"]["overruns"] == 0
    assert snap["loop"]["cycles"] == int(4.0 * RATE)
    assert snap["loop"]["measured_rate_hz"] == pytest.approx(RATE)
    # odometry agrees with the plant's true pose, and the plant really moved
    x, y, _ = plant.pose
    assert abs(snap["pose"]["x_m"] - x) < 0.01 and abs(snap["pose"]["y_m"] - y) < 0.01
    assert x > 0.7
    assert snap["rbf"]["update_count"] == int(4.0 * RATE)
    json.loads(encode_line(snap))  # valid JSON as published (no NaN)
    # one write per cycle (the arm sequence writes one more 0 Nm first), non-zero torque
    # while running
    sends = [e for e in drives.events if e[0] == "send"]
    assert len(sends) >= int(4.0 * RATE)
    running = sends[-int(4.0 * RATE):]
    assert sum(abs(e[2]) + abs(e[3]) > 0.0 for e in running) >= 0.99 * len(running)
    d.shutdown()


def test_deterministic_on_simclock(tmp_path: Path) -> None:
    runs = []
    for i in range(2):
        d, drives, plant = make_daemon(make_cfg(tmp_path / str(i)), checkpoint_thread=False)
        d.start()
        run_cycles(d, 300)
        runs.append((plant.pose, d.stack.rbf.weights.copy()))  # type: ignore[union-attr]
        d.shutdown()
    assert runs[0][0] == runs[1][0]
    assert np.array_equal(runs[0][1], runs[1][1])


def test_free_running_hands_the_measured_period_to_the_controller(tmp_path: Path) -> None:
    """Not lockstep: poll() only, the plant follows the clock, dt is the measured period."""

    class FreeRunning(InProcessDrives):
        last = 0.0

        def poll(self, now_s: float) -> None:
            if now_s > self.last:
                self.plant.step(self._tau[0], self._tau[1], now_s - self.last)
                self.last = now_s
            super().poll(now_s)

        def sync(self, seq: int) -> None:
            raise AssertionError("sync must not be called when not lockstep")

    clock = SimClock()
    cfg = make_cfg(tmp_path)
    res = resolve_for_daemon(cfg, load_sim_scenario(cfg.scenario))
    plant, _ = make_inprocess(res)
    d = ControlDaemon(cfg, FreeRunning(plant, res.period_s), res, clock, lockstep=False,
                      sockets=False, checkpoint_thread=False)
    dts: list[float] = []
    act = d.control.act

    def spy(dt_s: float, *a: Any) -> Any:
        dts.append(dt_s)
        return act(dt_s, *a)

    d.control.act = spy  # type: ignore[method-assign]
    d.start()
    run_cycles(d, 100)
    clock.inject_delay(2.5 * P)  # one slow cycle: two deadlines skipped
    run_cycles(d, 100)
    assert d.sched.stats.overruns == 1
    assert dts[0] == P and all(dt == pytest.approx(P) for dt in dts[1:100])
    assert dts[100] == pytest.approx(3 * P)  # the measured period, not the nominal one
    assert d.supervisor.state is SafetyState.RUNNING
    assert d.snapshot()["errors"]["pos_m"] < 0.01
    d.shutdown()


# --------------------------------------------------------------------------- faults


def test_drive_error_zero_torque_within_one_cycle_then_idle(tmp_path: Path) -> None:
    d, drives, plant = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 500)
    before = [e for e in drives.events if e[0] == "send"][-1]
    assert before[2] != 0.0 or before[3] != 0.0
    k = drives.cycle
    drives.state.status[1].axis_error = 0x800  # watchdog expired, in the left heartbeat
    d.cycle()
    this_cycle = [e for e in drives.events if e[1] == k]
    # the write of this very cycle is zero torque, then IDLE is requested
    assert [e[0] for e in this_cycle] == ["send", "disarm"]
    assert this_cycle[0][2:] == (0.0, 0.0)
    assert all(st.axis_state == AxisState.IDLE for st in drives.state.status)
    assert d.supervisor.state is SafetyState.SAFE_STOP
    fault = d.supervisor.last_fault
    assert fault is not None and fault.kind is FaultKind.DRIVE_ERROR and fault.wheel == 1
    # the loop keeps writing zero torque (watchdog path) and stays stopped
    run_cycles(d, 10)
    later = [e for e in drives.events if e[0] == "send" and e[1] > k]
    assert len(later) == 10 and all(e[2:] == (0.0, 0.0) for e in later)
    assert d.snapshot()["faults"]["last"]["kind"] == "drive_error"
    d.shutdown()


def test_rearm_recovery_after_a_cleared_error(tmp_path: Path) -> None:
    safety = SafetyConfig(recovery="rearm", rearm_delay_s=0.1, max_rearms=1)
    d, drives, _ = make_daemon(make_cfg(tmp_path, safety=safety), checkpoint_thread=False)
    d.start()
    run_cycles(d, 100)
    drives.state.status[0].axis_error = 0x1
    d.cycle()
    assert d.supervisor.state is SafetyState.FAULT
    drives.state.status[0].axis_error = 0  # the drive's error was cleared
    run_cycles(d, int(0.1 * RATE) + 2)
    assert d.supervisor.state is SafetyState.RUNNING
    assert d.supervisor.rearms == 1
    assert all(st.axis_state == AxisState.CLOSED_LOOP_CONTROL for st in drives.state.status)
    run_cycles(d, 50)
    assert drives.events[-1][0] == "send" and drives.events[-1][2] != 0.0
    d.shutdown()


#: Real time on a standing plant: no frozen-feedback check (the wheels cannot move).
RT_SAFETY = {"feedback_frozen_count": 0}


def test_overruns_counted_then_fault_when_consecutive(tmp_path: Path) -> None:
    clock = SimClock()
    cfg = make_cfg(tmp_path, safety=SafetyConfig(max_consecutive_overruns=3, **RT_SAFETY))
    d, drives, _ = make_daemon(cfg, clock, lockstep=False, checkpoint_thread=False)
    d.start()
    run_cycles(d, 100)
    clock.inject_delay(0.0105)  # one slow cycle: 5 deadlines missed
    run_cycles(d, 100)
    st = d.sched.stats
    assert st.overruns == 1 and st.missed == 5
    assert d.supervisor.state is SafetyState.RUNNING
    # from now on every write takes 1.5 periods: overruns in a row -> fault
    drives.on_send = lambda: clock.advance(1.5 * P)
    run_cycles(d, 6)
    assert d.supervisor.state is SafetyState.SAFE_STOP
    assert d.supervisor.last_fault is not None
    assert d.supervisor.last_fault.kind is FaultKind.OVERRUNS
    d.shutdown()


def test_lockstep_late_cycles_are_reported_not_faults(tmp_path: Path) -> None:
    """The plant waits for the SYNC: a late wall-clock cycle harms nothing in lockstep."""
    clock = SimClock()
    cfg = make_cfg(tmp_path, safety=SafetyConfig(max_consecutive_overruns=3))
    d, drives, _ = make_daemon(cfg, clock, checkpoint_thread=False)
    d.start()
    run_cycles(d, 50)
    clock.inject_delay(0.5)  # a 0.5 s stall: 250 deadlines
    drives.on_send = lambda: clock.advance(1.5 * P)
    run_cycles(d, 20)
    assert d.supervisor.state is SafetyState.RUNNING
    assert d.sched.stats.consecutive_overruns >= 19
    assert d.late_lockstep_cycles >= 20 and d.snapshot()["late_lockstep_cycles"] >= 20
    d.shutdown()


@pytest.mark.parametrize("stall_s, missed_limit, figure",
                         [(0.2, 25, "missed"), (0.06, 0, "period_s")])
def test_one_long_stall_faults_in_real_time(tmp_path: Path, stall_s: float, missed_limit: int,
                                             figure: str) -> None:
    """One stall counts as one overrun; the deadlines it missed and the period it made are
    limits of their own (25 deadlines, 50 ms here)."""
    clock = SimClock()
    cfg = make_cfg(tmp_path, safety=SafetyConfig(max_missed_deadlines=missed_limit,
                                                 max_period_s=0.05,
                                                 max_consecutive_overruns=100, **RT_SAFETY))
    d, _, _ = make_daemon(cfg, clock, lockstep=False, checkpoint_thread=False)
    d.start()
    run_cycles(d, 50)
    clock.inject_delay(stall_s)
    run_cycles(d, 2)
    f = d.supervisor.last_fault
    assert f is not None and f.kind is FaultKind.OVERRUNS and figure in f.figures
    assert drives_torque_zero_after_fault(d)
    d.shutdown()


def drives_torque_zero_after_fault(d: ControlDaemon) -> bool:
    return d.tau == (0.0, 0.0) and d.supervisor.state is SafetyState.SAFE_STOP


def test_nonfinite_feedback_faults(tmp_path: Path) -> None:
    d, drives, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 10)
    original = drives.poll

    def bad_poll(now_s: float) -> None:
        original(now_s)
        drives.state.feedback[0].vel_turns_s = float("nan")

    drives.poll = bad_poll  # type: ignore[method-assign]
    k = drives.cycle
    d.cycle()
    assert d.supervisor.last_fault is not None
    assert d.supervisor.last_fault.kind is FaultKind.NONFINITE_STATE
    assert [e[0] for e in drives.events if e[1] == k] == ["send", "disarm"]
    assert [e for e in drives.events if e[1] == k][0][2:] == (0.0, 0.0)
    d.shutdown()


def test_transport_error_on_write_faults_and_idles(tmp_path: Path) -> None:
    from hal.errors import BusError

    d, drives, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 10)
    calls = {"n": 0}

    def failing() -> None:
        calls["n"] += 1
        if calls["n"] == 1:
            raise BusError("bus off")

    drives.on_send = failing
    k = drives.cycle
    d.cycle()
    assert d.supervisor.last_fault is not None
    assert d.supervisor.last_fault.kind is FaultKind.BUS_ERROR
    # the failed write is retried as zero torque, then IDLE
    assert [e[0] for e in drives.events if e[1] == k] == ["send", "send", "disarm"]
    assert [e for e in drives.events if e[1] == k][1][2:] == (0.0, 0.0)
    assert d.supervisor.state is SafetyState.SAFE_STOP
    d.shutdown()


def test_lockstep_feedback_timeout_faults(tmp_path: Path) -> None:
    d, drives, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 10)
    drives.wait_feedback = lambda now_s, seq, timeout_s: False  # type: ignore[method-assign]
    d.cycle()
    assert d.supervisor.last_fault is not None
    assert d.supervisor.last_fault.kind is FaultKind.FEEDBACK_STALE
    assert drives.events[-1][0] == "disarm"
    n = d.supervisor.fault_count
    run_cycles(d, 20)  # no fault flood once stopped
    assert d.supervisor.fault_count == n and d.io_errors == 21
    d.shutdown()


# --------------------------------------------------------------------------- checkpoints


def test_checkpoint_and_warm_start_loads_exactly_those_weights(tmp_path: Path) -> None:
    cfg = make_cfg(tmp_path, checkpoint_interval_s=0.5, keep_generations=3)
    d1, _, _ = make_daemon(cfg, checkpoint_thread=False)  # deterministic
    d1.start()
    assert d1.stack.rbf is not None and d1.stack.rbf.load_gain_estimate(1.25, 0.9)
    run_cycles(d1, int(2.0 * RATE))
    d1.request_stop("test")
    while not d1.done:
        d1.cycle()
    d1.shutdown()
    w1 = d1.stack.rbf.weights.copy()  # type: ignore[union-attr]
    n1 = d1.stack.rbf.update_count  # type: ignore[union-attr]
    assert n1 == int(2.0 * RATE)
    assert d1.checkpoints_written == 4  # at 0.5, 1.0, 1.5 s and the final one
    store = CheckpointStore(cfg.weights_path())
    gens = store.generations()
    assert len(gens) == 3  # pruned to keep_generations
    newest = gens[-1][1]
    assert d1.last_checkpoint == newest

    d2, _, _ = make_daemon(cfg, checkpoint_thread=False)
    d2.start()
    assert d2.warm_start_from == newest.name
    assert np.array_equal(d2.stack.rbf.weights, w1)  # type: ignore[union-attr]
    assert d2.stack.rbf.update_count == n1  # type: ignore[union-attr]
    # rho_hat (the input-gain estimate) is kept with the weights, bit for bit
    rho1 = d1.stack.rbf.gain_estimate  # type: ignore[union-attr]
    assert rho1 != (1.0, 1.0)
    assert d2.stack.rbf.gain_estimate == rho1  # type: ignore[union-attr]
    assert weights_file.gain_estimate_of(weights_file.load(newest)) == rho1
    assert d2.snapshot()["checkpoint"]["warm_start_from"] == newest.name
    d2.shutdown()


def test_periodic_checkpoints_in_the_worker_thread(tmp_path: Path) -> None:
    cfg = make_cfg(tmp_path, checkpoint_interval_s=0.2)
    d, _, _ = make_daemon(cfg)  # checkpoint_thread=True: fsync off the loop
    d.start()
    run_cycles(d, int(1.0 * RATE))
    d.checkpoints.writer.drain()
    periodic = d.checkpoints_written
    assert periodic >= 1
    skipped = d.checkpoints.writer.skipped
    assert periodic + skipped == 4  # one submitted every 0.2 s, skipped when busy
    d.shutdown()  # the final save waits for the worker, then runs in this thread
    assert d.checkpoints_written == periodic + 1
    assert not any(t.name == "rbfbot-checkpoint" for t in threading.enumerate())


def test_cold_start_when_the_network_changed(tmp_path: Path, caplog: Any) -> None:
    cfg = make_cfg(tmp_path)
    d1, _, _ = make_daemon(cfg, checkpoint_thread=False)
    d1.start()
    run_cycles(d1, 50)
    d1.shutdown()
    other = replace(cfg, rate_hz=250.0)  # the fingerprint includes the rate
    d2, _, _ = make_daemon(other, checkpoint_thread=False)
    with caplog.at_level("WARNING"):
        d2.start()
    assert d2.warm_start_from is None
    assert "cold start" in caplog.text
    assert np.all(d2.stack.rbf.weights == 0.0)  # type: ignore[union-attr]
    d2.shutdown()


def test_request_stop_zero_torque_idle_checkpoint_exit_0(tmp_path: Path) -> None:
    d, drives, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 200)
    assert d.checkpoints_written == 0
    d.request_stop("SIGTERM")  # what the signal handler calls
    k = drives.cycle
    n = 0
    while not d.done:
        d.cycle()
        n += 1
    assert n == 1  # stopped within one cycle
    last = [e for e in drives.events if e[1] == k]
    assert [e[0] for e in last] == ["send", "disarm"] and last[0][2:] == (0.0, 0.0)
    assert d.supervisor.state is SafetyState.SAFE_STOP
    d.shutdown()
    assert d.exit_code == 0
    assert d.checkpoints_written == 1
    assert d.last_checkpoint is not None and d.last_checkpoint.exists()


def test_second_stop_request_exits_at_once_with_torque_zeroed(tmp_path: Path) -> None:
    exits: list[int] = []
    d, drives, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False,
                               exit_hook=exits.append)
    d.start()
    run_cycles(d, 20)
    d.request_stop("SIGTERM")
    d.request_stop("SIGTERM again")
    assert d._exit_thread is not None
    d._exit_thread.join(5.0)
    assert exits == [1]
    assert drives.events[-2][0] == "send" and drives.events[-2][2:] == (0.0, 0.0)
    assert drives.events[-1][0] == "disarm"
    d.shutdown()


def test_run_never_returns_0_past_a_second_stop_request(tmp_path: Path) -> None:
    """Both signals pending at once: the graceful stop of the first can finish before the
    exit thread of the second calls exit_hook(1). run() waits for that thread and returns
    1 (it returned 0 when the thread was slow, seen under load)."""
    exits: list[int] = []

    def slow_exit(code: int) -> None:
        time.sleep(0.3)  # the exit thread losing the race to the loop's own stop
        exits.append(code)

    d, _, _ = make_daemon(make_cfg(tmp_path, run_for_s=5.0), checkpoint_thread=False,
                          exit_hook=slow_exit)
    d.request_stop("SIGINT")
    d.request_stop("SIGTERM")
    assert d.run() == 1
    assert exits == [1]


def test_run_with_run_for_s_and_run_log(tmp_path: Path) -> None:
    cfg = make_cfg(tmp_path, run_for_s=1.0, run_log=str(tmp_path / "log" / "run.f64"))
    d, _, _ = make_daemon(cfg, checkpoint_thread=False)
    assert d.run() == 0
    header, rows = read_run_log(tmp_path / "log" / "run.f64")
    assert header["columns"][0] == "t_s"
    assert rows.shape[0] == int(1.0 * RATE) + 2  # run_for_s, plus the stop cycle
    t = rows[:, header["columns"].index("t_s")]
    assert np.allclose(np.diff(t), P)
    assert rows[-1, header["columns"].index("tau_r_nm")] == 0.0
    assert CheckpointStore(cfg.weights_path()).generations()


def test_commands_change_the_task(tmp_path: Path) -> None:
    d, _, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 10)
    r = d.command_handler.handle(GotoRequest(x=1.0, y=0.5))
    assert r["mode"] == "goto" and d.law == "positioning_pd"
    run_cycles(d, 5)
    assert (d.rs.x, d.rs.y) == (1.0, 0.5)
    d.command_handler.handle(d.prepare_request(FollowRequest(scenario="lemniscate")))
    assert d.mode == "follow" and d.target == "lemniscate" and d.law == "kanayama"
    d.command_handler.handle(StopRequest())
    assert d.mode == "hold" and d.law == "positioning_pd"
    with pytest.raises(RequestError, match="cannot be used"):
        d.prepare_request(FollowRequest(scenario="no-such-scenario"))
    assert d.command_handler.handle(StatusRequest())["status"]["state"] == "RUNNING"
    d.shutdown()


def test_follow_reads_only_scenarios_of_the_config_folders(tmp_path: Path) -> None:
    """A path outside the config folders, a FIFO or /dev/zero is refused in the command
    thread, the loop never sees a file name, and no file content is echoed."""
    d, _, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    secret = tmp_path / "secret.yaml"
    secret.write_text("name: top secret line\n")
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    for path in (secret, fifo, Path("/dev/zero"), Path("/etc/passwd")):
        with pytest.raises(RequestError) as info:
            d.prepare_request(FollowRequest(scenario=str(path)))
        assert "secret line" not in str(info.value) and "root:" not in str(info.value)
    # a request that reaches the handler unprepared is refused, never read in the loop
    d.start()
    reply = d.command_handler.handle(FollowRequest(scenario="lemniscate"))
    assert reply["ok"] is False and d.target != "lemniscate"
    d.shutdown()


def test_sockets_in_the_loop(short_dir: Path) -> None:
    d, _, _ = make_daemon(make_cfg(short_dir), sockets=True, checkpoint_thread=False)
    d.start()
    assert (short_dir / "t.sock").exists() and (short_dir / "c.sock").exists()
    run_cycles(d, 30)
    snap = None
    import socket as socketmod

    with socketmod.socket(socketmod.AF_UNIX, socketmod.SOCK_STREAM) as c:
        c.connect(str(short_dir / "c.sock"))
        c.sendall(b'{"cmd": "goto", "x": 0.5, "y": 0.25}\n')
        # the command thread parses it, a cycle's slack applies it, the thread replies
        for _ in range(2000):
            run_cycles(d, 1)
            if select.select([c], [], [], 0.001)[0]:
                break
        c.settimeout(5.0)
        reply = json.loads(c.recv(65536).split(b"\n")[0])
    assert reply == {"ok": True, "state": "RUNNING", "mode": "goto", "target": "goto (0.5, 0.25)"}
    with socketmod.socket(socketmod.AF_UNIX, socketmod.SOCK_STREAM) as r:
        r.connect(str(short_dir / "t.sock"))
        run_cycles(d, int(RATE / d.cfg.telemetry_rate_hz) + 2)
        lines = r.recv(1 << 20).split(b"\n")
        assert len(lines) >= 3  # the latest snapshot on attach, then a new one
        snap = json.loads(lines[-2])
    assert snap["state"] == "RUNNING" and snap["mode"] == "goto"
    d.shutdown()
    assert not (short_dir / "t.sock").exists() and not (short_dir / "c.sock").exists()


# --------------------------------------------------------------------------- config, realtime


def test_daemon_config_files(tmp_path: Path) -> None:
    sil = load_daemon_config(REPO / "config" / "daemon" / "sil.yaml")
    assert sil.rate_hz == 500.0 and sil.bus == "can_remote" and sil.safety.recovery == "none"
    assert load_daemon_config("sil") == sil
    bad = tmp_path / "bad.yaml"
    bad.write_text("rate_hz: 500\nsafety:\n  heartbeat_timeout: 1\n")
    with pytest.raises(ConfigError) as e:
        load_daemon_config(bad)
    assert str(bad) in str(e.value) and "safety.heartbeat_timeout" in str(e.value)
    bad.write_text("telemetry_rate_hz: 100\n")
    with pytest.raises(ConfigError, match="telemetry_rate_hz"):
        load_daemon_config(bad)
    bad.write_text("reference: {kind: circle, radius: 1}\n")
    with pytest.raises(ConfigError, match="reference.radius"):
        load_daemon_config(bad)
    bad.write_text("bus: ''\n")
    with pytest.raises(ConfigError, match="bus"):
        load_daemon_config(bad)
    ok = tmp_path / "ok.yaml"
    ok.write_text("transport: inprocess\nbus: ''\nreference: {kind: circle, amplitude_m: 0.5}\n"
                  "realtime: {cpu_affinity: [0], sched_fifo_priority: 0}\n")
    cfg = load_daemon_config(ok)
    assert cfg.reference is not None and cfg.reference.kind == "circle"
    assert resolve_for_daemon(cfg).scenario.reference.kind == "circle"
    assert resolve_for_daemon(cfg).period_s == pytest.approx(1 / 500.0)


def test_realtime_helpers_degrade_gracefully() -> None:
    from firmware_py.daemon.daemon_config import RealtimeOptions

    assert apply_realtime(RealtimeOptions()).as_dict() == {"applied": [], "refused": []}
    current = sorted(os.sched_getaffinity(0))
    assert set_affinity(current) is None  # a no-op change
    assert set_affinity([100_000]) is not None  # refused, reported, no exception
    g = GcInSlack(budget_s=0.001)
    assert not g.collect_in_slack(0.0005) and g.skipped == 1
    assert g.collect_in_slack(0.002) and g.collections == 1
    assert not GcInSlack(0.0, enabled=False).collect_in_slack(1.0)
    assert gc.isenabled()  # the tests never leave gc disabled


# --------------------------------------------------------------------------- real process


def test_daemon_as_a_real_child_process(short_dir: Path) -> None:
    cfg_file = short_dir / "d.yaml"
    cfg_file.write_text(
        "scenario: sinusoid_push\ntransport: inprocess\nbus: ''\n"
        f"weights_dir: {short_dir / 'w'}\n"
        f"command_socket: {short_dir / 'c.sock'}\n"
        f"telemetry_socket: {short_dir / 't.sock'}\n"
        "checkpoint_interval_s: 0\nrun_for_s: 60\n"  # bounded even if the test breaks
        "realtime: {spin_us: 0, gc_freeze: true}\n")
    proc = subprocess.Popen([sys.executable, "-m", "firmware_py.cli.daemon", "run", "--config",
                             str(cfg_file)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    try:
        snap = fetch_snapshot(short_dir / "t.sock", timeout_s=15.0)
        assert snap is not None, "the daemon did not come up"
        assert snap["state"] == "RUNNING" and snap["pid"] == proc.pid
        reply = send_request(short_dir / "c.sock", {"cmd": "status"})
        assert reply["ok"] and reply["status"]["state"] == "RUNNING"
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=15.0)
        text = out.decode(errors="replace")
        assert proc.returncode == 0, text
        assert "stopping: signal SIGTERM" in text
        gens = CheckpointStore(short_dir / "w").generations()
        assert len(gens) == 1 and gens[0][1].exists(), text
        assert not (short_dir / "t.sock").exists() and not (short_dir / "c.sock").exists()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10.0)
        if proc.stdout is not None:
            proc.stdout.close()


def test_cli_config_error_exit_2(tmp_path: Path, capsys: Any) -> None:
    from firmware_py.cli.daemon import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("rate_hz: 500\nunknown_key: 1\n")
    assert main(["run", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "unknown_key" in err
    bad.write_text("transport: inprocess\nbus: ''\nsocket_group: no_such_group_rbfbot\n")
    assert main(["run", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "socket_group" in err and "no such group" in err
    start = time.monotonic()
    assert main(["ctl", "--socket", str(tmp_path / "none.sock"), "status"]) == 1
    assert "no daemon" in capsys.readouterr().err
    assert time.monotonic() - start < 5.0


def test_run_daemon_with_a_drives_factory(short_dir: Path) -> None:
    """CAN/serial drives come from the factory; a drive that never answers -> exit 1."""
    from firmware_py.cli.daemon_run import open_drives, run_daemon
    from hal.errors import DriveConnectError

    class Silent(InProcessDrives):
        def connect(self, timeout_s: float) -> None:
            raise DriveConnectError("no heartbeat from node 0")

    seen: list[str] = []

    def factory(bus: Any, res: Any, cfg: DaemonConfig) -> InProcessDrives:
        seen.append(bus.transport)
        plant, _ = make_inprocess(resolve_for_daemon(cfg, load_sim_scenario(cfg.scenario)))
        return Silent(plant, res.period_s)

    cfg = make_cfg(short_dir, transport="", bus="can_remote")
    res = resolve_for_daemon(cfg)
    drives, lockstep, bus, plant = open_drives(cfg, res, factory)
    assert seen == ["can"] and lockstep and plant is None and bus.transport == "can"
    assert run_daemon(cfg, factory, install_signals=False) == 1
    assert seen == ["can", "can"]
    assert not (short_dir / "t.sock").exists()


# --------------------------------------------------------------------------- operable


def test_commands_in_every_state_and_rearm_on_command(tmp_path: Path) -> None:
    """Motion commands are refused (ok false, the state and why) unless RUNNING; disarm
    stops without a fault; rearm arms again; both answer with the state."""
    d, drives, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 20)
    assert d.command_handler.handle(GotoRequest(1.0, 2.0))["ok"] is True
    reply = d.command_handler.handle(DisarmRequest())
    assert reply["ok"] is True and reply["state"] == "SAFE_STOP"
    assert [e[0] for e in drives.events[-2:]] == ["send", "disarm"]
    assert drives.events[-2][2:] == (0.0, 0.0)
    refused = d.command_handler.handle(GotoRequest(1.0, 1.0))
    assert refused["ok"] is False and refused["state"] == "SAFE_STOP"
    assert "cannot move" in refused["error"] and "rearm" in refused["error"]
    assert d.command_handler.handle(DisarmRequest())["ok"] is False
    run_cycles(d, 10)
    assert all(t == (0.0, 0.0) for t in drives.torques()[-10:])
    back = d.command_handler.handle(RearmRequest())
    assert back["ok"] is True and back["state"] == "RUNNING"
    assert d.command_handler.handle(RearmRequest())["error"] == "cannot re-arm: already RUNNING"
    run_cycles(d, 20)
    assert any(t != (0.0, 0.0) for t in drives.torques()[-5:])
    d.shutdown()


def test_rearm_refused_while_the_cause_is_there(tmp_path: Path) -> None:
    d, drives, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 20)
    drives.hb_stale = True  # the drives stop answering
    run_cycles(d, 200)
    assert d.supervisor.state is SafetyState.SAFE_STOP
    reply = d.command_handler.handle(RearmRequest())
    assert reply["ok"] is False and "heartbeat" in reply["error"]
    drives.hb_stale = False
    run_cycles(d, 2)
    assert d.command_handler.handle(RearmRequest())["ok"] is True
    d.shutdown()


def test_encoder_jump_holds_odometry_until_rearm_resets_it(tmp_path: Path) -> None:
    d, drives, plant = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 200)
    pose = (d.odo.x, d.odo.y)
    drives.pos_offset = 25.0  # the encoders jump by 25 turns (a new target, a reboot)
    run_cycles(d, 5)
    f = d.supervisor.last_fault
    assert f is not None and f.kind is FaultKind.ENCODER_JUMP
    assert d.supervisor.state is SafetyState.SAFE_STOP and d.supervisor.odometry_hold
    assert math.hypot(d.odo.x - pose[0], d.odo.y - pose[1]) < 0.01  # the jump was not driven
    assert "odometry held" in " ".join(d.snapshot()["warnings"])
    assert d.command_handler.handle(RearmRequest(pose=(0.5, -0.5, 90.0)))["ok"] is True
    run_cycles(d, 1)
    assert (d.odo.x, d.odo.y) == pytest.approx((0.5, -0.5), abs=0.01)
    assert d.odo.theta == pytest.approx(math.pi / 2, abs=0.05)
    assert not d.supervisor.odometry_hold
    d.shutdown()


@pytest.mark.parametrize("pos, vel", [(0.0, 3.4e38), (0.0, 65504.0), (1e30, 0.0)])
def test_finite_but_absurd_feedback_is_never_driven_on(tmp_path: Path, pos: float,
                                                       vel: float) -> None:
    """Huge finite estimates: a fault in the same cycle, zero torque after it, the
    odometry untouched, the weights frozen."""
    d, drives, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 100)
    pose = (d.odo.x, d.odo.y)
    assert d.stack.rbf is not None
    weights = d.stack.rbf.weights.copy()
    real_poll = drives.poll

    def absurd(now_s: float) -> None:
        real_poll(now_s)
        for fb in drives.state.feedback:
            fb.pos_turns += pos
            fb.vel_turns_s = vel or fb.vel_turns_s

    drives.poll = absurd  # type: ignore[method-assign]
    n = len(drives.events)
    run_cycles(d, 50)
    f = d.supervisor.last_fault
    assert f is not None and f.kind in (FaultKind.FEEDBACK_IMPLAUSIBLE, FaultKind.ENCODER_JUMP)
    sends = [e for e in drives.events[n:] if e[0] == "send"]
    assert all(e[2:] == (0.0, 0.0) for e in sends)  # the detecting cycle already wrote 0
    assert math.hypot(d.odo.x - pose[0], d.odo.y - pose[1]) < 0.01
    assert np.array_equal(d.stack.rbf.weights, weights)
    d.shutdown()


def test_weights_learnt_while_diverging_are_never_kept(tmp_path: Path) -> None:
    """The paper's printed update sign makes the network diverge. The daemon keeps
    checkpointing while it tracks well, refuses to once it does not, and the next start
    loads only a generation taken while healthy (or starts cold)."""
    ctrl = yaml.safe_load((REPO / "config" / "controller" / "default.yaml").read_text())
    ctrl.setdefault("rbf", {}).update(paper_sign=True, sigma=0.0, weight_bound=0.0)
    (tmp_path / "diverging.yaml").write_text(yaml.safe_dump(ctrl))
    scen = yaml.safe_load((REPO / "config" / "scenario" / "lemniscate.yaml").read_text())
    scen["controller"] = str(tmp_path / "diverging.yaml")
    (tmp_path / "scen.yaml").write_text(yaml.safe_dump(scen))
    cfg = make_cfg(tmp_path, scenario=str(tmp_path / "scen.yaml"), checkpoint_interval_s=1.0)
    d, _, _ = make_daemon(cfg, checkpoint_thread=False)
    d.start()
    norms = []
    for _ in range(60):
        run_cycles(d, 500)  # 1 s
        norms.append(d.weight_norm)
        if d.supervisor.state is not SafetyState.RUNNING:
            break
    d.shutdown()
    assert max(norms) > 50.0  # it did diverge (a healthy run stays under 5)
    assert d.checkpoints_refused >= 30  # one a second, and the final one
    policy = cfg.checkpoint_health
    infos = CheckpointStore(cfg.weights_path()).verify(d.shape, policy)
    assert all(i.valid for i in infos), [i.reason for i in infos]
    d2, _, _ = make_daemon(cfg, checkpoint_thread=False)
    d2.start()
    if d2.warm_start_from is not None:
        w = CheckpointStore(cfg.weights_path()).load_newest(d2.shape, policy)
        assert w is not None
        assert float(w[0].meta["health_rms_err_m"]) <= policy.max_rms_err_m
        assert w[0].frobenius_norm < max(norms)
    d2.shutdown()


@pytest.mark.parametrize("attack", ["spoofed_estimate", "doubled_heartbeats", "bus_voltage",
                                    "iq"])
def test_second_sources_and_implausible_electrics_stop_the_robot(tmp_path: Path,
                                                                 attack: str) -> None:
    """A second sender on a node (an estimate that contradicts the cycle's, heartbeats
    faster than the drive sends them) is ``second_source``; a bus voltage or an Iq out of
    bounds is ``feedback_implausible``: zero torque in the detecting cycle, IDLE, no
    adaptation."""
    d, drives, _ = make_daemon(make_cfg(tmp_path), checkpoint_thread=False)
    d.start()
    run_cycles(d, 100)
    assert d.supervisor.state is SafetyState.RUNNING
    assert d.stack.rbf is not None
    weights = d.stack.rbf.weights.copy()
    real_poll = drives.poll
    st, fb, el = drives.state.status[1], drives.state.feedback[1], drives.state.electrical[1]

    def attacked(now_s: float) -> None:
        real_poll(now_s)
        if attack == "spoofed_estimate":
            fb.conflicts += 1  # what the HAL counts for a contradicting second estimate
            drives.state.stats.conflicts += 1
        elif attack == "doubled_heartbeats":
            st.seq += 1  # one extra heartbeat every cycle: 2 per period
        else:
            el.bus_voltage_v, el.iq_measured_a = (75.0, 1.0) if attack == "bus_voltage" else (
                24.0, -250.0)
            el.seq += 1

    drives.poll = attacked  # type: ignore[method-assign]
    rbf = d.stack.rbf
    updates: list[int] = []  # the RBF update count at each write
    drives.on_send = lambda: updates.append(rbf.update_count)
    n = len(drives.events)
    run_cycles(d, 400)  # doubled heartbeats: within 0.5 s (the rate window), 250 cycles
    f = d.supervisor.last_fault
    kind = (FaultKind.SECOND_SOURCE if attack in ("spoofed_estimate", "doubled_heartbeats")
            else FaultKind.FEEDBACK_IMPLAUSIBLE)
    assert f is not None and f.kind is kind and f.wheel == 1, f
    assert d.supervisor.state is SafetyState.SAFE_STOP
    after = drives.events[n:]
    first_zero = next(k for k, e in enumerate(after) if e[0] == "send" and e[2:] == (0.0, 0.0))
    assert after[first_zero + 1][0] == "disarm"  # zero torque, then IDLE
    assert all(e[2:] == (0.0, 0.0) for e in after[first_zero:] if e[0] == "send")
    # the faulting cycle adapted nothing (nor any after it)
    k = sum(1 for e in after[:first_zero] if e[0] == "send")
    assert len(set(updates[max(k - 1, 0):])) == 1
    if k == 0:
        assert np.array_equal(rbf.weights, weights)
    d.shutdown()
