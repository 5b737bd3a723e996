"""Scenario files (config/scenario/*.yaml), the controller's side: what to follow, with
which controller, believing which robot, at which rate, from which start.

The plant's side of the same file (true robot, plant options, encoder, events) is read by
:mod:`sim_target.physics.spec`; :data:`PLANT_KEYS` are skipped here (see
:mod:`firmware_py.core.scenario_base`). The daemon reads scenarios through this module
only, so it never loads the simulator.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

from firmware_py.control.references import Reference, ReferenceSpec, RefSample
from firmware_py.control.registry import KINEMATIC_LAWS, TORQUE_LAWS
from firmware_py.control.stack import ControllerConfig
from firmware_py.core import config as cfgmod
from firmware_py.core.config import ConfigError, build, choice, read_yaml, rng, to_dict
from firmware_py.core.robot import RobotParams, load_robot
from firmware_py.core.scenario_base import ScenarioBase, StartSpec
from firmware_py.persistence.weights_file import NetworkShape

__all__ = ["PLANT_KEYS", "MetricsSpec", "Resolved", "ScenarioConfig", "StartSpec",
           "load_controller", "load_robot", "load_scenario"]

#: Top-level keys of a scenario file that belong to the plant's side.
PLANT_KEYS = frozenset({"true_robot", "plant", "encoder", "events"})


@dataclass(frozen=True, slots=True)
class MetricsSpec:
    #: Windows [t0, t1) in s over which RMS figures are also reported.
    windows_s: tuple[tuple[float, float], ...] = ()
    #: Tracking figures "after settling" start here (s).
    settle_s: float = field(default=30.0, metadata=rng(0.0, 1e6))
    #: Velocity-error figures start here (s).
    vel_settle_s: float = field(default=10.0, metadata=rng(0.0, 1e6))
    #: A disturbance is recovered from once the position error is back inside this band.
    recovery_band_m: float = field(default=0.05, metadata=rng(0.0, 100.0, lo_open=True))
    #: ... and stays inside for this long (s).
    recovery_hold_s: float = field(default=1.0, metadata=rng(0.0, 100.0))


@dataclass(frozen=True, slots=True, kw_only=True)
class ScenarioConfig(ScenarioBase):
    """The controller's view of a scenario file (the shared keys in :class:`ScenarioBase`)."""

    reference: ReferenceSpec
    controller: str = "default"
    #: Override of the controller file's kinematic law; empty = keep it.
    kinematic: str = field(default="", metadata=choice("", *KINEMATIC_LAWS))
    #: Override of the controller file's torque law; empty = keep it.
    torque: str = field(default="", metadata=choice("", *TORQUE_LAWS))
    #: Further start poses for multi-start experiments (the set-point test, Fig. 5).
    alt_starts: tuple[StartSpec, ...] = ()
    metrics: MetricsSpec = MetricsSpec()
    #: Every n-th control step goes to the written time series (metrics use all steps).
    output_decimation: int = field(default=10, metadata=rng(1, 100000))

    def validate(self, source: str, prefix: str) -> None:
        """Settle times and windows inside the run: a figure over no samples means nothing."""
        m, end = self.metrics, self.duration_s
        for key in ("settle_s", "vel_settle_s"):
            v = getattr(m, key)
            if v >= end:
                raise ConfigError(source, f"metrics.{key}", f"{v:g} is not before the end of "
                                  f"the run; allowed [0, {end:g})")
        for i, (t0, t1) in enumerate(m.windows_s):
            if not 0.0 <= t0 < t1 <= end:
                raise ConfigError(source, f"metrics.windows_s[{i}]", f"[{t0:g}, {t1:g}) is "
                                  f"not a window inside the run; need 0 <= t0 < t1 <= {end:g}")


@dataclass(frozen=True, slots=True)
class Resolved:
    """A scenario's controller side with its robot and controller files loaded."""

    scenario: ScenarioConfig
    nominal: RobotParams
    controller: ControllerConfig
    source: str

    @property
    def period_s(self) -> float:
        return 1.0 / self.scenario.control_rate_hz

    def with_start(self, start: StartSpec) -> Resolved:
        return replace(self, scenario=replace(self.scenario, start=start))

    def with_rate(self, rate_hz: float) -> Resolved:
        """The same scenario at control rate ``rate_hz`` [Hz] (one plant step per period)."""
        if rate_hz == self.scenario.control_rate_hz:
            return self
        return replace(self, scenario=replace(self.scenario, control_rate_hz=float(rate_hz)))

    def with_laws(self, torque: str | None = None, kinematic: str | None = None) -> Resolved:
        c = self.controller
        c = replace(c, torque=torque or c.torque, kinematic=kinematic or c.kinematic)
        return replace(self, controller=c)

    def fingerprint(self) -> str:
        """Hash of what the learnt weights depend on: nominal robot and RBF network."""
        doc = {"robot": to_dict(self.nominal), "rbf": to_dict(self.controller.rbf),
               "rate_hz": self.scenario.control_rate_hz}
        blob = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def network_shape(self) -> NetworkShape | None:
        """What learnt weights must fit (None when the torque law has no RBF network)."""
        if self.controller.torque != "rbf":
            return None
        rbf = self.controller.rbf
        return NetworkShape(centres=rbf.centres, widths=rbf.widths, n_outputs=2,
                            fingerprint=self.fingerprint())


def load_controller(name_or_path: str) -> ControllerConfig:
    return cfgmod.load(ControllerConfig, cfgmod.resolve(name_or_path, "controller"))


def load_scenario(name_or_path: str) -> Resolved:
    """The controller's side of a scenario (a name in ``scenario/`` or a path)."""
    path = cfgmod.resolve(name_or_path, "scenario")
    sc = build(ScenarioConfig, read_yaml(path), str(path), ignore=PLANT_KEYS)
    base, src = Path(path).parent, str(path)
    nominal = load_robot(str(cfgmod.resolve_from(sc.robot, "robot", base, src, "robot")))
    ctrl = load_controller(str(cfgmod.resolve_from(sc.controller, "controller", base, src,
                                                   "controller")))
    ctrl = replace(ctrl, torque=sc.torque or ctrl.torque, kinematic=sc.kinematic or ctrl.kinematic)
    check_followable(sc.reference, nominal, ctrl, src)
    return Resolved(sc, nominal, ctrl, src)


def check_followable(spec: ReferenceSpec, robot: RobotParams, ctrl: ControllerConfig,
                     source: str) -> None:
    """A reference the robot cannot follow is refused: the wheel speed it needs (sampled
    over one period) against the controller's wheel speed limit, and the wheel
    acceleration it needs against what the torque limit gives (tau = Bu^-1 X_r' on the
    nominal robot, eq. 10 without friction) and against ``limits.accel_m_s2`` when set,
    each with both figures.

    Raises:
        ConfigError: naming ``reference`` in ``source``.
    """
    if spec.kind == "setpoint":
        return
    ref, s = Reference(spec), RefSample()
    r, half = robot.wheel_radius_m, robot.half_track_m
    n = 2000
    step = spec.period_s / n
    worst = 0.0
    vs, ws = [], []
    for i in range(n + 1):
        ref.sample(step * i, s)
        v, w = s.speed, s.turn_rate
        vs.append(v)
        ws.append(w)
        worst = max(worst, (abs(v) + half * abs(w)) / r)
    limit = ctrl.limits.wheel_speed_rad_s
    if worst > limit:
        raise ConfigError(source, "reference", f"needs a wheel speed of {worst:.4g} rad/s; "
                          f"the controller allows {limit:g} rad/s (limits.wheel_speed_rad_s)"
                          ": a longer period_s or a smaller amplitude_m")
    # accelerations by central differences over the same grid (m/s^2, rad/s^2)
    (b_v, _), (b_w, _) = robot.bu
    acc = tq = dv_max = 0.0
    for i in range(1, n):
        dv = (vs[i + 1] - vs[i - 1]) / (2.0 * step)
        dw = (ws[i + 1] - ws[i - 1]) / (2.0 * step)
        acc = max(acc, (abs(dv) + half * abs(dw)) / r)
        tq = max(tq, 0.5 * (abs(dv) / b_v + abs(dw) / b_w))
        dv_max = max(dv_max, abs(dv))
    t_lim = ctrl.limits.torque_nm or robot.torque_limit_nm
    if tq > t_lim:
        raise ConfigError(source, "reference", f"needs a wheel acceleration of {acc:.4g} "
                          f"rad/s^2, a torque of {tq:.4g} Nm per wheel on the nominal robot; "
                          f"the torque limit is {t_lim:g} Nm (torque_limit_nm): a longer "
                          "period_s or a smaller amplitude_m")
    a_lim = ctrl.limits.accel_m_s2
    if a_lim > 0.0 and dv_max > a_lim:
        raise ConfigError(source, "reference", f"needs an acceleration of {dv_max:.4g} m/s^2"
                          f"; the controller allows {a_lim:g} m/s^2 (limits.accel_m_s2): a "
                          "longer period_s or a smaller amplitude_m")
