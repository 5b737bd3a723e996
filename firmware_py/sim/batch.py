"""Batch simulation: N independent robots of one scenario shape, run together.

:func:`run_batch` runs N scenarios of one shape (the same duration, control rate, settle
time, laws and reference kind) and gives each robot's record or streamed figures. Two
engines, both running the laws' one source:

- ``jit``: the compiled lanes kernel of :mod:`firmware_py.sim.batch_jit` (numba, the
  ``fast`` extra), robots in groups of 16 lanes on every core; it runs the laws whose
  registry entry says it has a lanes form (:attr:`firmware_py.control.registry.LawEntry.
  lanes`). Robot i gives the numbers of ``run_scenario(scenarios[i])`` to 1e-9.
- ``serial``: robot by robot, each robot's single run (:func:`~firmware_py.sim.runner.
  run_scenario`: the same control cycle and plant as every single run, compiled with
  numba when installed, Python without). Every registered law runs on it.

``engine="auto"`` (the default) is ``jit`` when numba is installed and ``serial`` when it
is not (:attr:`BatchResult.note` says so). A law without a lanes form is refused by
``jit`` and ``auto`` with :class:`~firmware_py.sim.batch_jit.KernelUnsupported` naming the
law, never run on another engine behind the caller's back. Throughput is reported in
robot-seconds of simulated time per wall-clock second.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_py.core.robot import RobotParams
from firmware_py.core.scenario_base import StartSpec
from firmware_py.sim import batch_jit
from firmware_py.sim.metrics import summarise
from firmware_py.sim.runner import COLUMNS, run_scenario
from firmware_py.sim.scenario import SimScenario
from sim_target.physics.encoder import EncoderSpec
from sim_target.physics.events import EventSpec
from sim_target.physics.plant import PlantOptions

__all__ = ["ENGINES", "STREAMED", "BatchResult", "run_batch", "spread", "variant"]

log = logging.getLogger(__name__)

#: What ``run_batch(engine=...)`` accepts.
ENGINES = ("auto", "jit", "serial")
#: The figures a batch without ``record`` keeps of each robot.
STREAMED = ("rms_pos_err_after_settle_m", "max_pos_err_m", "peak_torque_nm")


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
    """What :func:`run_batch` gives back: per robot, its record or figures and the final
    learnt state of its torque law."""

    scenarios: list[SimScenario]
    #: (steps, N, len(COLUMNS)) full-rate records (the runner's columns), or None.
    data: np.ndarray | None
    #: Per robot: the runner's summary (with ``record``) or the :data:`STREAMED` figures,
    #: with the scenario, the laws and the final |W|_F.
    summaries: list[dict[str, Any]]
    #: (N, n_units, 2) the final RBF weights W (n_units = 0 without an RBF law).
    weights: np.ndarray
    #: (N,) updates of W each robot's law made.
    update_count: np.ndarray
    #: (N, 2) rho_hat = (rho_v, rho_w), the learnt input gain (ones where it is off).
    gain_estimate: np.ndarray
    #: Each robot's true parameters at the end (after its payload changes).
    true_params: list[RobotParams]
    #: Wall time of the steps, s (not the set-up, nor the kernel's compilation).
    wall_s: float
    #: The engine that ran: "jit" or "serial".
    engine: str
    #: Why ``engine="auto"`` took the engine it did, when that is worth saying.
    note: str | None = None
    #: The kernel's first call (compiling, or loading the cache), s; 0 for serial.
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
    """The robots share what makes a batch one shape: duration, rate, settle time, the
    laws, the reference kind and the RBF network's size (the weights of every robot are
    one array; ValueError naming the first robot that differs)."""
    first = scs[0]
    for i, s in enumerate(scs):
        for what, a, b in (("duration_s", s.scenario.duration_s, first.scenario.duration_s),
                           ("control_rate_hz", s.scenario.control_rate_hz,
                            first.scenario.control_rate_hz),
                           ("settle_s", s.scenario.metrics.settle_s,
                            first.scenario.metrics.settle_s),
                           ("torque law", s.controller.torque, first.controller.torque),
                           ("kinematic law", s.controller.kinematic,
                            first.controller.kinematic),
                           ("reference kind", s.scenario.reference.kind,
                            first.scenario.reference.kind),
                           ("RBF size", s.controller.rbf.n_units,
                            first.controller.rbf.n_units)):
            if a != b:
                raise ValueError(f"batch robot {i}: {what} {a!r} differs from robot 0's "
                                 f"{b!r} (a batch is of one kind)")


def run_batch(scenarios: Sequence[SimScenario], record: bool = False,
              torque: str | None = None, kinematic: str | None = None,
              engine: str = "auto") -> BatchResult:
    """Run N scenarios of one shape (module doc).

    ``record`` keeps the full-rate time series of every robot ((steps, N, 20) floats:
    for small N) and gives each robot the runner's summary
    (:func:`~firmware_py.sim.metrics.summarise`); without it, each summary has the
    streamed figures only: RMS position error after ``settle_s`` (m), maximum position
    error (m), peak |torque| (Nm), final |W|_F.

    Raises:
        ValueError: the scenarios differ in shape, or an unknown engine.
        batch_jit.NumbaMissing: ``engine="jit"`` without numba (an ImportError).
        batch_jit.KernelUnsupported: ``engine`` "jit" or "auto" (with numba) and a law or
            setting without a lanes form (a ValueError naming it).
    """
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r}: one of {', '.join(ENGINES)}")
    if engine == "jit" and not batch_jit.AVAILABLE:
        raise batch_jit.NumbaMissing()
    scs = [s.with_laws(torque, kinematic) for s in scenarios]
    if not scs:
        raise ValueError("run_batch needs at least one scenario")
    _check_shape(scs)
    note = None
    if engine == "auto":
        engine = "jit" if batch_jit.AVAILABLE else "serial"
        if engine == "serial":
            note = f"{batch_jit.unavailable_reason()}: robot by robot"
            log.info("batch of %d: %s", len(scs), note)
    if engine == "serial":
        return _run_serial(scs, record, note)
    run = batch_jit.run_kernel(scs, [s.plant.make_plant() for s in scs], record=record)
    summaries = _summaries(scs, run.rec, run.sq_sum, _steps_after(scs[0]), run.err_max,
                           run.tau_max, run.weight_norm)
    return BatchResult(scs, run.rec, summaries, run.weights, run.update_count,
                       run.gain_estimate, list(run.true_params), run.wall_s, engine="jit",
                       compile_s=run.compile_s)


def _run_serial(scs: Sequence[SimScenario], record: bool, note: str | None) -> BatchResult:
    """The serial engine: each robot's single run, one after the other."""
    n = len(scs)
    data = None
    summaries: list[dict[str, Any]] = []
    weights: list[np.ndarray] = []
    counts = np.zeros(n, dtype=np.int64)
    rho = np.ones((n, 2))
    params: list[RobotParams] = []
    wall = 0.0
    for i, sc in enumerate(scs):
        t0 = time.perf_counter()
        one = run_scenario(sc)
        wall += time.perf_counter() - t0
        if record:
            if data is None:
                data = np.full((one.data.shape[0], n, len(COLUMNS)), np.nan)
            data[:, i, :] = one.data
        rbf = one.stack.rbf
        norm = rbf.weight_norm if rbf is not None else 0.0
        summ = dict(one.summary) if record else {k: one.summary[k] for k in STREAMED}
        summ.update(scenario=sc.scenario.name, torque_law=sc.controller.torque,
                    kinematic_law=sc.controller.kinematic, final_weight_norm=float(norm))
        summaries.append(summ)
        params.append(one.plant.params if one.plant is not None else sc.true_robot)
        if rbf is not None:
            weights.append(np.array(rbf.weights))
            counts[i] = rbf.update_count
            rho[i] = rbf.gain_estimate
        else:
            weights.append(np.zeros((0, 2)))
    return BatchResult(list(scs), data, summaries, np.array(weights), counts, rho, params,
                       wall, engine="serial", note=note)


def _steps_after(first: SimScenario) -> int:
    """Steps at t = k dt >= settle_s (the streamed RMS averages over them)."""
    dt = first.period_s
    settle = first.scenario.metrics.settle_s
    return sum(1 for k in range(int(round(first.scenario.duration_s / dt))) if k * dt >= settle)


def _summaries(scs: Sequence[SimScenario], rec: np.ndarray | None, sq_sum: np.ndarray,
               n_after: int, err_max: np.ndarray, tau_max: np.ndarray, norms: np.ndarray
               ) -> list[dict[str, Any]]:
    """Per robot of the kernel: the runner's summary of the record, or the streamed
    figures."""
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
