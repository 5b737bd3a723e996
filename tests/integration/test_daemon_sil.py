"""The daemon (`rbfbot run`, a real process) against the SIL target (a real process) over
the cross-process virtual CAN bus: tracking in lockstep and in real time, every fault the
target can inject, the target killed, warm restarts, and a double signal.

Lockstep runs use ``lockstep_clock: simulated``: cycle k happens at k / 500 s of plant time,
so every age, timeout and detection delay below is in plant time and deterministic. The
evidence is read back from three independent records: the daemon's telemetry, its
full-rate run log, and the CAN traffic it recorded with python-can's logger (frames
decoded with our codec, which tests/test_dbc_compat.py checks against the DBC files).
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np
import pytest
import yaml
from rig_common import live_children
from sil_daemon_rig import DT, RATE_HZ, SCENARIO, sil_daemon, torque_cycles

from firmware_py.core.config import resolve
from firmware_py.daemon.command_socket import send_request
from firmware_py.daemon.loop import RUN_LOG_COLUMNS
from firmware_py.daemon.monitor import fetch_snapshot
from firmware_py.persistence import weights_file
from firmware_py.persistence.checkpoint_store import CheckpointStore
from firmware_py.sil.harness import child_process, target_command, write_bus_file
from hal.can_remote_server import RemoteBusServer
from hal.odrive import can_codec as codec

NODES = (0, 1)
T_FAULT_S = 2.0
COL = {c: i for i, c in enumerate(RUN_LOG_COLUMNS)}


@pytest.fixture(autouse=True)
def no_leftover_processes() -> Iterator[None]:
    before = live_children()
    yield
    assert live_children() <= before


def _pos_err(rows: np.ndarray) -> np.ndarray:
    return np.hypot(rows[:, COL["x_ref_m"]] - rows[:, COL["x_m"]],
                    rows[:, COL["y_ref_m"]] - rows[:, COL["y_m"]])


def _zero_then_idle_at(cycles: list[dict], j: int) -> None:
    """Cycle ``j`` wrote 0 Nm to both drives and then asked both for IDLE; the cycle
    before still drove the motors."""
    c = cycles[j]
    assert c["idle"] == set(NODES), c
    assert c["tau"] == {0: 0.0, 1: 0.0}, c
    assert any(abs(v) > 1e-4 for v in cycles[j - 1]["tau"].values()), cycles[j - 1]


# --------------------------------------------------------------------------- tracking


def test_lockstep_tracks_then_stops_cleanly(short_dir: Path) -> None:
    with sil_daemon(short_dir) as run:
        snap = run.wait_for(lambda s: s["state"] == "RUNNING"
                            and s["bus"]["frames_per_s"] is not None, "RUNNING")
        assert snap["lockstep"] is True and snap["torque_law"] == "rbf"
        # 2 torques + SYNC out, 2 estimates in per cycle, plus heartbeats
        bus = snap["bus"]
        per_cycle = bus["frames_per_s"] / snap["loop"]["measured_rate_hz"]
        assert 5.0 <= per_cycle <= 5.5, bus
        assert bus["load_pct_max"] == pytest.approx(bus["frames_per_s"] * 135 / 1e6 * 100)
        run.wait_rows(int(15.0 / DT))
        assert run.stop() == 0, run.log()
    log = run.log()
    assert "cold start" in log and "stopping: signal SIGTERM" in log
    _, rows = run.run_log()
    states = run.states()
    k_stop = states.index("SAFE_STOP")
    assert set(states[:k_stop]) == {"RUNNING"} and k_stop >= 15.0 / DT
    # issue 2's lemniscate bar, after the same 10 s settle as the lemniscate_short scenario
    t = rows[:, COL["t_s"]]
    settled = (t >= 10.0) & (np.arange(len(rows)) < k_stop)
    assert math.sqrt(np.mean(_pos_err(rows[settled]) ** 2)) < 0.02
    assert np.max(np.abs(rows[:k_stop, COL["tau_r_nm"]:COL["tau_l_nm"] + 1])) <= 1.0
    # the periods handed to the controller are the plant's (lockstep, simulated clock)
    assert np.allclose(rows[1:k_stop, COL["period_s"]], DT)
    # on the bus: SYNCs numbered by cycle; the stop wrote 0 Nm, then IDLE
    cycles = torque_cycles(run.can_frames(), NODES)
    assert [c["seq"] for c in cycles[:k_stop]] == list(range(k_stop))
    j = next(i for i, c in enumerate(cycles) if c["idle"])
    _zero_then_idle_at(cycles, j)
    # the final checkpoint
    gens = CheckpointStore(short_dir / "weights").generations()
    assert len(gens) == 1


@pytest.mark.realtime
@pytest.mark.parametrize("rate_hz", [500.0, 1000.0])
def test_realtime_tracks(short_dir: Path, rate_hz: float) -> None:
    """Real time at the default 500 Hz and at 1 kHz. Three Python processes (target, bus
    server, daemon) share two cores here without real-time scheduling: the feedback path
    stalls now and then (`make bench` prints the longest gap; under load, during a full
    test run, gaps of tens of ms occur) and slow cycles come in runs, so the stale-feedback
    and consecutive-overrun limits are 250 ms (the heartbeat timeout) rather than the
    default 5 periods: with shorter ones the supervisor did its job and stopped the robot.
    Everything else is the default configuration."""
    dt = 1.0 / rate_hz
    with sil_daemon(short_dir, timing="realtime", clock="wall", run_for_s=13,
                    rate_hz=rate_hz, can_log="",
                    safety={"feedback_stale_periods": round(0.25 * rate_hz),
                            "max_consecutive_overruns": round(0.25 * rate_hz)}) as run:
        run.wait_for(lambda s: s["state"] == "RUNNING", "RUNNING", timeout_s=30.0)
        assert run.proc.wait(60.0) == 0, run.log()
    log = run.log()
    assert "run_for_s=13 s elapsed" in log and "FAULT" not in log, log
    _, rows = run.run_log()
    states = run.states()
    k_stop = states.index("SAFE_STOP")
    assert set(states[:k_stop]) == {"RUNNING"}
    period = rows[1:k_stop, COL["period_s"]]
    k = rows[:k_stop, COL["k"]]
    # Absolute deadlines (exact invariants; how many cycles an overrun skips depends on the
    # machine's load, so that is the bench's figure, not a bar here): each cycle runs at a
    # later deadline of the grid, and the measured periods of the cycles that ran add up to
    # the time between their deadlines plus the wake-up lateness (phase kept: no drift).
    assert np.all(np.diff(k) >= 1) and np.all(k == np.round(k))
    t_grid = (k[-1] - k[0]) * dt
    assert float(np.sum(period)) == pytest.approx(t_grid, abs=0.1)
    print(f"\n{rate_hz:g} Hz real time: period mean {1e3 * np.mean(period):.3f} ms, std "
          f"{1e3 * np.std(period):.3f} ms, max {1e3 * np.max(period):.2f} ms")
    t = rows[:, COL["t_s"]]
    settled = (t >= 10.0) & (np.arange(len(rows)) < k_stop)
    assert settled.sum() > 1.0 / dt
    assert math.sqrt(np.mean(_pos_err(rows[settled]) ** 2)) < 0.02
    assert np.max(np.abs(rows[:k_stop, COL["tau_r_nm"]:COL["tau_l_nm"] + 1])) <= 1.0


# --------------------------------------------------------------------------- faults

FAULTS = [
    # target fault, fault kind the daemon must report, wheel, longest detection delay (s)
    ("drive_error:right@2", "drive_error", 0, 0.1 + 2 * DT),  # next heartbeat (100 ms)
    ("heartbeat_stop:left@2", "heartbeat_timeout", 1, 0.1 + 0.25 + 2 * DT),
    ("feedback_freeze:right@2", "feedback_frozen", 0, 50 * DT + 2 * DT),
    ("feedback_stop:left@2", "feedback_stale", None, 2 * DT),  # the lockstep wait times out
]


@pytest.mark.parametrize("fault, kind, wheel, max_delay_s", FAULTS,
                         ids=[f[0].split(":")[0] for f in FAULTS])
def test_fault_gives_zero_torque_then_idle(short_dir: Path, fault: str, kind: str,
                                           wheel: int | None, max_delay_s: float) -> None:
    with sil_daemon(short_dir, faults=(fault,)) as run:
        snap = run.wait_for(lambda s: s["state"] == "SAFE_STOP", "SAFE_STOP")
        last = snap["faults"]["last"]
        assert last["kind"] == kind, last
        if wheel is not None:
            assert last["wheel"] == wheel, last
        assert snap["torque"] == {**snap["torque"], "r_nm": 0.0, "l_nm": 0.0}
        assert run.stop() == 0, run.log()
    assert f"FAULT {kind}" in run.log()
    _, rows = run.run_log()
    states = run.states()
    k = next(i for i, s in enumerate(states) if s != "RUNNING")
    assert set(states[:k]) == {"RUNNING"}
    t_detect = rows[k, COL["t_s"]]
    print(f"\n{fault}: {kind} detected {1e3 * (t_detect - T_FAULT_S):.0f} ms (plant time) "
          f"after the injection, in cycle {k}; zero torque and IDLE in that cycle")
    assert T_FAULT_S - 1e-9 <= t_detect <= T_FAULT_S + max_delay_s, t_detect
    # the run log: torque up to the cycle before, zero from the detecting cycle on
    assert np.all(rows[k:, COL["tau_r_nm"]] == 0.0) and np.all(rows[k:, COL["tau_l_nm"]] == 0.0)
    assert abs(rows[k - 1, COL["tau_r_nm"]]) + abs(rows[k - 1, COL["tau_l_nm"]]) > 1e-4
    # the bus: the detecting cycle (SYNC seq k) wrote 0 Nm and then requested IDLE
    cycles = torque_cycles(run.can_frames(), NODES)
    j = next(i for i, c in enumerate(cycles) if c["idle"])
    assert cycles[j]["seq"] == k
    _zero_then_idle_at(cycles, j)


def test_target_killed(short_dir: Path) -> None:
    with sil_daemon(short_dir) as run:
        run.wait_rows(1024)
        run.target.proc.kill()
        run.target.proc.wait(10.0)
        snap = run.wait_for(lambda s: s["state"] == "SAFE_STOP", "SAFE_STOP")
        assert snap["faults"]["last"]["kind"] == "feedback_stale"
        assert run.stop() == 0, run.log()
    frames = run.can_frames()
    last_rx = max(i for i, (m, _, msg) in enumerate(frames)
                  if m.is_rx and isinstance(msg, codec.EncoderEstimates))
    idle = next(i for i, (m, _, msg) in enumerate(frames) if not m.is_rx
                and isinstance(msg, codec.SetAxisState)
                and msg.requested_state == codec.AxisState.IDLE)
    assert last_rx < idle
    between = frames[last_rx:idle]
    # after the last feedback: at most the SYNC of that cycle, then the timed-out cycle
    # writes 0 Nm and IDLE
    assert sum(isinstance(msg, codec.Sync) for _, _, msg in between) <= 1
    cycles = torque_cycles(frames, NODES)
    j = next(i for i, c in enumerate(cycles) if c["idle"])
    _zero_then_idle_at(cycles, j)


def test_rearm_after_a_drive_error(short_dir: Path) -> None:
    with sil_daemon(short_dir, faults=("drive_error:left@2",),
                    safety={"recovery": "rearm", "rearm_delay_s": 0.5}) as run:
        snap = run.wait_for(lambda s: s["faults"]["rearms"] == 1 and s["state"] == "RUNNING",
                            "re-armed and RUNNING")
        assert snap["faults"]["last"]["kind"] == "drive_error"
        assert snap["drives"][1]["axis_error"] == 0
        run.wait_for(lambda s: s["t_s"] > 4.0, "2 s of running after the re-arm")
        assert run.stop() == 0, run.log()
    assert "re-arming (1/3)" in run.log()
    states = run.states()
    k = states.index("FAULT")
    assert "RUNNING" in states[k:]  # running again after the fault


# --------------------------------------------------------------------------- restarts


def _newest(folder: Path) -> tuple[str, int]:
    """Name and update count of the newest generation (read, and checked, as a file)."""
    gens = CheckpointStore(folder).generations()
    assert gens, f"no checkpoint in {folder}"
    path = gens[-1][1]
    return path.name, weights_file.loads(path.read_bytes(), str(path)).update_count


#: These tests are about the mechanics of a warm start over a few seconds, still in the
#: start transient (0.7 m off the path): accept its tracking error as healthy.
LENIENT = {"checkpoint_health": {"max_rms_err_m": 2.0}}


def test_warm_start_after_a_clean_stop(short_dir: Path) -> None:
    with sil_daemon(short_dir, tag="a", **LENIENT) as run:
        run.wait_rows(2048)
        assert run.stop() == 0, run.log()
    name, count = _newest(short_dir / "weights")
    assert count >= 2048
    with sil_daemon(short_dir, tag="b", **LENIENT) as run:
        snap = run.wait_for(lambda s: s["state"] == "RUNNING", "RUNNING")
        assert snap["checkpoint"]["warm_start_from"] == name
        assert snap["rbf"]["update_count"] >= count
        assert run.stop() == 0
    assert f"warm start from {short_dir / 'weights' / name}" in run.log()


def test_warm_start_after_sigkill(short_dir: Path) -> None:
    with sil_daemon(short_dir, tag="a", checkpoint_interval_s=1.0, **LENIENT) as run:
        run.wait_rows(int(5.5 / DT))
        run.proc.kill()
        run.proc.wait(10.0)
    name, count = _newest(short_dir / "weights")
    assert count >= 1.0 / DT
    with sil_daemon(short_dir, tag="b", **LENIENT) as run:
        snap = run.wait_for(lambda s: s["state"] == "RUNNING", "RUNNING")
        assert snap["checkpoint"]["warm_start_from"] == name
        assert snap["rbf"]["update_count"] >= count
        assert run.stop() == 0
    assert "warm start from" in run.log()


# --------------------------------------------------------------------------- signals


def test_second_signal_exits_at_once_after_zero_torque(short_dir: Path) -> None:
    """SIGINT and SIGTERM back to back: exit status 1 at once, and on the bus (seen by
    python-can's own logger, a separate client) the last torques are 0 Nm, then IDLE."""
    with sil_daemon(short_dir, clock="wall") as run:
        run.wait_for(lambda s: s["state"] == "RUNNING", "RUNNING")
        bus_log = short_dir / "bus.log"
        cmd = [sys.executable, "-m", "can.logger", "-i", "remote", "-c",
               run.target.channel, "-f", str(bus_log)]
        with child_process(cmd, short_dir / "logger.out") as logger:
            deadline = time.monotonic() + 20.0
            while "Connected to" not in (short_dir / "logger.out").read_text():
                assert logger.poll() is None and time.monotonic() < deadline
                time.sleep(0.05)
            time.sleep(1.0)  # some cycles of traffic (the logger subscribes after connecting)
            snap = run.snapshot()
            driving = abs(snap["torque"]["r_nm"]) + abs(snap["torque"]["l_nm"]) > 1e-4
            assert driving, run.log()
            # Both signals pending at once (a stopped process cannot finish the first stop
            # before the second arrives, whatever the machine's load), then it resumes.
            os.kill(run.proc.pid, signal.SIGSTOP)
            os.kill(run.proc.pid, signal.SIGINT)
            os.kill(run.proc.pid, signal.SIGTERM)
            os.kill(run.proc.pid, signal.SIGCONT)
            assert run.proc.wait(10.0) == 1, run.log()
            time.sleep(0.3)
            logger.send_signal(signal.SIGINT)
            logger.wait(10.0)
    frames = [(m, *codec.decode(m.arbitration_id, bytes(m.data), m.is_remote_frame))
              for m in can.LogReader(str(bus_log))]
    host = [(node, msg) for _, node, msg in frames
            if isinstance(msg, codec.SetInputTorque | codec.SetAxisState)]
    assert sum(isinstance(msg, codec.SetInputTorque) for _, msg in host) > 10, host
    idle = [i for i, (_, msg) in enumerate(host) if isinstance(msg, codec.SetAxisState)]
    assert idle and {host[i][0] for i in idle} == set(NODES)
    assert all(host[i][1].requested_state == codec.AxisState.IDLE for i in idle)
    first_idle = idle[0]
    last_torques = {}
    for node, msg in host[:first_idle]:
        if isinstance(msg, codec.SetInputTorque):
            last_torques[node] = msg.torque_nm
    assert last_torques == {0: 0.0, 1: 0.0}
    assert all(isinstance(msg, codec.SetAxisState) or msg.torque_nm == 0.0
               for _, msg in host[first_idle:])


def test_no_daemon_output_leaks(short_dir: Path) -> None:
    """The rig itself reaps everything, also when the body fails."""
    with pytest.raises(AssertionError, match="boom"), sil_daemon(short_dir) as run:
        pids = {run.proc.pid, run.target.proc.pid}
        raise AssertionError("boom")
    for pid in pids:
        assert subprocess.run(["kill", "-0", str(pid)], capture_output=True).returncode != 0


#: What this module needs (see the markers in pyproject.toml).
pytestmark = [pytest.mark.subprocess, pytest.mark.slow]


def test_after_the_target_dies_the_daemon_answers_then_rearms_on_a_new_one(
        short_dir: Path) -> None:
    """The README's recipe (lockstep paced on the wall clock): the target dies, the daemon
    keeps serving telemetry and commands in SAFE_STOP, refuses to move and to re-arm while
    no drive answers; a new target on the same bus is not integrated as motion, and
    ``rearm`` brings the daemon back to RUNNING from the start pose."""
    with sil_daemon(short_dir, clock="wall") as run:
        run.wait_rows(512)
        run.target.proc.kill()
        run.target.proc.wait(10.0)
        snap = run.wait_for(lambda s: s["state"] == "SAFE_STOP", "SAFE_STOP", 30.0)
        assert snap["faults"]["last"]["kind"] == "feedback_stale"
        assert any("rearm" in w for w in snap["warnings"])
        t0 = time.monotonic()
        for _ in range(5):  # telemetry keeps coming
            assert run.snapshot(2.0)["state"] == "SAFE_STOP"
        assert time.monotonic() - t0 < 5.0
        assert send_request(run.command, {"cmd": "status"}, 2.0)["ok"] is True
        refused = send_request(run.command, {"cmd": "goto", "x": 1.0, "y": 1.0}, 2.0)
        assert refused["ok"] is False and "SAFE_STOP" in refused["error"]
        no = send_request(run.command, {"cmd": "rearm"}, 5.0)
        assert no["ok"] is False and "heartbeat" in no["error"], no
        bus_path = str(resolve("can_remote", "bus"))
        cmd = target_command("can", SCENARIO, bus_path, realtime=False,
                             channel=run.target.channel, rate_hz=RATE_HZ)
        with child_process(cmd, short_dir / "target-b.log"):
            run.wait_for(lambda s: s["odometry_hold"], "the odometry held", 30.0)
            reply = send_request(run.command, {"cmd": "rearm"}, 10.0)
            assert reply["ok"] is True and reply["state"] == "RUNNING", reply
            snap = run.wait_for(lambda s: s["state"] == "RUNNING", "RUNNING", 10.0)
            x, y = snap["pose"]["x_m"], snap["pose"]["y_m"]
            assert math.hypot(x - 1.0, y - 3.0) < 0.3  # the start pose, not a 15 m jump
            run.wait_rows(run.run_log_rows() + 256)
            assert run.snapshot()["state"] == "RUNNING"
        assert run.stop() == 0, run.log()
    assert "command RearmRequest" in run.log()


def test_daemon_started_before_its_target_waits_for_it(short_dir: Path) -> None:
    """No drives yet: the daemon says what it waits for, serves telemetry in CONNECTING,
    and comes up when the target appears."""
    with RemoteBusServer("rbfbot_wait", 0) as server:
        bus = write_bus_file(short_dir / "bus.yaml", str(resolve("can_remote", "bus")),
                             server.url)
        cfg = {"scenario": SCENARIO, "rate_hz": RATE_HZ, "bus": str(bus), "timing": "lockstep",
               "lockstep_clock": "wall", "weights_dir": str(short_dir / "w"),
               "command_socket": str(short_dir / "c.sock"),
               "telemetry_socket": str(short_dir / "t.sock"), "run_log": "",
               "checkpoint_interval_s": 0, "run_for_s": 120, "connect_wait_s": 60}
        cfg_path = short_dir / "d.yaml"
        cfg_path.write_text(yaml.safe_dump(cfg))
        log = short_dir / "d.log"
        with child_process([sys.executable, "-m", "firmware_py.cli.daemon", "run", "--config",
                            str(cfg_path)], log) as proc:
            deadline = time.monotonic() + 20.0
            snap = None
            while time.monotonic() < deadline:
                snap = fetch_snapshot(short_dir / "t.sock", 1.0)
                if snap is not None and snap["connect"]["attempts"] >= 2:
                    break
                time.sleep(0.1)
            assert snap is not None and snap["state"] == "CONNECTING", log.read_text()
            assert any("waiting for the drives" in w for w in snap["warnings"])
            assert "waiting for the drives" in log.read_text()
            cmd = target_command("can", SCENARIO, str(bus), realtime=False,
                                 channel=server.url, rate_hz=RATE_HZ)
            with child_process(cmd, short_dir / "target.log"):
                deadline = time.monotonic() + 30.0
                while time.monotonic() < deadline:
                    snap = fetch_snapshot(short_dir / "t.sock", 1.0)
                    if snap is not None and snap["state"] == "RUNNING":
                        break
                    time.sleep(0.1)
                assert snap is not None and snap["state"] == "RUNNING", log.read_text()
                proc.send_signal(signal.SIGTERM)
                assert proc.wait(20.0) == 0


def test_the_bus_server_port_is_free_and_announced(short_dir: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's recipe: `rbfbot sim --start-bus-server` hosts the bus on a free port and
    announces it in the runtime folder; a daemon whose bus file says `channel: auto` finds
    it there. No fixed port is shared with other work; the announcement goes with the sim."""
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(short_dir))
    announce = short_dir / "rbfbot" / "bus-channel"
    sim = [sys.executable, "-m", "sim_target.main", "--bus", "can", "--bus-config",
           "can_remote", "--scenario", SCENARIO, "--rate-hz", "500", "--start-bus-server"]
    with child_process(sim, short_dir / "sim.log") as target:
        deadline = time.monotonic() + 20.0
        while not announce.exists() and time.monotonic() < deadline:
            assert target.poll() is None, (short_dir / "sim.log").read_text()
            time.sleep(0.05)
        url = announce.read_text().strip()
        assert re.fullmatch(r"ws://127\.0\.0\.1:\d+/", url), url  # a port of its own
        cfg = {"scenario": SCENARIO, "rate_hz": 500, "bus": "can_remote", "timing": "lockstep",
               "lockstep_clock": "simulated", "weights_dir": str(short_dir / "w"),
               "run_log": "", "checkpoint_interval_s": 0, "run_for_s": 60}
        cfg_path = short_dir / "d.yaml"
        cfg_path.write_text(yaml.safe_dump(cfg))
        with child_process([sys.executable, "-m", "firmware_py.cli.daemon", "run", "--config",
                            str(cfg_path)], short_dir / "d.log") as proc:
            sock = short_dir / "rbfbot" / "telemetry.sock"
            deadline = time.monotonic() + 30.0
            snap = None
            while time.monotonic() < deadline:
                snap = fetch_snapshot(sock, 1.0)
                if snap is not None and snap["state"] == "RUNNING":
                    break
                time.sleep(0.1)
            log = (short_dir / "d.log").read_text()
            assert snap is not None and snap["state"] == "RUNNING", log
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(20.0) == 0
        target.send_signal(signal.SIGINT)
        assert target.wait(20.0) == 0
    assert not announce.exists()
