"""The control daemon: read -> update -> write on absolute deadlines, under a supervisor.

:class:`ControlDaemon` wires the pieces together, in the manner of ros2_control's
controller manager:

* start-up: CONNECTING (``drives.connect``) -> warm start of the RBF weights from the
  newest valid checkpoint (or a cold-start warning) -> ARMING (``drives.arm``) -> RUNNING;
* each cycle, on the deadline grid of :class:`~firmware_py.daemon.scheduler.FixedRateScheduler`:
  ``drives.poll(now)`` (lockstep: ``wait_feedback``) -> odometry -> reference ->
  :meth:`SafetySupervisor.check` -> :meth:`ControlStack.step` with the MEASURED period ->
  ``send_torques`` (zero torque when not allowed; every cycle, since the command path is
  what feeds the drives' watchdogs) -> on a fault, IDLE is requested right after that zero
  write (``drives.disarm``) -> lockstep: ``drives.sync`` -> in the cycle's slack:
  recovery, commands, telemetry, checkpoints, young-generation gc;
* shutdown (:meth:`request_stop`, e.g. from SIGTERM): zero torque, IDLE, a final
  checkpoint, exit status 0. A second request exits at once, torque zeroed first.

With a lockstep backend the plant advances exactly one period per ``sync``, so the period
handed to the controller is the plant's (the nominal period); the measured one still goes
into the loop statistics. On :class:`~firmware_py.daemon.clock.SimClock` with
:class:`~hal.inprocess.InProcessDrives` the daemon is deterministic.

The daemon delegates the rest: the task and the operator's commands
(:mod:`~firmware_py.daemon.task`, :mod:`~firmware_py.daemon.commands`), the tracking errors
(:mod:`~firmware_py.daemon.tracking`), the status snapshot
(:mod:`~firmware_py.daemon.snapshot`), the checkpoints
(:mod:`~firmware_py.persistence.checkpoint_writer`) and the optional full-rate run log
(``run_log``, :mod:`~firmware_py.persistence.run_log`; read it with
:func:`read_run_log`).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.control.cycle import ControlCycle
from firmware_py.control.stack import ControlStack
from firmware_py.daemon.clock import Clock, MonotonicClock
from firmware_py.daemon.command_socket import CommandServer
from firmware_py.daemon.commands import CommandHandler, prepare_request
from firmware_py.daemon.daemon_config import DaemonConfig
from firmware_py.daemon.realtime import GcInSlack
from firmware_py.daemon.safety import FaultKind, LoopFigures, SafetyState, SafetySupervisor
from firmware_py.daemon.scheduler import FixedRateScheduler
from firmware_py.daemon.snapshot import StatusSnapshot
from firmware_py.daemon.task import DaemonTask
from firmware_py.daemon.telemetry import TelemetryPublisher
from firmware_py.daemon.tracking import TrackingErrors, TrackingMonitor
from firmware_py.persistence.checkpoint_store import CheckpointStore
from firmware_py.persistence.checkpoint_writer import CheckpointKeeper
from firmware_py.persistence.health import Health, HealthPolicy
from firmware_py.persistence.run_log import RUN_LOG_COLUMNS, RunLog, read_run_log
from firmware_py.persistence.weights_file import RbfWeights, gain_estimate_of
from firmware_py.scenario.spec import Resolved, load_scenario
from hal.errors import HalError
from hal.interface import WheelDrives

__all__ = ["ControlDaemon", "RUN_LOG_COLUMNS", "RunLog", "STATE_CODES", "read_run_log",
           "resolve_for_daemon"]

log = logging.getLogger("rbfbot.daemon")

#: The supervisor states, indexed by the run log's ``state`` column.
STATE_CODES = tuple(s.value for s in SafetyState)
#: After a second stop request the process exits within this long even if the zero-torque
#: write hangs, s.
EMERGENCY_EXIT_S = 0.5
#: Telemetry and commands are served at least this often, whatever the slack, s.
SERVICE_MAX_GAP_S = 0.2
#: Outside RUNNING a lockstep cycle waits at most this long for feedback, s (so that a
#: dead target does not make the daemon mute).
IDLE_FEEDBACK_WAIT_S = 0.02
#: While waiting for the drives at start, one attempt this often, s.
CONNECT_RETRY_S = 0.5
#: While not armed, how often the transport is asked whether its peer moved, s.
RECONNECT_CHECK_S = 1.0
_WHEELS = ("right", "left")
# Module constants for the states the cycle compares against: a member read through its
# enum class costs about 0.2 us in CPython 3.11 (see firmware_py/daemon/safety.py).
_CONNECTING = SafetyState.CONNECTING
_RUNNING = SafetyState.RUNNING
_FAULT = SafetyState.FAULT
_SAFE_STOP = SafetyState.SAFE_STOP


def resolve_for_daemon(cfg: DaemonConfig, res: Resolved | None = None) -> Resolved:
    """The daemon's scenario (loaded from ``cfg.scenario`` unless given) at ``cfg.rate_hz``
    and with ``cfg.reference`` in place of the scenario's reference, when set."""
    res = (load_scenario(cfg.scenario) if res is None else res).with_rate(cfg.rate_hz)
    if cfg.reference is not None:
        res = replace(res, scenario=replace(res.scenario, reference=cfg.reference))
    return res


class ControlDaemon:
    """The control loop of one robot; see the module doc.

    Args:
        cfg: daemon configuration.
        drives: the wheel drives (not yet connected); the daemon never closes them.
        res: the resolved scenario (robot, controller, start pose, reference); it is put
            at ``cfg.rate_hz`` (see :func:`resolve_for_daemon`).
        clock: time source (default :class:`MonotonicClock` with ``realtime.spin_us``).
        lockstep: the backend advances its plant per ``sync`` (SIL): use
            ``wait_feedback`` and ``sync``, and hand the nominal period to the controller.
        connect_timeout_s, arm_timeout_s: for ``drives.connect`` / ``drives.arm``.
        sockets: open the telemetry and command sockets.
        checkpoint_thread: save periodic checkpoints in a worker thread (the final one is
            always saved in the calling thread).
        truth: optional callable giving the true pose (x m, y m, theta rad) for telemetry.
        exit_hook: called with the exit status by the second :meth:`request_stop`
            (default :func:`os._exit`).
        bus_bitrate: CAN bitrate, bit/s, for the bus load in the snapshots (None: not CAN).
    """

    def __init__(self, cfg: DaemonConfig, drives: WheelDrives, res: Resolved,
                 clock: Clock | None = None, *, lockstep: bool = False,
                 connect_timeout_s: float = 3.0, arm_timeout_s: float = 2.0,
                 sockets: bool = True, checkpoint_thread: bool = True,
                 truth: Callable[[], tuple[float, float, float]] | None = None,
                 exit_hook: Callable[[int], Any] | None = None,
                 bus_bitrate: float | None = None) -> None:
        self.cfg = cfg
        self.drives = drives
        self.res = res = resolve_for_daemon(cfg, res)
        self.clock: Clock = clock or MonotonicClock(cfg.realtime.spin_us * 1e-6)
        self.lockstep = lockstep
        self.connect_timeout_s = connect_timeout_s
        self.arm_timeout_s = arm_timeout_s
        self.exit_hook = exit_hook or os._exit
        self.period_s = res.period_s
        ctrl = res.controller
        self.stack = ControlStack(ctrl, res.nominal)
        self.control = ControlCycle(self.stack, res.scenario.start.pose_rad,
                                  res.scenario.reference)
        self.task = DaemonTask(self.control, ctrl, res.scenario.name)
        self.odo = self.control.odo
        self.rs = self.control.rs
        self.tracking = TrackingMonitor(self.odo, self.rs, cfg.rms_window_s, cfg.rms_trend_len)
        self.shape = res.network_shape()
        self.sched = FixedRateScheduler(self.period_s, self.clock, cfg.stats_window)
        self.supervisor = SafetySupervisor(cfg.safety,
                                           torque_limit_nm=self.stack.torque_limit_nm)
        self._figures = LoopFigures(self.period_s)
        self.checkpoints = CheckpointKeeper(
            CheckpointStore(cfg.weights_path(), keep=cfg.keep_generations),
            self._health_policy(), cfg.checkpoint_interval_s, self.clock.now,
            threaded=checkpoint_thread, log=log)
        self.status_snapshot = StatusSnapshot(self, bus_bitrate, truth)
        self.command_handler = CommandHandler(self)
        self.telemetry: TelemetryPublisher | None = None
        self.commands: CommandServer | None = None
        if sockets:
            self.telemetry = TelemetryPublisher(cfg.telemetry_socket_path(), cfg.socket_group)
            self.commands = CommandServer(cfg.command_socket_path(), self.command_handler.handle,
                                          cfg.socket_group, prepare=prepare_request)
        self.gc: GcInSlack | None = None
        self.realtime_report: dict[str, list[str]] = {"applied": [], "refused": []}
        self.run_log: RunLog | None = None
        # loop state
        self.seq = 0
        self.t_ctrl = 0.0
        self.tau = (0.0, 0.0)
        self.exit_code = 0
        self.io_errors = 0
        self.done = False
        self.started = False
        self.stop_reason = ""
        self._last_service_s = -math.inf
        self._next_connect_s = -math.inf
        self._next_reconnect_s = -math.inf
        self.connect_attempts = 0
        self.connect_error = ""
        #: Wall-clock cycles that ended after the next deadline in lockstep (reported, not
        #: a fault: the plant waits for the SYNC).
        self.late_lockstep_cycles = 0
        self._fb_misses = 0
        self._fb_missed_before = False
        self._last_running_s = -math.inf
        self._stop_requests = 0
        #: Longest feedback age [s] seen in a RUNNING cycle, per wheel.
        self.feedback_age_max_s = [0.0, 0.0]
        self._exit_thread: threading.Thread | None = None
        self._write_lock = threading.Lock()
        self._exiting = False
        #: When :meth:`start` ran, s on :attr:`clock`.
        self.t_start_s = math.nan
        self._faults_logged = 0
        self._next_telemetry = -math.inf
        self._created_unix_s = time.time()
        if cfg.task == "hold":
            self.task.hold(*res.scenario.start.pose_rad[:2], "hold start pose", self.t_ctrl)

    # ------------------------------------------------------------------ views

    def snapshot(self) -> dict[str, Any]:
        """The status snapshot published on the telemetry socket (plain data; see
        :mod:`firmware_py.daemon.snapshot`)."""
        return self.status_snapshot.build()

    @property
    def weight_norm(self) -> float:
        return self.stack.rbf.weight_norm if self.stack.rbf is not None else 0.0

    #: In the command server's thread: see :func:`firmware_py.daemon.commands.prepare_request`.
    prepare_request = staticmethod(prepare_request)

    @property
    def err(self) -> TrackingErrors:
        """The tracking errors of the latest cycle (see :attr:`TrackingMonitor.err`)."""
        return self.tracking.err

    @property
    def mode(self) -> str:
        return self.task.mode

    @property
    def target(self) -> str:
        return self.task.target

    @property
    def law(self) -> str:
        return self.task.law

    @property
    def checkpoints_written(self) -> int:
        return self.checkpoints.written

    @property
    def last_checkpoint(self) -> Path | None:
        return self.checkpoints.last_path

    @property
    def checkpoints_refused(self) -> int:
        return self.checkpoints.refused

    @property
    def warm_start_from(self) -> str | None:
        return self.checkpoints.warm_start_from

    # ------------------------------------------------------------------ weights

    def current_weights(self, health: Health | None = None) -> RbfWeights | None:
        """The RBF network's state as a weights record (None without an RBF law), with the
        health it is taken in."""
        rbf, shape = self.stack.rbf, self.shape
        if rbf is None or shape is None:
            return None
        meta = {"scenario": self.res.scenario.name, "source": "daemon"}
        if health is not None:
            meta.update(health.as_meta())
        return shape.record(rbf.weights, rbf.update_count, created_unix_s=self._created_unix_s,
                            meta=meta,
                            gain_estimate=rbf.gain_estimate if rbf.learns_gain else None)

    def health(self) -> Health | None:
        """How healthy the controller is now, for a checkpoint (None before any tracking
        figure): over the last ``checkpoint_health.window_s`` (or as much of it as there
        is), the state (RUNNING if it was running until this very stop),
        the RMS tracking error over ``checkpoint_health.window_s``, the weight norm and the
        faults in that window."""
        policy = self.cfg.checkpoint_health
        now = self.clock.now()
        recent = self.tracking.recent_rms(policy.window_s, self.t_ctrl, self.period_s)
        if recent is None:
            return None
        rms, window = recent
        recent_run = now - self._last_running_s <= max(0.5, 10.0 * self.period_s)
        state = "RUNNING" if recent_run else self.supervisor.state.value
        faults = sum(1 for f in self.supervisor.faults if f.t_s >= now - window)
        return Health(state, rms, self.weight_norm, faults, window)

    def _health_policy(self) -> HealthPolicy:
        """The health policy, its weight bound tightened to the RBF projection bound."""
        p = self.cfg.checkpoint_health
        bound = self.res.controller.rbf.weight_bound
        if bound > 0.0 and bound < p.max_weight_norm:
            p = replace(p, max_weight_norm=bound)
        return p

    def warm_start(self) -> Path | None:
        """Load the newest valid checkpoint into the RBF network; None = cold start."""
        rbf, shape = self.stack.rbf, self.shape
        if rbf is None or shape is None or not self.cfg.warm_start:
            return None
        found = self.checkpoints.load_newest(shape, self.res.controller.rbf.initial_weight)
        if found is None:
            return None
        w, path = found
        rbf.load_weights(np.array(w.weights), w.update_count)
        rho = gain_estimate_of(w)
        if rho is not None:
            rbf.load_gain_estimate(*rho)
        self._created_unix_s = w.created_unix_s
        log.info("warm start from %s (update_count=%d, |W|=%.4g, rho_hat %.4g / %.4g)", path,
                 w.update_count, rbf.weight_norm, *rbf.gain_estimate)
        return path

    def checkpoint(self, wait: bool = False) -> bool:
        """Save the weights now (``wait``: in this thread, after any pending save), if they
        are worth keeping (:func:`~firmware_py.persistence.health.judge`); the generation
        records the health it was taken in."""
        if self.stack.rbf is None:
            return False
        health = self.health()
        if not self.checkpoints.worth_keeping(health):
            return False
        w = self.current_weights(health)
        if w is None:
            return False
        return self.checkpoints.save(w, wait)

    # ------------------------------------------------------------------ start / stop

    def start(self) -> bool:
        """Connect, warm-start, arm (through the supervisor's states), open the sockets and
        the run log, anchor the schedule. False when the drives could not be connected
        (state SAFE_STOP, exit status 1) or armed (state FAULT/SAFE_STOP per recovery)."""
        sup, now = self.supervisor, self.clock.now
        self.t_start_s = now()
        if self.telemetry is not None:
            self.telemetry.open()
        if self.commands is not None:
            self.commands.open()
        if self.cfg.run_log:
            self.run_log = RunLog(Path(self.cfg.run_log), self.cfg.rate_hz, STATE_CODES)
        sup.begin_connect(now())
        self.sched.start()
        return self._try_connect(now())

    def _try_connect(self, now: float) -> bool:
        """One attempt to connect (CONNECTING), then warm start and arm. While
        ``connect_wait_s`` lasts a failure is logged with what the daemon waits for and
        retried by :meth:`cycle`; after it, SAFE_STOP and exit status 1."""
        sup = self.supervisor
        waiting = self.cfg.connect_wait_s > 0.0
        self.connect_attempts += 1
        self._next_connect_s = now + CONNECT_RETRY_S
        try:
            self.drives.poll(now)  # what connect/arm receive is stamped on our clock
            self.drives.connect(min(self.connect_timeout_s, 1.0) if waiting
                                else self.connect_timeout_s)
        except HalError as exc:
            self.connect_error = str(exc)
            t = self.clock.now()
            if waiting and t - self.t_start_s < self.cfg.connect_wait_s:
                if self.connect_attempts == 1 or self.connect_attempts % 20 == 0:
                    log.warning("waiting for the drives (%s); retrying for %g s more. Is "
                                "the SIL target running (rbfbot sim ...), or the drives "
                                "powered and on the bus?", exc,
                                self.cfg.connect_wait_s - (t - self.t_start_s))
                return False
            sup.connect_failed(t, f"connect failed: {exc}")
            log.error("drives not connected: %s", exc)
            self.exit_code = 1
            self.done = True
            return False
        self.connect_error = ""
        sup.connected(self.clock.now())
        self.warm_start()
        self.started = True
        ok = self._arm()
        self.sched.restart()
        self.checkpoints.restart()
        return ok

    def _arm(self) -> bool:
        sup = self.supervisor
        try:
            self.drives.clear_errors()
            self.drives.send_torques(0.0, 0.0)
            self.drives.arm(self.arm_timeout_s)
        except HalError as exc:
            sup.arm_failed(self.clock.now(), f"arm failed: {exc}")
            log.error("arming failed: %s", exc)
            self.write_zero_and_idle()
            return False
        sup.armed(self.clock.now(), self.drives.state.stats.bus_errors)
        log.info("armed: RUNNING at %g Hz (%s)", self.cfg.rate_hz,
                 "lockstep" if self.lockstep else "free-running")
        return True

    def rearm(self, pose: tuple[float, float, float] | None = None) -> None:
        """Arm again (state ARMING already); the odometry restarts from ``pose`` (x m, y m,
        theta deg), or the start pose, when it was held after an encoder discontinuity or
        when ``pose`` is given."""
        if self.supervisor.release_odometry() or pose is not None:
            self.tracking.settle()  # err stays that of the last cycle until the next one
            x, y, th = pose if pose is not None else self.res.scenario.start.pose
            self.odo.reset((x, y, math.radians(th)))
            log.warning("odometry reset to (%.3f m, %.3f m, %.1f deg)", x, y, th)
        self._arm()
        self.sched.restart()

    def write_zero_and_idle(self, write_zero: bool = True) -> None:
        """THE RULE: zero torque (unless this cycle's write already was), then IDLE,
        acknowledged to the supervisor."""
        if write_zero:
            with contextlib.suppress(HalError):
                self.drives.send_torques(0.0, 0.0)
        self.tau = (0.0, 0.0)
        try:
            self.drives.disarm()
        except HalError as exc:
            log.error("requesting IDLE failed: %s", exc)
        self.supervisor.idle_requested(self.clock.now())

    def request_stop(self, reason: str = "stop requested") -> None:
        """For signal handlers: the next cycle writes zero torque, requests IDLE, then the
        daemon saves a checkpoint and :meth:`run` returns 0. A second call exits at once
        through ``exit_hook`` (status 1), torque zeroed first, see :meth:`_exit_now`."""
        self._stop_requests += 1
        if self._stop_requests == 1:
            self.stop_reason = reason
            return
        if self._exit_thread is None:
            self._exit_thread = threading.Thread(target=self._exit_now, name="rbfbot-exit",
                                                 daemon=True)
            self._exit_thread.start()

    def _exit_now(self) -> None:
        """Zero torque, IDLE, close the sockets, ``exit_hook(1)``, in a thread of its own:
        the signal handler interrupts the main thread, possibly inside a bus write whose
        lock it holds, so writing from the handler itself could deadlock. The loop's torque
        write shares a lock with this one, so no torque of the loop follows the zeros. Should
        the bus
        write hang anyway, a timer exits after :data:`EMERGENCY_EXIT_S` regardless."""
        timer = threading.Timer(EMERGENCY_EXIT_S, self.exit_hook, args=(1,))
        timer.daemon = True
        timer.start()
        with self._write_lock:  # waits for a write of the loop in flight, then zeros
            self._exiting = True
            with contextlib.suppress(Exception):
                self.drives.send_torques(0.0, 0.0)
            with contextlib.suppress(Exception):
                self.drives.disarm()
        for srv in (self.telemetry, self.commands):
            with contextlib.suppress(Exception):
                if srv is not None:
                    srv.close()
        timer.cancel()
        self.exit_hook(1)

    def shutdown(self) -> None:
        """Zero torque and IDLE if still armed, final checkpoint, close sockets and log."""
        sup = self.supervisor
        armed = sup.state in (SafetyState.RUNNING, SafetyState.ARMING, SafetyState.FAULT)
        if (self.started and armed) or sup.idle_pending:
            sup.request_stop(self.clock.now(), self.stop_reason or "shutdown")
            self.write_zero_and_idle()
        if self.started:
            writer = self.checkpoints.writer
            errors = writer.errors
            self.checkpoint(wait=True)
            if writer.errors > errors:
                log.error("the final checkpoint failed: %s", writer.last_error)
                self.exit_code = self.exit_code or 1
        self.checkpoints.close()
        if self.run_log is not None:
            self.run_log.close()
        for srv in (self.telemetry, self.commands):
            if srv is not None:
                srv.close()
        self.started = False

    def run(self, max_cycles: int | None = None) -> int:
        """Start, run cycles until stopped (or ``max_cycles``), shut down; exit status."""
        try:
            self.start()
            if self.done:  # not connected, and not waiting
                return self.exit_code
            n = 0
            while not self.done and (max_cycles is None or n < max_cycles):
                self.cycle()
                n += 1
        finally:
            self.shutdown()
        exiting = self._exit_thread
        if exiting is not None:
            # A second signal came: its thread zeroes the torque and exits with status 1.
            # The graceful stop of the first one may finish sooner; it must not return 0
            # past it (seen under load: both signals pending, exit status 0).
            exiting.join(EMERGENCY_EXIT_S + 1.0)
            return 1
        return self.exit_code

    # ------------------------------------------------------------------ one cycle

    def cycle(self) -> None:
        """Wait for the next deadline and run one read -> update -> write cycle."""
        info = self.sched.wait_next()
        now = info.now_s
        sup, drives = self.supervisor, self.drives
        state = sup.state
        if state is _CONNECTING:
            if self._stop_requests and not sup.stop_requested:
                sup.request_stop(now, self.stop_reason)
            elif now >= self._next_connect_s:
                self._try_connect(now)
            self._after_write(now)
            return
        running = state is _RUNNING
        lockstep = self.lockstep
        seq = self.seq
        dt = self.period_s if (lockstep or seq == 0) else info.measured_period_s
        if seq > 0:
            self.t_ctrl += dt
        if lockstep and info.missed:
            self.late_lockstep_cycles += 1
        # --- read
        try:
            if lockstep:
                wait = self.cfg.lockstep_timeout_s
                if not running:
                    wait = min(wait, IDLE_FEEDBACK_WAIT_S)
                got = drives.wait_feedback(now, seq, wait)
                self._fb_misses = 0 if got else self._fb_misses + 1
                if not got:
                    self._io_fault(now, FaultKind.FEEDBACK_STALE,
                                   f"no lockstep feedback for cycle {seq} within {wait} s")
            else:
                drives.poll(now)
        except HalError as exc:
            self._io_fault(now, FaultKind.BUS_ERROR, f"read failed: {exc}")
        if self._stop_requests and not sup.stop_requested:
            sup.request_stop(now, self.stop_reason)
        ds = drives.state
        fb = ds.feedback
        missing = self._fb_misses > 0
        gaps_count = not lockstep or missing or self._fb_missed_before
        self._fb_missed_before = missing
        trusted = sup.screen_feedback(now, ds, gaps_count) and not sup.odometry_hold
        control, odo = self.control, self.odo
        control.observe(fb, self.t_ctrl, trusted)
        # --- update
        fig = self._figures
        fig.consecutive_overruns = self.sched.stats.consecutive_overruns
        fig.last_tau_nm = self.tau
        fig.realtime = not lockstep
        fig.missed_deadlines = info.missed
        fig.measured_period_s = info.measured_period_s
        allowed = sup.check(now, ds, (odo.x, odo.y, odo.theta, odo.v, odo.w), fig)
        if allowed:
            self._last_running_s = now
            # the longest feedback gap seen while RUNNING, per wheel (telemetry)
            since, ages = sup.running_since_s, self.feedback_age_max_s
            for i in (0, 1):
                stamp = fb[i].stamp_s
                age = now - (since if since > stamp else stamp)  # max(stamp, since)
                if age > ages[i]:
                    ages[i] = age
            o = control.act(dt)
            sup.check_output(now, o.tau_r, o.tau_l, o.ok)
        else:
            o = self.stack.out
        tau = sup.gate(o.tau_r, o.tau_l)
        if not allowed or tau[0] != o.tau_r or tau[1] != o.tau_l:
            self.stack.interrupt()  # the law's torque was not the one sent
        # --- write (every cycle: the command path feeds the drives' watchdogs)
        wrote = True
        lock = self._write_lock  # shared with _exit_now: after it, only zeros go out
        try:
            lock.acquire()  # (not ``with``: Lock.__exit__ costs as much as the write here)
            try:
                if self._exiting:
                    tau = (0.0, 0.0)
                drives.send_torques(tau[0], tau[1])
            finally:
                lock.release()
        except HalError as exc:
            wrote = False
            self._io_fault(now, FaultKind.BUS_ERROR, f"write failed: {exc}")
        self.tau = tau
        if sup.idle_pending:  # then this cycle's write was zero torque (gate)
            self.write_zero_and_idle(write_zero=not wrote)
        if lockstep:
            try:
                drives.sync(seq)
            except HalError as exc:
                self._io_fault(now, FaultKind.BUS_ERROR, f"sync failed: {exc}")
                if sup.idle_pending:
                    self.write_zero_and_idle()
        self.seq = seq + 1
        self.tracking.track(o.vd, o.wd, allowed, self.t_ctrl)
        if self.run_log is not None:
            rs = self.rs
            self.run_log.add((self.t_ctrl, float(info.k), info.measured_period_s, odo.x, odo.y,
                              odo.theta, rs.x, rs.y, odo.v, odo.w, o.vd, o.wd, tau[0], tau[1],
                              self.weight_norm, float(STATE_CODES.index(sup.state.value))))
        self._after_write(now)

    def _io_fault(self, now: float, kind: FaultKind, message: str) -> None:
        """A transport failure: a fault while RUNNING, else only counted (no log flood
        while the drives are stopped anyway)."""
        self.io_errors += 1
        if self.supervisor.state is _RUNNING:
            self.supervisor.report(now, kind, message)

    def _after_write(self, now: float) -> None:
        """Bookkeeping and the slack work of a cycle."""
        sup = self.supervisor
        if sup.fault_count > self._faults_logged:
            recent = list(sup.faults)[-(sup.fault_count - self._faults_logged):]
            for f in recent:
                log.error("FAULT %s%s: %s", f.kind.value,
                          "" if f.wheel is None else f" ({_WHEELS[f.wheel]})", f.message)
            self._faults_logged = sup.fault_count
            log.warning("state %s (torque zeroed, IDLE requested)", sup.state.value)
        if sup.stop_requested and not sup.idle_pending:
            self.done = True
            log.info("stopping: %s", self.stop_reason or "stop requested")
            return
        cfg, state = self.cfg, sup.state
        if state is _SAFE_STOP and cfg.exit_on_safe_stop:
            self.done = True
            self.exit_code = 1
            return
        if (cfg.run_for_s > 0.0 and now - self.t_start_s >= cfg.run_for_s
                and not sup.stop_requested):
            # Not a stop *request* (that counter is the signals'): a later SIGTERM is then
            # still a first signal, not the second that exits at once.
            self.stop_reason = self.stop_reason or f"run_for_s={cfg.run_for_s:g} s elapsed"
            sup.request_stop(now, self.stop_reason)
            return
        if self._stop_requests or self._exiting:
            return  # stopping: no re-arm, no slack work
        if state is _FAULT and sup.poll_recovery(now):
            log.warning("re-arming (%d/%d)", sup.rearms, cfg.safety.max_rearms)
            self.rearm()
            return
        if (state is _FAULT or state is _SAFE_STOP) and now >= self._next_reconnect_s:
            # Not armed: a restarted SIL target may have announced a new bus; follow it so
            # its heartbeats come in and `rbfbot ctl rearm` can succeed.
            self._next_reconnect_s = now + RECONNECT_CHECK_S
            try:
                moved = self.drives.reconnect()
            except HalError as exc:
                moved = None
                log.warning("reconnect failed: %s", exc)
            if moved:
                log.warning("transport moved: %s; rbfbot ctl rearm when the drives answer",
                            moved)
        sched = self.sched
        margin = 0.25 * self.period_s
        # Served in the slack while RUNNING; in any other state (nothing to keep on time)
        # and at least every SERVICE_MAX_GAP_S regardless, so the daemon never goes mute.
        if (sched.slack_s() > margin or state is not _RUNNING
                or now - self._last_service_s >= SERVICE_MAX_GAP_S):
            self._last_service_s = now
            if self.commands is not None:
                self.commands.poll()
            if self.telemetry is not None and now >= self._next_telemetry:
                self._next_telemetry = now + 1.0 / cfg.telemetry_rate_hz
                self.telemetry.publish(self.snapshot())
        interval = cfg.checkpoint_interval_s
        if (interval > 0.0 and now - self.checkpoints.last_t >= interval and self.stack.rbf
                is not None and sched.slack_s() > margin):
            self.checkpoint()
        if self.gc is not None:
            self.gc.collect_in_slack(sched.slack_s())
