"""Batch simulation: N independent robots advanced together, numpy over the batch axis.

:func:`run_batch` runs N scenarios of one shape (same duration, rate, laws, reference
kind, RBF size, plant substeps) as the in-process runner (:mod:`firmware_py.sim.runner`)
runs one, but with each period done once for all N robots:

    read encoders -> odometry -> reference at t -> kinematic law (Kanayama or the
    positioning PD, eq. 4-6) -> limits -> torque law (RBF eq. 12, 22, PD or computed
    torque) -> guard -> plant step (RK4, eq. 7-10 with the offset terms)

Each robot keeps its own true and nominal parameters, gains, events (pushes, wheel
torque pulses, payload changes) and encoder seed, so robot i gives the numbers of
``run_scenario(scenarios[i])`` (``tests/unit/test_batch_runner.py``: to 1e-9). The laws
are :mod:`firmware_py.control.batch`, the plant :mod:`sim_target.physics.batch_plant`.
Throughput is reported in robot-seconds of simulated time per wall-clock second.

Two engines run a batch: ``numpy`` (the above, every law) and ``jit``, the compiled kernel
of :mod:`firmware_py.sim.batch_jit` (numba, the ``fast`` extra: one fused loop per
robot, the robots on every core; Kanayama with RBF or PD). ``engine="auto"`` (the
default) takes the kernel when numba imports and the kernel implements the scenarios, and
numpy otherwise; :attr:`BatchResult.engine` says which ran and, after a fall-back, why.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_py.control.batch import BatchControl
from firmware_py.core.robot import RobotParams
from firmware_py.core.scenario_base import StartSpec
from firmware_py.sim import batch_jit
from firmware_py.sim.metrics import summarise
from firmware_py.sim.runner import COLUMNS
from firmware_py.sim.scenario import SimScenario
from sim_target.physics.batch_plant import BatchPlant
from sim_target.physics.encoder import EncoderSpec
from sim_target.physics.events import EventSpec
from sim_target.physics.plant import PlantOptions

__all__ = ["ENGINES", "BatchResult", "run_batch", "spread", "variant"]

log = logging.getLogger(__name__)

#: What ``run_batch(engine=...)`` accepts.
ENGINES = ("auto", "numpy", "jit")


def variant(res: SimScenario, *, true_robot: RobotParams | None = None,
            nominal: RobotParams | None = None, controller: Any = None,
            events: tuple[EventSpec, ...] | None = None, encoder: EncoderSpec | None = None,
            start: StartSpec | None = None, plant_options: PlantOptions | None = None
            ) -> SimScenario:
    """``res`` with one robot's own parameters replaced (the rest shared)."""
    out = res if start is None else res.with_start(start)
    plant_cfg = out.plant.config
    if events is not None:
        plant_cfg = dataclasses.replace(plant_cfg, events=tuple(events))
    if encoder is not None:
        plant_cfg = dataclasses.replace(plant_cfg, encoder=encoder)
    if plant_options is not None:
        plant_cfg = dataclasses.replace(plant_cfg, plant=plant_options)
    plant = dataclasses.replace(out.plant, config=plant_cfg,
                                true_robot=true_robot or out.plant.true_robot)
    return dataclasses.replace(out, plant=plant, nominal=nominal or out.nominal,
                               controller=controller or out.controller)


@dataclass
class BatchResult:
    """What :func:`run_batch` gives back."""

    scenarios: list[SimScenario]
    #: (steps, N, len(COLUMNS)) full-rate records (the runner's columns), or None.
    data: np.ndarray | None
    #: Per robot: the runner's summary (with ``record``) or the streamed figures.
    summaries: list[dict[str, Any]]
    control: BatchControl
    plant: BatchPlant
    wall_s: float
    #: The engine that ran: "numpy" or "jit".
    engine: str = "numpy"
    #: Why ``engine="auto"`` fell back to numpy (None: it did not).
    fallback_reason: str | None = None
    #: The kernel's first call (compiling, or loading the cache), s; 0 for numpy.
    compile_s: float = 0.0

    @property
    def n(self) -> int:
        return len(self.scenarios)

    @property
    def robot_seconds_per_s(self) -> float:
        """Simulated robot-seconds per wall-clock second."""
        return self.n * self.scenarios[0].scenario.duration_s / self.wall_s

    def col(self, name: str) -> np.ndarray:
        """(steps, N) of one column of the record."""
        if self.data is None:
            raise ValueError("run_batch(record=True) keeps the time series")
        return self.data[:, :, COLUMNS.index(name)]


def _check_shape(scs: Sequence[SimScenario]) -> None:
    first = scs[0]
    for i, s in enumerate(scs):
        for what, a, b in (("duration_s", s.scenario.duration_s, first.scenario.duration_s),
                           ("control_rate_hz", s.scenario.control_rate_hz,
                            first.scenario.control_rate_hz),
                           ("settle_s", s.scenario.metrics.settle_s,
                            first.scenario.metrics.settle_s)):
            if a != b:
                raise ValueError(f"batch robot {i}: {what} {a} differs from robot 0's {b}")


def run_batch(scenarios: Sequence[SimScenario], record: bool = False,
              torque: str | None = None, kinematic: str | None = None,
              engine: str = "auto") -> BatchResult:
    """Run N scenarios together, in lockstep, in-process.

    ``record`` keeps the full-rate time series of every robot ((steps, N, 20) floats:
    for small N) and gives each robot the runner's summary
    (:func:`~firmware_py.sim.metrics.summarise`); without it, each summary has the
    streamed figures only: RMS position error after ``settle_s`` (m), maximum position
    error (m), peak |torque| (Nm), final |W|_F.

    ``engine``: "numpy", "jit" (the compiled kernel, :mod:`~firmware_py.sim.
    batch_jit`) or "auto" (the kernel if numba imports and it implements the scenarios,
    else numpy, logging why). ``wall_s`` counts the steps only: not the set-up, nor the
    kernel's compilation (``compile_s``).

    Raises:
        ValueError: the scenarios differ in shape, use a law without a batch form, or an
            unknown engine.
        batch_jit.NumbaMissing: ``engine="jit"`` without numba (an ImportError).
        batch_jit.KernelUnsupported: ``engine="jit"`` and the kernel does not implement
            the scenarios (a ValueError).
    """
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r}: one of {', '.join(ENGINES)}")
    if engine == "jit" and not batch_jit.AVAILABLE:
        raise batch_jit.NumbaMissing()
    scs = [s.with_laws(torque, kinematic) for s in scenarios]
    if not scs:
        raise ValueError("run_batch needs at least one scenario")
    _check_shape(scs)
    first = scs[0]
    offsets = {s.plant.config.plant.offset_terms for s in scs}
    ctl = BatchControl([s.controller for s in scs], [s.nominal for s in scs],
                       [s.scenario.reference for s in scs],
                       [s.scenario.start.pose_rad for s in scs],
                       truths=[s.true_robot for s in scs], offset_terms=offsets.pop())
    plants = [s.plant.make_plant() for s in scs]
    plant = BatchPlant(plants)
    reason = None
    if engine == "auto":
        reason = _kernel_refusal(scs)
        if reason is not None:
            log.info("batch of %d: numpy engine: %s", len(scs), reason)
    if engine == "jit" or (engine == "auto" and reason is None):
        run = batch_jit.run_kernel(scs, plants, record=record)
        _take_kernel_state(run, ctl, plant)
        summaries = _summaries(scs, run.rec, run.sq_sum, _steps_after(first), run.err_max,
                               run.tau_max, run.weight_norm)
        return BatchResult(scs, run.rec, summaries, ctl, plant, run.wall_s, engine="jit",
                           compile_s=run.compile_s)
    rec, sq_sum, n_after, err_max, tau_max, wall = _run_numpy(scs, ctl, plant, record)
    summaries = _summaries(scs, rec, sq_sum, n_after, err_max, tau_max, ctl.weight_norm)
    return BatchResult(scs, rec, summaries, ctl, plant, wall, engine="numpy",
                       fallback_reason=reason)


def _kernel_refusal(scs: Sequence[SimScenario]) -> str | None:
    """Why the kernel cannot run ``scs`` (None: it can)."""
    if not batch_jit.AVAILABLE:
        return f"numba is not installed ({batch_jit.INSTALL})"
    try:
        batch_jit.check_supported(scs)
    except batch_jit.KernelUnsupported as exc:
        return f"the jit kernel does not implement {exc}"
    return None


def _steps_after(first: SimScenario) -> int:
    """Steps at t = k dt >= settle_s (the streamed RMS averages over them)."""
    dt = first.period_s
    settle = first.scenario.metrics.settle_s
    return sum(1 for k in range(int(round(first.scenario.duration_s / dt))) if k * dt >= settle)


def _take_kernel_state(run: batch_jit.KernelRun, ctl: BatchControl, plant: BatchPlant
                       ) -> None:
    """The kernel's final state into the batch objects of the result (their public
    state: odometry, weights, the learnt input gain, the plant's state, clock and
    parameters)."""
    ctl.x, ctl.y, ctl.theta, ctl.v, ctl.w = (row.copy() for row in run.odometry)
    if ctl.torque_law == "rbf":
        for i in range(ctl.n):
            ctl.load_weights(i, run.weights[i], int(run.update_count[i]))
        ctl.rho_v = run.gain_estimate[:, 0].copy()  # rho_hat: ctl.gain_estimate
        ctl.rho_w = run.gain_estimate[:, 1].copy()
    plant.state = run.plant_state
    plant.t_s = run.plant_t_s
    plant.params = list(run.true_params)
    plant.payload_changes = int(run.payloads_applied.sum())
    plant.applied_torque_nm = (run.applied_torque_nm[0], run.applied_torque_nm[1])


def _run_numpy(scs: Sequence[SimScenario], ctl: BatchControl, plant: BatchPlant,
               record: bool) -> tuple[np.ndarray | None, np.ndarray, int, np.ndarray,
                                      np.ndarray, float]:
    """The numpy engine: every period once for all robots. Returns the record (or None),
    the sum of squared position errors after settling, the steps summed, the maximum
    squared error, the peak |torque| and the wall time of the steps."""
    first = scs[0]
    dt = first.period_s
    n_steps = int(round(first.scenario.duration_s / dt))
    n = len(scs)
    rec = np.full((n_steps, n, len(COLUMNS)), np.nan) if record else None
    settle = first.scenario.metrics.settle_s
    sq_sum = np.zeros(n)
    n_after = 0
    err_max = np.zeros(n)
    tau_max = np.zeros(n)
    t0 = time.perf_counter()
    changes = plant.payload_changes
    for k in range(n_steps):
        t = k * dt
        if plant.payload_changes != changes:  # the oracle follows the plant's payloads
            changes = plant.payload_changes
            ctl.follow(plant.params)
        pos, vel = plant.read_encoders(dt)
        ctl.observe(pos[0], pos[1], vel[0], vel[1], t)
        o = ctl.act(dt)
        ex, ey = ctl.rx - ctl.x, ctl.ry - ctl.y
        e2 = ex * ex + ey * ey
        np.maximum(err_max, e2, out=err_max)
        if t >= settle:
            sq_sum += e2
            n_after += 1
        np.maximum(tau_max, np.maximum(np.abs(o.tau_r), np.abs(o.tau_l)), out=tau_max)
        if rec is not None:
            px, py, pth = plant.pose
            row = rec[k]
            for j, col in enumerate((t, ctl.x, ctl.y, ctl.theta, ctl.rx, ctl.ry, ex, ey,
                                     ctl.v, ctl.w, o.vd, o.wd, o.tau_r, o.tau_l, o.e_1,
                                     o.e_theta, ctl.weight_norm, px, py, pth)):
                row[:, j] = col
        plant.step(o.tau_r, o.tau_l, dt)
    return rec, sq_sum, n_after, err_max, tau_max, time.perf_counter() - t0


def _summaries(scs: Sequence[SimScenario], rec: np.ndarray | None, sq_sum: np.ndarray,
               n_after: int, err_max: np.ndarray, tau_max: np.ndarray, norms: np.ndarray
               ) -> list[dict[str, Any]]:
    """Per robot: the runner's summary of the record, or the streamed figures."""
    summaries: list[dict[str, Any]] = []
    for i, s in enumerate(scs):
        if rec is not None:
            cols = {c: rec[:, i, j] for j, c in enumerate(COLUMNS)}
            summ = summarise(cols, s.scenario.metrics, s.plant.config.events,
                             s.scenario.duration_s)
        else:
            summ = {"rms_pos_err_after_settle_m":
                    float(np.sqrt(sq_sum[i] / n_after)) if n_after else float("nan"),
                    "max_pos_err_m": float(np.sqrt(err_max[i])),
                    "peak_torque_nm": float(tau_max[i])}
        summ.update(scenario=s.scenario.name, torque_law=s.controller.torque,
                    kinematic_law=s.controller.kinematic, final_weight_norm=float(norms[i]))
        summaries.append(summ)
    return summaries


def spread(res: SimScenario, n: int, seed: int = 0) -> list[SimScenario]:
    """``n`` robots around ``res``: true mass and yaw inertia scaled by U(0.8, 1.2), start
    pose offset by U(-0.2, 0.2) m, encoder noise seed i (for benchmarks and examples)."""
    g = np.random.default_rng(seed)
    out = []
    base = res.plant.true_robot
    for i in range(n):
        m, j = (float(x) for x in g.uniform(0.8, 1.2, 2))
        dx, dy = (float(x) for x in g.uniform(-0.2, 0.2, 2))
        x0, y0, th0 = res.scenario.start.pose
        out.append(variant(res, true_robot=dataclasses.replace(
            base, mass_kg=base.mass_kg * m, yaw_inertia_kgm2=base.yaw_inertia_kgm2 * j),
            start=dataclasses.replace(res.scenario.start, pose=(x0 + dx, y0 + dy, th0)),
            encoder=dataclasses.replace(res.plant.config.encoder, seed=i + 1)))
    return out
