"""Scenario runner: the control loop in lockstep with a plant, through a WheelDrives backend.

Each period k (t = k dt): read (``drives.poll``) -> odometry -> reference -> control step ->
write (``send_torques``) -> ``sync`` (the plant advances dt). Deterministic: the same
scenario gives the same numbers, bit for bit, on the in-process backend.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py import weights_file
from firmware_py.controller import ControlStack
from firmware_py.daemon.clock import MonotonicClock
from firmware_py.daemon.scheduler import FixedRateScheduler
from firmware_py.metrics import summarise
from firmware_py.odometry import Odometry
from firmware_py.positioning_pd import PositioningPd
from firmware_py.references import Reference, RefSample
from firmware_py.scenario import Resolved
from hal.inprocess import InProcessDrives
from hal.interface import LEFT, RIGHT, WheelDrives
from sim_target.plant import Plant

#: Time-series columns, with units in the names.
COLUMNS = ("t_s", "x_m", "y_m", "theta_rad", "x_ref_m", "y_ref_m", "ex_m", "ey_m",
           "v_m_s", "w_rad_s", "vd_m_s", "wd_rad_s", "tau_r_nm", "tau_l_nm", "e_s_m",
           "e_theta_rad", "weight_norm", "x_true_m", "y_true_m", "theta_true_rad")
TRUTH_COLUMNS = ("x_true_m", "y_true_m", "theta_true_rad")


@dataclass
class RunResult:
    resolved: Resolved
    torque_law: str
    data: np.ndarray  # (steps, len(COLUMNS)), full rate
    summary: dict[str, Any]
    stack: ControlStack
    has_truth: bool
    wall_s: float

    def col(self, name: str) -> np.ndarray:
        return self.data[:, COLUMNS.index(name)]

    def columns(self) -> dict[str, np.ndarray]:
        names = COLUMNS if self.has_truth else tuple(c for c in COLUMNS if c not in TRUTH_COLUMNS)
        return {c: self.col(c) for c in names}

    def weights(self, meta: dict[str, str] | None = None) -> weights_file.RbfWeights:
        rbf = self.stack.rbf
        if rbf is None:
            raise ValueError("this run has no RBF network")
        now = time.time()
        return weights_file.RbfWeights(
            weights=rbf.weights.copy(), centres=rbf.centres.copy(),
            widths=np.array(self.resolved.controller.rbf.widths, dtype=float),
            fingerprint=self.resolved.fingerprint(), update_count=rbf.update_count,
            created_unix_s=now, saved_unix_s=now,
            meta=dict(meta or {"scenario": self.resolved.scenario.name}))

    def write(self, out_dir: Path, fmt: str = "csv") -> Path:
        """Decimated time series (CSV with units in the header) and summary.json."""
        out_dir.mkdir(parents=True, exist_ok=True)
        cols = self.columns()
        dec = self.resolved.scenario.output_decimation
        names = list(cols)
        arr = np.column_stack([cols[c][::dec] for c in names])
        if fmt == "parquet":
            import pyarrow as pa  # optional
            import pyarrow.parquet as pq

            path = out_dir / "timeseries.parquet"
            pq.write_table(pa.table({c: arr[:, i] for i, c in enumerate(names)}), path)
        else:
            path = out_dir / "timeseries.csv"
            np.savetxt(path, arr, delimiter=",", header=",".join(names), comments="",
                       fmt="%.9g")
        (out_dir / "summary.json").write_text(json.dumps(self.summary, indent=2) + "\n")
        return path


def make_inprocess(res: Resolved) -> tuple[Plant, InProcessDrives]:
    sc = res.scenario
    plant = Plant(res.true_robot, sc.plant, sc.events, sc.start.pose_rad, sc.start.velocity,
                  sc.encoder)
    return plant, InProcessDrives(plant, res.period_s)


def run_loop(res: Resolved, drives: WheelDrives, stack: ControlStack,
             truth: Callable[[], tuple[float, float, float]] | None = None,
             on_step: Callable[[int], None] | None = None, realtime: bool = False,
             timing: dict[str, Any] | None = None) -> np.ndarray:
    """The fixed-period loop; returns the full-rate record.

    Lockstep (default): time is k dt, each cycle waits for the feedback of the previous
    sync and the control step gets the nominal dt. Real time: the daemon's
    :class:`~firmware_py.daemon.scheduler.FixedRateScheduler` on the monotonic clock
    (absolute deadlines, an overrun counted and its missed deadlines skipped, phase kept),
    feedback polled without blocking, and the control step gets the measured period;
    ``timing`` receives the scheduler's counts and period statistics.
    """
    sc = res.scenario
    dt = res.period_s
    n = int(round(sc.duration_s / dt))
    rec = np.full((n, len(COLUMNS)), np.nan)
    ref = Reference(sc.reference)
    rs = RefSample()
    odo = Odometry(res.nominal.wheel_radius_m, res.nominal.track_width_m, sc.start.pose_rad)
    kin = stack.kinematic
    rbf = stack.rbf
    fb = drives.state.feedback
    sched = FixedRateScheduler(dt, MonotonicClock(0.0), max(16, n)) if realtime else None
    t0 = time.monotonic()
    k = 0
    while k < n:
        if sched is not None:
            info = sched.wait_next()
            k = info.k
            if k >= n:
                break
            t = info.now_s - sched.t0_s
            step_dt = info.measured_period_s
            drives.poll(t)
        else:
            t = k * dt
            step_dt = dt
            drives.wait_feedback(t, k, 1.0)
        odo.update(fb[RIGHT].pos_turns, fb[LEFT].pos_turns, fb[RIGHT].vel_turns_s,
                   fb[LEFT].vel_turns_s)
        ref.sample(t, rs)
        o = stack.step(odo.x, odo.y, odo.theta, odo.v, odo.w, rs, step_dt)
        drives.send_torques(o.tau_r, o.tau_l)
        row = rec[k]
        row[0:14] = (t, odo.x, odo.y, odo.theta, rs.x, rs.y, rs.x - odo.x, rs.y - odo.y,
                     odo.v, odo.w, o.vd, o.wd, o.tau_r, o.tau_l)
        if isinstance(kin, PositioningPd):
            row[14], row[15] = kin.e_s, kin.e_theta
        else:
            row[14], row[15] = kin.e_x, kin.e_theta
        row[16] = rbf.weight_norm if rbf is not None else 0.0
        if truth is not None:
            row[17:20] = truth()
        if sched is None:
            drives.sync(k)
        if on_step is not None:
            on_step(k)
        k += 1
    if timing is not None:
        timing["wall_s"] = time.monotonic() - t0
        if sched is not None:
            st = sched.stats
            timing["overruns"] = st.overruns
            timing["missed"] = st.missed
            timing["period_ms"] = {key: v * 1e3 for key, v in st.period.summary().items()}
    if realtime:  # rows of skipped cycles stay NaN: drop them
        rec = rec[~np.isnan(rec[:, 0])]
    return rec


def run_scenario(res: Resolved, torque: str | None = None, kinematic: str | None = None,
                 initial_weights: weights_file.RbfWeights | None = None,
                 drives: WheelDrives | None = None, realtime: bool = False) -> RunResult:
    """Run one scenario; in-process unless a connected, armed ``drives`` is given."""
    res = res.with_laws(torque, kinematic)
    stack = ControlStack(res.controller, res.nominal, res.true_robot,
                         res.scenario.plant.offset_terms)
    if initial_weights is not None:
        if stack.rbf is None:
            raise ValueError("initial weights given but the torque law is not rbf")
        rbf = stack.rbf
        weights_file.check_fits(initial_weights, rbf.weights.shape[0], 2, 2,
                                centres=rbf.centres,
                                widths=np.array(res.controller.rbf.widths, dtype=float))
        rbf.load_weights(initial_weights.weights, initial_weights.update_count)
    truth = None
    if drives is None:
        plant, drives = make_inprocess(res)
        drives.connect(1.0)
        drives.arm(1.0)

        def truth() -> tuple[float, float, float]:
            return plant.pose

    t0 = time.perf_counter()
    timing: dict[str, Any] = {}
    rec = run_loop(res, drives, stack, truth, realtime=realtime, timing=timing)
    wall = time.perf_counter() - t0
    has_truth = truth is not None
    names = COLUMNS if has_truth else tuple(c for c in COLUMNS if c not in TRUTH_COLUMNS)
    cols = {c: rec[:, COLUMNS.index(c)] for c in names}
    summary = summarise(cols, res.scenario.metrics, res.scenario.events, res.scenario.duration_s)
    summary = {"scenario": res.scenario.name, "torque_law": res.controller.torque,
               "kinematic_law": res.controller.kinematic,
               "control_rate_hz": res.scenario.control_rate_hz,
               "duration_s": res.scenario.duration_s, "warm_start": initial_weights is not None,
               "realtime": realtime, "overruns": int(timing.get("overruns", 0)),
               "drive_stats": drives.state.stats.as_dict(),
               **summary, "wall_s": wall,
               "step_cost_us": wall / max(1, rec.shape[0]) * 1e6}
    if realtime:
        summary["missed_cycles"] = int(timing.get("missed", 0))
        summary["period_ms"] = timing.get("period_ms")
    if stack.rbf is not None:
        summary["final_weight_norm"] = stack.rbf.weight_norm
        summary["update_count"] = stack.rbf.update_count
    if not math.isfinite(summary["rms_pos_err_m"]):
        summary["diverged"] = True
    return RunResult(res, res.controller.torque, rec, summary, stack, has_truth, wall)
