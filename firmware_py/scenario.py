"""Scenario files (config/scenario/*.yaml): what to run, on which robot, for how long."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from firmware_py import config as cfgmod
from firmware_py.config import ConfigError, build, choice, read_yaml, rng, to_dict
from firmware_py.controller import ControllerConfig
from firmware_py.references import ReferenceSpec
from firmware_py.robot_model import RobotParams
from sim_target.encoder import EncoderSpec
from sim_target.events import EventSpec
from sim_target.plant import PlantOptions


@dataclass(frozen=True, slots=True)
class StartSpec:
    #: (x m, y m, theta deg): the paper's start pose by default.
    pose: tuple[float, float, float] = (1.0, 3.0, 30.0)
    #: (v m/s, w rad/s): the paper's start velocities by default.
    velocity: tuple[float, float] = (0.1, 1.0)

    @property
    def pose_rad(self) -> tuple[float, float, float]:
        return self.pose[0], self.pose[1], math.radians(self.pose[2])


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


@dataclass(frozen=True, slots=True)
class ScenarioConfig:
    name: str
    duration_s: float = field(metadata=rng(0.0, 1e5, lo_open=True))
    reference: ReferenceSpec
    description: str = ""
    control_rate_hz: float = field(default=1000.0, metadata=rng(1.0, 20000.0))
    #: Robot file the controller believes (config/robot/<name>.yaml).
    robot: str = "paper"
    #: Robot file the plant really is; empty = the same as ``robot``.
    true_robot: str = ""
    controller: str = "default"
    #: Override of the controller file's kinematic law; empty = keep it.
    kinematic: str = field(default="", metadata=choice("", "kanayama", "positioning_pd"))
    #: Override of the controller file's torque law; empty = keep it.
    torque: str = field(default="", metadata=choice("", "rbf", "pd", "ct"))
    start: StartSpec = StartSpec()
    #: Further start poses for multi-start experiments (the set-point test, Fig. 5).
    alt_starts: tuple[StartSpec, ...] = ()
    plant: PlantOptions = PlantOptions()
    encoder: EncoderSpec = EncoderSpec()
    events: tuple[EventSpec, ...] = ()
    metrics: MetricsSpec = MetricsSpec()
    #: Every n-th control step goes to the written time series (metrics use all steps).
    output_decimation: int = field(default=10, metadata=rng(1, 100000))


@dataclass(frozen=True, slots=True)
class Resolved:
    """A scenario with its robot and controller files loaded."""

    scenario: ScenarioConfig
    nominal: RobotParams
    true_robot: RobotParams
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


def load_robot(name_or_path: str) -> RobotParams:
    return cfgmod.load(RobotParams, cfgmod.resolve(name_or_path, "robot"))


def load_controller(name_or_path: str) -> ControllerConfig:
    return cfgmod.load(ControllerConfig, cfgmod.resolve(name_or_path, "controller"))


def load_scenario(name_or_path: str) -> Resolved:
    path = cfgmod.resolve(name_or_path, "scenario")
    sc = build(ScenarioConfig, read_yaml(path), str(path))
    for i, e in enumerate(sc.events):
        if e.at_s > sc.duration_s:
            raise ConfigError(str(path), f"events[{i}].at_s",
                              f"{e.at_s} is after the end of the run; allowed [0, {sc.duration_s}]")
    nominal = load_robot(sc.robot)
    true_robot = load_robot(sc.true_robot) if sc.true_robot else nominal
    ctrl = load_controller(sc.controller)
    ctrl = replace(ctrl, torque=sc.torque or ctrl.torque, kinematic=sc.kinematic or ctrl.kinematic)
    return Resolved(sc, nominal, true_robot, ctrl, str(Path(path)))
