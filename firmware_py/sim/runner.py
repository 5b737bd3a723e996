"""Scenario runner: the control loop in lockstep with a plant, through a WheelDrives backend.

Each period k (t = k dt): read (``drives.poll``) -> odometry -> reference -> control step ->
write (``send_torques``) -> ``sync`` (the plant advances dt). Deterministic: the same
scenario gives the same numbers, bit for bit, on the in-process backend.
"""

from __future__ import annotations

import json
import math
import time
from array import array
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.control.cycle import RECORD_FIELDS, ControlCycle
from firmware_py.control.stack import ControlStack
from firmware_py.core.jsonable import jsonable
from firmware_py.daemon.clock import MonotonicClock
from firmware_py.daemon.scheduler import FixedRateScheduler
from firmware_py.persistence import weights_file
from firmware_py.persistence.health import Health
from firmware_py.sim.metrics import gain_figures, summarise
from firmware_py.sim.scenario import SimScenario
from hal.inprocess import InProcessDrives
from hal.interface import WheelDrives
from sim_target.physics.plant import Plant

TRUTH_COLUMNS = ("x_true_m", "y_true_m", "theta_true_rad")
#: Time-series columns, with units in the names: the control cycle's record row, then the
#: plant's true pose (NaN without one).
COLUMNS = (*RECORD_FIELDS, *TRUTH_COLUMNS)


@dataclass
class RunResult:
    resolved: SimScenario
    torque_law: str
    data: np.ndarray  # (steps, len(COLUMNS)), full rate
    summary: dict[str, Any]
    stack: ControlStack
    has_truth: bool
    wall_s: float
    #: The in-process plant at the end of the run (None over real drives).
    plant: Plant | None = None

    def col(self, name: str) -> np.ndarray:
        return self.data[:, COLUMNS.index(name)]

    def columns(self) -> dict[str, np.ndarray]:
        names = COLUMNS if self.has_truth else tuple(c for c in COLUMNS if c not in TRUTH_COLUMNS)
        return {c: self.col(c) for c in names}

    def weights(self, meta: dict[str, str] | None = None) -> weights_file.RbfWeights:
        rbf, shape = self.stack.rbf, self.resolved.network_shape()
        if rbf is None or shape is None:
            raise ValueError("this run has no RBF network")
        return shape.record(rbf.weights, rbf.update_count,
                            meta={**(meta or {"scenario": self.resolved.scenario.name}),
                                  **self.health().as_meta()},
                            gain_estimate=rbf.gain_estimate if rbf.learns_gain else None)

    def health(self, window_s: float = 10.0) -> Health:
        """The run's health at its end, as a checkpoint records it: the RMS position error
        over the last ``window_s`` (or the whole run), the final weight norm."""
        t = self.col("t_s")
        keep = t >= t[-1] - window_s if t.size else t.astype(bool)
        err2 = self.col("ex_m")[keep] ** 2 + self.col("ey_m")[keep] ** 2
        rms = float(np.sqrt(np.mean(err2))) if err2.size else math.nan
        window = float(t[-1] - t[keep][0]) if t.size else 0.0
        norm = self.stack.rbf.weight_norm if self.stack.rbf is not None else 0.0
        return Health("RUNNING" if math.isfinite(rms) else "DIVERGED", rms, norm, 0,
                      max(window, self.resolved.period_s))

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
        (out_dir / "summary.json").write_text(
            json.dumps(jsonable(self.summary), indent=2, allow_nan=False) + "\n")
        return path


def make_inprocess(res: SimScenario) -> tuple[Plant, InProcessDrives]:
    plant = res.plant.make_plant()
    return plant, InProcessDrives(plant, res.period_s)


def run_loop(res: SimScenario, drives: WheelDrives, stack: ControlStack,
             truth: Callable[[], tuple[float, float, float]] | None = None,
             on_step: Callable[[int], None] | None = None, realtime: bool = False,
             timing: dict[str, Any] | None = None,
             true_params: Callable[[], Any] | None = None,
             truth_buffer: memoryview | None = None) -> np.ndarray:
    """The fixed-period loop; returns the full-rate record.

    Lockstep (default): time is k dt, each cycle waits for the feedback of the previous
    sync and the control step gets the nominal dt. Real time: the daemon's
    :class:`~firmware_py.daemon.scheduler.FixedRateScheduler` on the monotonic clock
    (absolute deadlines, an overrun counted and its missed deadlines skipped, phase kept),
    feedback polled without blocking, and the control step gets the measured period;
    ``timing`` receives the scheduler's counts and period statistics.

    ``truth_buffer``, a live view of the true pose's three float64 (the in-process
    plant's :meth:`~sim_target.physics.plant.Plant.pose_buffer`), is copied instead of
    calling ``truth``. In lockstep with the fused stack (Kanayama + the RBF law) and no
    oracle, a period is :func:`_lockstep_fused`: one compiled control call, the record row
    copied from the control cycle's container (as in the general loop).
    """
    sc = res.scenario
    dt = res.period_s
    n = int(round(sc.duration_s / dt))
    # The record grows as one flat buffer of floats, a row per cycle run (the cycle's
    # record row and the true pose, each one copy of bytes when compiled: a fraction of a
    # tuple's extend); it becomes an (n, 20) array at the end.
    buf = array("d")
    cycle = ControlCycle(stack, sc.start.pose_rad, sc.reference)
    # The computed-torque oracle follows the plant's true parameters (payload events).
    oracle = getattr(stack.torque, "follow", None) if true_params is not None else None
    params_seen = true_params() if oracle is not None else None
    fb = drives.state.feedback
    add_row = cycle.record_appender(buf)
    add_truth = _truth_appender(buf, truth, truth_buffer)
    t0 = time.monotonic()
    if not realtime and oracle is None and cycle.fused:
        _lockstep_fused(n, dt, drives, cycle, add_row, add_truth, on_step)
        if timing is not None:
            timing["wall_s"] = time.monotonic() - t0
        return np.frombuffer(buf, dtype=float).reshape(-1, len(COLUMNS))
    sched = FixedRateScheduler(dt, MonotonicClock(0.0), max(16, n)) if realtime else None
    fused = cycle.fused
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
        if oracle is not None:
            params = true_params()
            if params is not params_seen:
                oracle(params)
                params_seen = params
        cycle.observe(fb, t)
        o = cycle.act(step_dt)
        drives.send_torques(o.tau_r, o.tau_l)
        if not fused:
            cycle.complete_record(o)
        add_row()
        add_truth()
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
    # Skipped cycles (real time) have no row.
    return np.frombuffer(buf, dtype=float).reshape(-1, len(COLUMNS))


def _lockstep_fused(n: int, dt: float, drives: WheelDrives, cycle: ControlCycle,
                    add_row: Callable[[], None], add_truth: Callable[[], None],
                    on_step: Callable[[int], None] | None) -> None:
    """``n`` lockstep periods of :func:`run_loop` with the fused stack: wait for the
    feedback, :meth:`ControlCycle.fused_step` on the wheels' positions and speeds at
    t = k dt, send, append the cycle's record row and the true pose, sync. The same
    numbers as the general loop (the same kernels), with the least Python around them."""
    fb_r, fb_l = drives.state.feedback
    wait, send, sync = drives.wait_feedback, drives.send_torques, drives.sync
    step = cycle.fused_step()
    assert step is not None
    for k in range(n):
        t = k * dt
        wait(t, k, 1.0)
        tau_r, tau_l = step(fb_r.pos_turns, fb_l.pos_turns, fb_r.vel_turns_s,
                            fb_l.vel_turns_s, t, dt, True)
        send(tau_r, tau_l)
        add_row()
        add_truth()
        sync(k)
        if on_step is not None:
            on_step(k)


def _truth_appender(buf: array[float],
                    truth: Callable[[], tuple[float, float, float]] | None,
                    truth_buffer: memoryview | None) -> Callable[[], None]:
    """A callable that appends the true pose to ``buf``: a copy of ``truth_buffer``'s
    bytes, else ``truth()``, else three NaN."""
    if truth_buffer is not None:
        return partial(buf.frombytes, truth_buffer)
    extend = buf.extend
    pose = truth if truth is not None else _no_truth

    def append() -> None:
        extend(pose())
    return append


def _no_truth() -> tuple[float, float, float]:
    return (math.nan, math.nan, math.nan)


def run_scenario(res: SimScenario, torque: str | None = None, kinematic: str | None = None,
                 initial_weights: weights_file.RbfWeights | None = None,
                 drives: WheelDrives | None = None, realtime: bool = False,
                 force_weights: bool = False) -> RunResult:
    """Run one scenario; in-process unless a connected, armed ``drives`` is given.

    ``initial_weights`` must fit the network (:func:`~firmware_py.persistence.weights_file.
    check_fits`; ``force_weights`` accepts another robot's fingerprint).

    Raises:
        WeightsMismatch: the initial weights do not fit.
        ValueError: initial weights given but the torque law has no RBF network.
    """
    res = res.with_laws(torque, kinematic)
    stack = ControlStack(res.controller, res.nominal, res.true_robot,
                         res.plant.config.plant.offset_terms)
    if initial_weights is not None:
        shape = res.network_shape()
        if stack.rbf is None or shape is None:
            raise ValueError("initial weights given but the torque law is not rbf")
        weights_file.check_fits(initial_weights, shape, source=initial_weights.meta.get(
            "source", "initial weights"), force=force_weights)
        stack.rbf.load_weights(np.array(initial_weights.weights), initial_weights.update_count)
        rho = weights_file.gain_estimate_of(initial_weights)
        if rho is not None:
            stack.rbf.load_gain_estimate(*rho)
    truth = None
    true_params = None
    truth_buffer = None
    plant: Plant | None = None
    if drives is None:
        plant, drives = make_inprocess(res)
        drives.connect(1.0)
        drives.arm(1.0)

        def truth() -> tuple[float, float, float]:
            return plant.pose

        def true_params() -> Any:
            return plant.params

        truth_buffer = plant.pose_buffer()

    t0 = time.perf_counter()
    timing: dict[str, Any] = {}
    rec = run_loop(res, drives, stack, truth, realtime=realtime, timing=timing,
                   true_params=true_params, truth_buffer=truth_buffer)
    wall = time.perf_counter() - t0
    has_truth = truth is not None
    names = COLUMNS if has_truth else tuple(c for c in COLUMNS if c not in TRUTH_COLUMNS)
    cols = {c: rec[:, COLUMNS.index(c)] for c in names}
    summary = summarise(cols, res.scenario.metrics, res.plant.config.events,
                        res.scenario.duration_s)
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
        est = getattr(stack.rbf, "gain_estimate", None)
        if est is not None:  # the learnt input gain against the plant's at the end
            summary["gain_estimate"] = gain_figures(
                est, res.nominal, true_params() if true_params is not None else res.true_robot)
    if not math.isfinite(summary["rms_pos_err_m"]):
        summary["diverged"] = True
    return RunResult(res, res.controller.torque, rec, summary, stack, has_truth, wall, plant)
