"""Scenario files (config/scenario/*.yaml), the plant's side: which robot the plant really
is, how it is integrated, its encoders and the events that happen to it.

The controller's side of the same file is read by :mod:`firmware_py.scenario.spec`;
:data:`CONTROLLER_KEYS` are skipped here (see :mod:`firmware_py.core.scenario_base`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from firmware_py.core import config as cfgmod
from firmware_py.core.config import ConfigError, build, read_yaml
from firmware_py.core.robot import RobotParams, load_robot
from firmware_py.core.scenario_base import ScenarioBase, StartSpec
from sim_target.physics.encoder import EncoderSpec
from sim_target.physics.events import EventSpec
from sim_target.physics.plant import Plant, PlantOptions

__all__ = ["CONTROLLER_KEYS", "PlantScenario", "PlantScenarioConfig", "load_plant_scenario"]

#: Top-level keys of a scenario file that belong to the controller's side.
CONTROLLER_KEYS = frozenset({"reference", "controller", "kinematic", "torque", "alt_starts",
                             "metrics", "output_decimation"})


@dataclass(frozen=True, slots=True, kw_only=True)
class PlantScenarioConfig(ScenarioBase):
    """The plant's view of a scenario file (the shared keys in :class:`ScenarioBase`)."""

    #: Robot file the plant really is; empty = the same as ``robot``.
    true_robot: str = ""
    plant: PlantOptions = PlantOptions()
    encoder: EncoderSpec = EncoderSpec()
    events: tuple[EventSpec, ...] = ()

    def validate(self, source: str, prefix: str) -> None:
        for i, e in enumerate(self.events):
            if e.at_s > self.duration_s:
                raise ConfigError(source, f"events[{i}].at_s",
                                  f"{e.at_s} is after the end of the run; "
                                  f"allowed [0, {self.duration_s}]")


@dataclass(frozen=True, slots=True)
class PlantScenario:
    """The plant's side of a scenario with its true robot loaded."""

    config: PlantScenarioConfig
    true_robot: RobotParams
    source: str

    @property
    def period_s(self) -> float:
        return 1.0 / self.config.control_rate_hz

    def with_rate(self, rate_hz: float) -> PlantScenario:
        """The same plant advanced ``1 / rate_hz`` s per control period."""
        if rate_hz == self.config.control_rate_hz:
            return self
        return replace(self, config=replace(self.config, control_rate_hz=float(rate_hz)))

    def with_start(self, start: StartSpec) -> PlantScenario:
        return replace(self, config=replace(self.config, start=start))

    def make_plant(self, directions: tuple[int, int] = (1, 1)) -> Plant:
        """A fresh plant at the start pose (``directions``: the motors' mounting signs)."""
        c = self.config
        return Plant(self.true_robot, c.plant, c.events, c.start.pose_rad, c.start.velocity,
                     c.encoder, directions)


def load_plant_scenario(name_or_path: str) -> PlantScenario:
    """The plant's side of a scenario (a name in ``scenario/`` or a path)."""
    path = cfgmod.resolve(name_or_path, "scenario")
    sc = build(PlantScenarioConfig, read_yaml(path), str(path), ignore=CONTROLLER_KEYS)
    key = "true_robot" if sc.true_robot else "robot"
    true_robot = load_robot(str(cfgmod.resolve_from(sc.true_robot or sc.robot, "robot",
                                                    Path(path).parent, str(path), key)))
    return PlantScenario(sc, true_robot, str(Path(path)))
