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

The optional full-rate run log (``run_log``) is a binary file: one header line
``RBFBOTLOG1 {json}\\n`` (columns, rate) followed by little-endian float64 rows; read it
with :func:`read_run_log`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from firmware_py.control.cycle import ControlCycle
from firmware_py.control.laws import KinematicLaw
from firmware_py.control.references import ReferenceSpec
from firmware_py.control.registry import KINEMATIC_LAWS, make_kinematic
from firmware_py.control.stack import ControlStack
from firmware_py.core import config as cfgmod
from firmware_py.daemon.clock import Clock, MonotonicClock
from firmware_py.daemon.command_socket import (
    CommandServer,
    DisarmRequest,
    FollowRequest,
    GotoRequest,
    ReadyFollow,
    RearmRequest,
    Request,
    RequestError,
    StatusRequest,
    StopRequest,
)
from firmware_py.daemon.daemon_config import DaemonConfig
from firmware_py.daemon.realtime import GcInSlack
from firmware_py.daemon.safety import FaultKind, LoopFigures, SafetyState, SafetySupervisor
from firmware_py.daemon.scheduler import FixedRateScheduler
from firmware_py.daemon.telemetry import TelemetryPublisher
from firmware_py.persistence.checkpoint_store import CheckpointStore
from firmware_py.persistence.health import Health, HealthPolicy, judge
from firmware_py.persistence.weights_file import RbfWeights, gain_estimate_of
from firmware_py.scenario.spec import Resolved, load_scenario
from hal.errors import HalError
from hal.interface import WheelDrives

__all__ = ["ControlDaemon", "RUN_LOG_COLUMNS", "RunLog", "read_run_log", "resolve_for_daemon"]

log = logging.getLogger("rbfbot.daemon")

RUN_LOG_MAGIC = b"RBFBOTLOG1 "
#: Columns of the full-rate run log, units in the names; ``state`` is the index into
#: :data:`STATE_CODES`.
RUN_LOG_COLUMNS = ("t_s", "k", "period_s", "x_m", "y_m", "theta_rad", "x_ref_m", "y_ref_m",
                   "v_m_s", "w_rad_s", "vd_m_s", "wd_rad_s", "tau_r_nm", "tau_l_nm",
                   "weight_norm", "state")
STATE_CODES = tuple(s.value for s in SafetyState)
#: After a second stop request the process exits within this long even if the zero-torque
#: write hangs, s.
EMERGENCY_EXIT_S = 0.5
#: Bits of a classic CAN frame with 8 data bytes and worst-case stuffing (PROTOCOL.md).
CAN_FRAME_BITS_MAX = 135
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


# --------------------------------------------------------------------------- run log


class RunLog:
    """Full-rate log: rows go into a preallocated chunk written out when full."""

    def __init__(self, path: Path, rate_hz: float, chunk_rows: int = 512) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        header = {"columns": list(RUN_LOG_COLUMNS), "rate_hz": rate_hz,
                  "states": list(STATE_CODES), "dtype": "<f8"}
        self._fh.write(RUN_LOG_MAGIC + json.dumps(header).encode() + b"\n")
        self._buf = np.zeros((chunk_rows, len(RUN_LOG_COLUMNS)), dtype="<f8")
        self._n = 0
        self.rows = 0

    def add(self, row: tuple[float, ...]) -> None:
        self._buf[self._n] = row
        self._n += 1
        self.rows += 1
        if self._n == self._buf.shape[0]:
            self.flush()

    def flush(self) -> None:
        if self._fh is not None and self._n:
            self._buf[: self._n].tofile(self._fh)
            self._fh.flush()
        self._n = 0

    def close(self) -> None:
        if self._fh is not None:
            self.flush()
            self._fh.close()
            self._fh = None


def read_run_log(path: Path | str) -> tuple[dict[str, Any], np.ndarray]:
    """(header, rows) of a run log written by :class:`RunLog`."""
    data = Path(path).read_bytes()
    if not data.startswith(RUN_LOG_MAGIC):
        raise ValueError(f"{path}: not an rbfbot run log")
    end = data.index(b"\n")
    header = json.loads(data[len(RUN_LOG_MAGIC):end])
    body = np.frombuffer(data[end + 1:], dtype="<f8")
    ncol = len(header["columns"])
    rows = body[: (body.size // ncol) * ncol].reshape(-1, ncol)
    return header, rows


# --------------------------------------------------------------------------- checkpoints


class _CheckpointWriter:
    """Saves weight generations in a worker thread, so fsync never stalls the loop.

    ``submit`` hands one snapshot over (one save runs and one more may wait; a snapshot
    beyond that is skipped and counted);
    ``save_now`` waits for the worker and saves in the calling thread.
    """

    def __init__(self, store: CheckpointStore, threaded: bool) -> None:
        self.store = store
        self.threaded = threaded
        self.written = 0
        self.errors = 0
        self.skipped = 0
        self.last_path: Path | None = None
        self.last_error = ""
        self._q: queue.Queue[RbfWeights | None] = queue.Queue(maxsize=1)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def _save(self, w: RbfWeights) -> Path | None:
        with self._lock:
            try:
                path = self.store.save(w)
            except Exception as exc:  # OSError, WeightsError, or a bug: the worker survives
                self.errors += 1
                self.last_error = str(exc)
                log.error("checkpoint failed: %s", exc)
                return None
            self.written += 1
            self.last_path = path
            log.info("checkpoint %s (update_count=%d)", path.name, w.update_count)
            return path

    def _work(self) -> None:
        while True:
            w = self._q.get()
            try:
                if w is None:
                    return
                self._save(w)
            finally:
                self._q.task_done()

    def submit(self, w: RbfWeights) -> bool:
        if not self.threaded:
            return self._save(w) is not None
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name="rbfbot-checkpoint",
                                            daemon=True)
            self._thread.start()
        try:
            self._q.put_nowait(w)
        except queue.Full:
            self.skipped += 1
            return False
        return True

    def save_now(self, w: RbfWeights) -> Path | None:
        self.drain()
        return self._save(w)

    def drain(self) -> None:
        if self._thread is not None:
            self._q.join()

    def close(self) -> None:
        if self._thread is not None:
            self._q.join()
            self._q.put(None)
            self._thread.join(timeout=10.0)
            self._thread = None


# --------------------------------------------------------------------------- the daemon


@dataclass(slots=True)
class _Errors:
    ex: float = 0.0
    ey: float = 0.0
    dist: float = 0.0
    eth: float = 0.0
    ev: float = 0.0
    ew: float = 0.0


def _gain_estimate(rbf: Any) -> dict[str, float] | None:
    """rho_hat of the RBF law (effective mass and yaw inertia over the nominal robot's),
    or None when the law does not learn the input gain."""
    rho = getattr(rbf, "gain_estimate", None)
    if rho is None or not getattr(rbf.cfg, "gain_adapt", False):
        return None
    return {"rho_v": float(rho[0]), "rho_w": float(rho[1])}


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
        self.truth = truth
        self.exit_hook = exit_hook or os._exit
        self.bus_bitrate = bus_bitrate
        self._bus_prev = (math.nan, 0)
        self.period_s = res.period_s
        ctrl = res.controller
        self.stack = ControlStack(ctrl, res.nominal)
        self._laws: dict[str, KinematicLaw] = {
            name: make_kinematic(name, ctrl) for name in KINEMATIC_LAWS}
        self._laws[ctrl.kinematic] = self.stack.kinematic
        self.control = ControlCycle(self.stack, res.scenario.start.pose_rad,
                                  res.scenario.reference)
        self.odo = self.control.odo
        self.rs = self.control.rs
        self.shape = res.network_shape()
        self.sched = FixedRateScheduler(self.period_s, self.clock, cfg.stats_window)
        self.supervisor = SafetySupervisor(cfg.safety,
                                           torque_limit_nm=self.stack.torque_limit_nm)
        self._figures = LoopFigures(self.period_s)
        self.store = CheckpointStore(cfg.weights_path(), keep=cfg.keep_generations)
        self._ckpt = _CheckpointWriter(self.store, checkpoint_thread)
        self.telemetry: TelemetryPublisher | None = None
        self.commands: CommandServer | None = None
        if sockets:
            self.telemetry = TelemetryPublisher(cfg.telemetry_socket_path(), cfg.socket_group)
            self.commands = CommandServer(cfg.command_socket_path(), self._handle,
                                          cfg.socket_group, prepare=self.prepare_request)
        self.gc: GcInSlack | None = None
        self.realtime_report: dict[str, list[str]] = {"applied": [], "refused": []}
        self.run_log: RunLog | None = None
        # loop state
        self.seq = 0
        self.t_ctrl = 0.0
        self.tau = (0.0, 0.0)
        self._err = _Errors()
        # what :attr:`err` needs of the latest cycle beyond the pose and the reference
        self._err_vd = self._err_wd = 0.0
        self._err_allowed = False
        self._err_stale = False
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
        #: Checkpoints not written because the weights were not worth keeping.
        self.checkpoints_refused = 0
        self._stop_requests = 0
        #: Longest feedback age [s] seen in a RUNNING cycle, per wheel.
        self.feedback_age_max_s = [0.0, 0.0]
        self._exit_thread: threading.Thread | None = None
        self._write_lock = threading.Lock()
        self._exiting = False
        self._t_start = math.nan
        self._faults_logged = 0
        self._rms_sum = 0.0
        self._rms_n = 0
        self._rms_t0 = 0.0
        self.rms_trend: deque[float] = deque(maxlen=cfg.rms_trend_len)
        self._next_telemetry = -math.inf
        self._last_ckpt_t = math.nan
        self.warm_start_from: str | None = None
        self._created_unix_s = time.time()
        # reference and task
        self.mode = "follow"
        self.target = res.scenario.name
        self.law = ctrl.kinematic
        if cfg.task == "hold":
            self._set_hold(*res.scenario.start.pose_rad[:2], "hold start pose")

    # ------------------------------------------------------------------ tasks

    def _use_law(self, name: str) -> None:
        law = self._laws[name]
        law.reset()
        self.stack.kinematic = law
        self.law = name

    def _set_reference(self, spec: ReferenceSpec, law: str, mode: str, target: str) -> None:
        self.control.set_reference(spec, self.t_ctrl)
        self.mode, self.target = mode, target
        self._use_law(law)

    def _set_hold(self, x: float, y: float, target: str, mode: str = "hold") -> None:
        self._set_reference(ReferenceSpec(kind="setpoint", centre=(x, y)), "positioning_pd",
                            mode, target)

    def _handle(self, req: Request) -> dict[str, Any]:
        """Command-socket handler (runs in the loop's slack); every command and its answer
        is logged."""
        if isinstance(req, StatusRequest):
            return {"status": self.snapshot()}
        reply = self._command(req)
        state = self.supervisor.state.value
        reply = {"state": state, "mode": self.mode, "target": self.target, **reply}
        log.info("command %s -> %s", req, {k: v for k, v in reply.items() if k != "status"})
        return reply

    def _command(self, req: Request) -> dict[str, Any]:
        sup = self.supervisor
        now = self.clock.now()
        if isinstance(req, RearmRequest):
            why = sup.request_rearm(now, self.drives.state)
            if why is not None:
                return {"ok": False, "error": f"cannot re-arm: {why}"}
            self._rearm(req.pose)
            if sup.state is not _RUNNING:
                last = sup.last_fault
                return {"ok": False, "error": "re-arm failed: " + (
                    last.message if last is not None else sup.state.value)}
            return {"ok": True}
        if isinstance(req, DisarmRequest):
            if not sup.disarm(now):
                return {"ok": False, "error": f"nothing to disarm in state {sup.state.value}"}
            self._write_zero_and_idle()
            return {"ok": True}
        moving = isinstance(req, GotoRequest | FollowRequest | ReadyFollow)
        if moving and sup.state is not SafetyState.RUNNING:
            hint = ("rbfbot ctl rearm" if sup.state in (SafetyState.FAULT, SafetyState.SAFE_STOP)
                    else "wait for RUNNING")
            return {"ok": False, "error": f"cannot move in state {sup.state.value}: the drives "
                                          f"are not armed ({hint})"}
        if isinstance(req, GotoRequest):
            self._set_hold(req.x, req.y, f"goto ({req.x:g}, {req.y:g})", mode="goto")
        elif isinstance(req, StopRequest):
            self._set_hold(self.odo.x, self.odo.y, "stopped")
        elif isinstance(req, ReadyFollow):
            self._set_reference(req.reference, req.kinematic, "follow", req.name)
        elif isinstance(req, FollowRequest):
            if req.reference is None:  # a server without prepare_request: refuse, never
                return {"ok": False, "error": "follow by name is not prepared"}  # read here
            spec = req.reference
            law = "positioning_pd" if spec.kind == "setpoint" else self.res.controller.kinematic
            self._set_reference(spec, law, "follow", f"reference {spec.kind}")
        return {"ok": True}

    def prepare_request(self, req: Request) -> Request:
        """In the command server's thread: a ``follow`` by scenario name becomes a
        :class:`ReadyFollow` (file reading stays off the loop). Only names from the config
        folders, or paths inside them, are followed; the reply never quotes the file.

        Raises:
            RequestError: the scenario is not allowed or not valid.
        """
        if not isinstance(req, FollowRequest) or not req.scenario:
            return req
        name = req.scenario
        try:
            path = cfgmod.resolve(name, "scenario")
            real = path.resolve()
            allowed = [d.resolve() for d in cfgmod.config_dirs()]
            if not any(real.is_relative_to(d) for d in allowed):
                raise RequestError(f"follow: {cfgmod.short(name)} is outside the config "
                                   "folders; give a scenario name (rbfbot scenario --help)")
            other = load_scenario(str(path))
        except cfgmod.ConfigError as exc:
            log.warning("follow %r refused: %s", name[:200], exc)
            where = f" (key {exc.key})" if exc.key else ""
            raise RequestError(f"follow: scenario {cfgmod.short(name)} cannot be used"
                               f"{where}; the daemon's log says why") from None
        return ReadyFollow(other.scenario.reference, other.controller.kinematic,
                           other.scenario.name)

    def _rearm(self, pose: tuple[float, float, float] | None = None) -> None:
        """Arm again (state ARMING already); the odometry restarts from ``pose`` (x m, y m,
        theta deg), or the start pose, when it was held after an encoder discontinuity or
        when ``pose`` is given."""
        if self.supervisor.release_odometry() or pose is not None:
            self._settle_errors()  # err stays that of the last cycle until the next one
            x, y, th = pose if pose is not None else self.res.scenario.start.pose
            self.odo.reset((x, y, math.radians(th)))
            log.warning("odometry reset to (%.3f m, %.3f m, %.1f deg)", x, y, th)
        self._arm()
        self.sched.restart()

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
        n = min(len(self.rms_trend), max(1, math.ceil(policy.window_s / self.cfg.rms_window_s)))
        if n:
            rms = math.sqrt(sum(v * v for v in list(self.rms_trend)[-n:]) / n)
            window = n * self.cfg.rms_window_s
        elif self._rms_n:  # a short run: the RMS window in progress
            rms = math.sqrt(self._rms_sum / self._rms_n)
            window = max(self.t_ctrl - self._rms_t0, self.period_s)
        else:
            return None
        recent = now - self._last_running_s <= max(0.5, 10.0 * self.period_s)
        state = "RUNNING" if recent else self.supervisor.state.value
        faults = sum(1 for f in self.supervisor.faults if f.t_s >= now - window)
        return Health(state, rms, self.weight_norm, faults, window)

    def _policy(self) -> HealthPolicy:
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
        try:
            found = self.store.load_newest(shape, self._policy())
        except OSError as exc:
            log.warning("cold start: cannot read checkpoints in %s: %s", self.store.folder, exc)
            return None
        for rej in self.store.last_rejections:
            log.warning("checkpoint %s rejected (%s): %s", rej.path.name, rej.code, rej.reason)
        if found is None:
            log.warning("cold start: no valid checkpoint in %s; the RBF weights start at %g",
                        self.store.folder, self.res.controller.rbf.initial_weight)
            return None
        w, path = found
        rbf.load_weights(np.array(w.weights), w.update_count)
        rho = gain_estimate_of(w)
        if rho is not None:
            rbf.load_gain_estimate(*rho)
        self._created_unix_s = w.created_unix_s
        self.warm_start_from = path.name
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
        why = judge(health, replace(self._policy(), require_record=True))
        if why is not None:
            self.checkpoints_refused += 1
            self._last_ckpt_t = self.clock.now()
            log.warning("checkpoint skipped, not worth keeping: %s", why)
            return False
        w = self.current_weights(health)
        if w is None:
            return False
        if not np.all(np.isfinite(w.weights)):
            log.error("checkpoint skipped: the weights are not finite")
            return False
        self._last_ckpt_t = self.clock.now()
        if wait:
            return self._ckpt.save_now(w) is not None
        return self._ckpt.submit(w)

    @property
    def checkpoints_written(self) -> int:
        return self._ckpt.written

    @property
    def last_checkpoint(self) -> Path | None:
        return self._ckpt.last_path

    # ------------------------------------------------------------------ start / stop

    def start(self) -> bool:
        """Connect, warm-start, arm (through the supervisor's states), open the sockets and
        the run log, anchor the schedule. False when the drives could not be connected
        (state SAFE_STOP, exit status 1) or armed (state FAULT/SAFE_STOP per recovery)."""
        sup, now = self.supervisor, self.clock.now
        self._t_start = now()
        if self.telemetry is not None:
            self.telemetry.open()
        if self.commands is not None:
            self.commands.open()
        if self.cfg.run_log:
            self.run_log = RunLog(Path(self.cfg.run_log), self.cfg.rate_hz)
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
            if waiting and t - self._t_start < self.cfg.connect_wait_s:
                if self.connect_attempts == 1 or self.connect_attempts % 20 == 0:
                    log.warning("waiting for the drives (%s); retrying for %g s more. Is "
                                "the SIL target running (rbfbot sim ...), or the drives "
                                "powered and on the bus?", exc,
                                self.cfg.connect_wait_s - (t - self._t_start))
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
        self._last_ckpt_t = self.clock.now()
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
            self._write_zero_and_idle()
            return False
        sup.armed(self.clock.now(), self.drives.state.stats.bus_errors)
        log.info("armed: RUNNING at %g Hz (%s)", self.cfg.rate_hz,
                 "lockstep" if self.lockstep else "free-running")
        return True

    def _write_zero_and_idle(self, write_zero: bool = True) -> None:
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
            self._write_zero_and_idle()
        if self.started:
            errors = self._ckpt.errors
            self.checkpoint(wait=True)
            if self._ckpt.errors > errors:
                log.error("the final checkpoint failed: %s", self._ckpt.last_error)
                self.exit_code = self.exit_code or 1
        self._ckpt.close()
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
            self._write_zero_and_idle(write_zero=not wrote)
        if lockstep:
            try:
                drives.sync(seq)
            except HalError as exc:
                self._io_fault(now, FaultKind.BUS_ERROR, f"sync failed: {exc}")
                if sup.idle_pending:
                    self._write_zero_and_idle()
        self.seq = seq + 1
        self._track(o.vd, o.wd, allowed)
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

    def _track(self, vd: float, wd: float, allowed: bool) -> None:
        """The tracking error of this cycle: its distance goes into the RMS trend now; the
        rest of :attr:`err` is worked out when it is read (telemetry), from what it needs
        kept here."""
        odo, rs = self.odo, self.rs
        dist = math.hypot(rs.x - odo.x, rs.y - odo.y)
        self._err_vd, self._err_wd, self._err_allowed = vd, wd, allowed
        self._err_stale = True
        if math.isfinite(dist):
            self._rms_sum += dist * dist
            self._rms_n += 1
        if self.t_ctrl - self._rms_t0 >= self.cfg.rms_window_s and self._rms_n:
            self.rms_trend.append(math.sqrt(self._rms_sum / self._rms_n))
            self._rms_sum, self._rms_n, self._rms_t0 = 0.0, 0, self.t_ctrl

    @property
    def err(self) -> _Errors:
        """The tracking errors of the latest cycle (pose against the reference sample, and
        body speeds against the kinematic law's targets; zero while not driving)."""
        return self._settle_errors() if self._err_stale else self._err

    def _settle_errors(self) -> _Errors:
        """Work out :attr:`err` from the pose and reference sample of the latest cycle
        (call it before anything moves them between cycles)."""
        odo, rs, e = self.odo, self.rs, self._err
        if self._err_stale:
            e.ex, e.ey = rs.x - odo.x, rs.y - odo.y
            e.dist = math.hypot(e.ex, e.ey)
            e.eth = (math.remainder(rs.heading - odo.theta, 2.0 * math.pi)
                     if rs.speed > 1e-9 else 0.0)
            e.ev, e.ew = ((self._err_vd - odo.v, self._err_wd - odo.w) if self._err_allowed
                          else (0.0, 0.0))
            self._err_stale = False
        return e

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
        if (cfg.run_for_s > 0.0 and now - self._t_start >= cfg.run_for_s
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
            self._rearm()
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
        if (interval > 0.0 and now - self._last_ckpt_t >= interval and self.stack.rbf
                is not None and sched.slack_s() > margin):
            self.checkpoint()
        if self.gc is not None:
            self.gc.collect_in_slack(sched.slack_s())

    # ------------------------------------------------------------------ telemetry

    def _bus_load(self, now: float) -> dict[str, float | None]:
        """Frames per second (sent + received) since the previous snapshot and, on CAN with
        a known bitrate, the bus load it means at most: :data:`CAN_FRAME_BITS_MAX` bits per
        frame (an 8-byte classic frame with worst-case bit stuffing), in percent."""
        st = self.drives.state.stats
        frames = st.sent + st.received
        t_prev, f_prev = self._bus_prev
        self._bus_prev = (now, frames)
        if not math.isfinite(t_prev) or now <= t_prev:
            return {"frames_per_s": None, "load_pct_max": None}
        rate = (frames - f_prev) / (now - t_prev)
        load = (100.0 * rate * CAN_FRAME_BITS_MAX / self.bus_bitrate
                if self.bus_bitrate else None)
        return {"frames_per_s": rate, "load_pct_max": load}

    def _warnings(self, bus: dict[str, Any]) -> list[str]:
        """Short lines for what an operator should look at (the monitor highlights them)."""
        sup, out = self.supervisor, []
        if sup.state is SafetyState.CONNECTING and self.connect_error:
            out.append(f"waiting for the drives: {self.connect_error}")
        if sup.odometry_hold:
            out.append("encoder discontinuity: odometry held until rearm")
        if bus.get("dropped"):
            out.append(f"{bus['dropped']} frames dropped")
        if bus.get("malformed"):
            out.append(f"{bus['malformed']} malformed frames")
        limit = self.cfg.safety.max_consecutive_overruns
        run = self.sched.stats.consecutive_overruns
        if not self.lockstep and limit and run * 2 >= limit:
            out.append(f"{run} overruns in a row (fault at {limit + 1})")
        if sup.state in (SafetyState.FAULT, SafetyState.SAFE_STOP) and not sup.stop_requested:
            out.append("not driving: rbfbot ctl rearm when the cause is gone")
        return out

    @property
    def weight_norm(self) -> float:
        return self.stack.rbf.weight_norm if self.stack.rbf is not None else 0.0

    def snapshot(self) -> dict[str, Any]:
        """The status snapshot published on the telemetry socket (plain data; see the
        module doc of :mod:`firmware_py.daemon.telemetry`)."""
        now = self.clock.now()
        st = self.sched.stats
        loop = st.summary()
        per = loop["period_s"]
        mean = per["mean"]
        sup, odo, rs, e = self.supervisor, self.odo, self.rs, self.err
        ds = self.drives.state
        drives = []
        for i in (0, 1):
            s, f = ds.status[i], ds.feedback[i]
            drives.append({"wheel": _WHEELS[i], "axis_state": s.axis_state,
                           "axis_error": s.axis_error, "heartbeat_age_s": now - s.stamp_s,
                           "feedback_age_s": f.age_s(now),
                           "feedback_age_max_s": self.feedback_age_max_s[i],
                           "pos_turns": f.pos_turns,
                           "vel_turns_s": f.vel_turns_s,
                           "bus_voltage_v": ds.electrical[i].bus_voltage_v,
                           "iq_measured_a": ds.electrical[i].iq_measured_a})
        rbf = self.stack.rbf
        last = sup.last_fault
        tr = sup.last_transition
        snap: dict[str, Any] = {
            "v": 1, "t_s": now, "uptime_s": now - self._t_start, "wall_unix_s": time.time(),
            "pid": os.getpid(),
            "state": sup.state.value, "mode": self.mode, "target": self.target,
            "scenario": self.res.scenario.name, "torque_law": self.res.controller.torque,
            "kinematic_law": self.law,
            "lockstep": self.lockstep,
            "loop": {**loop, "rate_hz": self.cfg.rate_hz,
                     "measured_rate_hz": 1.0 / mean if mean and mean > 0.0 else None,
                     "jitter_s": per["std"]},
            "drives": drives, "bus": {**ds.stats.as_dict(), **self._bus_load(now)},
            "pose": {"x_m": odo.x, "y_m": odo.y, "theta_rad": odo.theta},
            "reference": {"x_m": rs.x, "y_m": rs.y, "theta_rad": rs.heading,
                          "v_m_s": rs.speed, "w_rad_s": rs.turn_rate},
            "errors": {"ex_m": e.ex, "ey_m": e.ey, "pos_m": e.dist, "theta_rad": e.eth,
                       "v_m_s": e.ev, "w_rad_s": e.ew},
            "velocity": {"v_m_s": odo.v, "w_rad_s": odo.w, "vd_m_s": self.stack.out.vd,
                         "wd_rad_s": self.stack.out.wd},
            "torque": {"r_nm": self.tau[0], "l_nm": self.tau[1],
                       "limit_nm": self.stack.torque_limit_nm},
            "rbf": None if rbf is None else {"weight_norm": rbf.weight_norm,
                                             "update_count": rbf.update_count,
                                             "gain_estimate": _gain_estimate(rbf)},
            "rms_err_m": {"window_s": self.cfg.rms_window_s,
                          "last": self.rms_trend[-1] if self.rms_trend else None,
                          "trend": list(self.rms_trend)},
            "checkpoint": {"age_s": now - self._last_ckpt_t,
                           "last": self._ckpt.last_path.name if self._ckpt.last_path else None,
                           "written": self._ckpt.written, "errors": self._ckpt.errors,
                           "refused_unhealthy": self.checkpoints_refused,
                           "warm_start_from": self.warm_start_from,
                           "dir": str(self.store.folder)},
            "faults": {"count": sup.fault_count, "rearms": sup.rearms,
                       "io_errors": self.io_errors, "rate_violations": sup.too_fast,
                       "last": last.as_dict() if last is not None else None,
                       "last_age_s": now - last.t_s if last is not None else None},
            "state_since_s": sup.state_since_s,
            "state_reason": tr[3] if tr is not None else "",
            "odometry_hold": sup.odometry_hold,
            "connect": {"attempts": self.connect_attempts, "error": self.connect_error},
            "late_lockstep_cycles": self.late_lockstep_cycles,
            "warnings": self._warnings(ds.stats.as_dict()),
            "telemetry": self.telemetry.stats() if self.telemetry is not None else None,
            "realtime": self.realtime_report,
        }
        if self.truth is not None:
            x, y, th = self.truth()
            snap["truth"] = {"x_m": x, "y_m": y, "theta_rad": th}
        return snap

