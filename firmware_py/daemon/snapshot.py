"""The control daemon's status snapshot: what it publishes on the telemetry socket.

A snapshot is plain data (see :mod:`firmware_py.daemon.telemetry` for how it is sent, and
``rbfbot monitor`` for how it is shown): state and task, loop rate and jitter, the drives
(axis state, feedback age, bus voltage, current), the bus statistics and load, pose,
reference, tracking errors, speeds, torques, the RBF network (weight norm, update count,
rho_hat), the RMS error trend, checkpoints, faults, and short warnings for the operator.
It is built in the loop's slack, at the telemetry rate and on a ``status`` command.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from firmware_py.daemon.safety import SafetyState

if TYPE_CHECKING:
    from firmware_py.daemon.loop import ControlDaemon

__all__ = ["CAN_FRAME_BITS_MAX", "StatusSnapshot", "gain_estimate"]

#: Bits of a classic CAN frame with 8 data bytes and worst-case stuffing (PROTOCOL.md).
CAN_FRAME_BITS_MAX = 135
_WHEELS = ("right", "left")


def gain_estimate(rbf: Any) -> dict[str, float] | None:
    """rho_hat of the RBF law (effective mass and yaw inertia over the nominal robot's),
    or None when the law does not learn the input gain."""
    rho = getattr(rbf, "gain_estimate", None)
    if rho is None or not getattr(rbf.cfg, "gain_adapt", False):
        return None
    return {"rho_v": float(rho[0]), "rho_w": float(rho[1])}


class StatusSnapshot:
    """Builds the snapshots of ``daemon``; keeps the bus frame count of the previous one
    (for the frame rate between them).

    Args:
        daemon: the daemon described.
        bus_bitrate: CAN bitrate, bit/s, for the bus load (None: not CAN).
        truth: optional callable giving the true pose (x m, y m, theta rad).
    """

    def __init__(self, daemon: ControlDaemon, bus_bitrate: float | None = None,
                 truth: Callable[[], tuple[float, float, float]] | None = None) -> None:
        self._daemon = daemon
        self.bus_bitrate = bus_bitrate
        self.truth = truth
        self._bus_prev = (math.nan, 0)

    def _bus_load(self, now: float) -> dict[str, float | None]:
        """Frames per second (sent + received) since the previous snapshot and, on CAN with
        a known bitrate, the bus load it means at most: :data:`CAN_FRAME_BITS_MAX` bits per
        frame (an 8-byte classic frame with worst-case bit stuffing), in percent."""
        st = self._daemon.drives.state.stats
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
        d = self._daemon
        sup, out = d.supervisor, []
        if sup.state is SafetyState.CONNECTING and d.connect_error:
            out.append(f"waiting for the drives: {d.connect_error}")
        if sup.odometry_hold:
            out.append("encoder discontinuity: odometry held until rearm")
        if bus.get("dropped"):
            out.append(f"{bus['dropped']} frames dropped")
        if bus.get("malformed"):
            out.append(f"{bus['malformed']} malformed frames")
        limit = d.cfg.safety.max_consecutive_overruns
        run = d.sched.stats.consecutive_overruns
        if not d.lockstep and limit and run * 2 >= limit:
            out.append(f"{run} overruns in a row (fault at {limit + 1})")
        if sup.state in (SafetyState.FAULT, SafetyState.SAFE_STOP) and not sup.stop_requested:
            out.append("not driving: rbfbot ctl rearm when the cause is gone")
        return out

    def _drives(self, now: float) -> list[dict[str, Any]]:
        """Per wheel: axis state and error, heartbeat and feedback ages, encoder, power."""
        d = self._daemon
        ds = d.drives.state
        drives = []
        for i in (0, 1):
            s, f = ds.status[i], ds.feedback[i]
            drives.append({"wheel": _WHEELS[i], "axis_state": s.axis_state,
                           "axis_error": s.axis_error, "heartbeat_age_s": now - s.stamp_s,
                           "feedback_age_s": f.age_s(now),
                           "feedback_age_max_s": d.feedback_age_max_s[i],
                           "pos_turns": f.pos_turns,
                           "vel_turns_s": f.vel_turns_s,
                           "bus_voltage_v": ds.electrical[i].bus_voltage_v,
                           "iq_measured_a": ds.electrical[i].iq_measured_a})
        return drives

    def build(self) -> dict[str, Any]:
        """The status snapshot, now (plain data)."""
        d = self._daemon
        now = d.clock.now()
        st = d.sched.stats
        loop = st.summary()
        per = loop["period_s"]
        mean = per["mean"]
        sup, odo, rs, e = d.supervisor, d.odo, d.rs, d.tracking.err
        ds = d.drives.state
        drives = self._drives(now)
        stack, task, ck, trend = d.stack, d.task, d.checkpoints, d.tracking.trend
        rbf = stack.rbf
        last = sup.last_fault
        tr = sup.last_transition
        snap: dict[str, Any] = {
            "v": 1, "t_s": now, "uptime_s": now - d.t_start_s, "wall_unix_s": time.time(),
            "pid": os.getpid(),
            "state": sup.state.value, "mode": task.mode, "target": task.target,
            "scenario": d.res.scenario.name, "torque_law": d.res.controller.torque,
            "kinematic_law": task.law,
            "lockstep": d.lockstep,
            "loop": {**loop, "rate_hz": d.cfg.rate_hz,
                     "measured_rate_hz": 1.0 / mean if mean and mean > 0.0 else None,
                     "jitter_s": per["std"]},
            "drives": drives, "bus": {**ds.stats.as_dict(), **self._bus_load(now)},
            "pose": {"x_m": odo.x, "y_m": odo.y, "theta_rad": odo.theta},
            "reference": {"x_m": rs.x, "y_m": rs.y, "theta_rad": rs.heading,
                          "v_m_s": rs.speed, "w_rad_s": rs.turn_rate},
            "errors": {"ex_m": e.ex, "ey_m": e.ey, "pos_m": e.dist, "theta_rad": e.eth,
                       "v_m_s": e.ev, "w_rad_s": e.ew},
            "velocity": {"v_m_s": odo.v, "w_rad_s": odo.w, "vd_m_s": stack.out.vd,
                         "wd_rad_s": stack.out.wd},
            "torque": {"r_nm": d.tau[0], "l_nm": d.tau[1],
                       "limit_nm": stack.torque_limit_nm},
            "rbf": None if rbf is None else {"weight_norm": rbf.weight_norm,
                                             "update_count": rbf.update_count,
                                             "gain_estimate": gain_estimate(rbf)},
            "rms_err_m": {"window_s": d.cfg.rms_window_s,
                          "last": trend[-1] if trend else None,
                          "trend": list(trend)},
            "checkpoint": {"age_s": now - ck.last_t,
                           "last": ck.last_path.name if ck.last_path else None,
                           "written": ck.written, "errors": ck.writer.errors,
                           "refused_unhealthy": ck.refused,
                           "warm_start_from": ck.warm_start_from,
                           "dir": str(ck.store.folder)},
            "faults": {"count": sup.fault_count, "rearms": sup.rearms,
                       "io_errors": d.io_errors, "rate_violations": sup.too_fast,
                       "last": last.as_dict() if last is not None else None,
                       "last_age_s": now - last.t_s if last is not None else None},
            "state_since_s": sup.state_since_s,
            "state_reason": tr[3] if tr is not None else "",
            "odometry_hold": sup.odometry_hold,
            "connect": {"attempts": d.connect_attempts, "error": d.connect_error},
            "late_lockstep_cycles": d.late_lockstep_cycles,
            "warnings": self._warnings(ds.stats.as_dict()),
            "telemetry": d.telemetry.stats() if d.telemetry is not None else None,
            "realtime": d.realtime_report,
        }
        if self.truth is not None:
            x, y, th = self.truth()
            snap["truth"] = {"x_m": x, "y_m": y, "theta_rad": th}
        return snap
