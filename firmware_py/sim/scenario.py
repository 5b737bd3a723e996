"""A whole scenario for simulation: the controller's side and the plant's side together.

:func:`load_sim_scenario` reads one scenario file through both views
(:mod:`firmware_py.scenario.spec` and :mod:`sim_target.physics.spec`), so every key of the
file is checked, and keeps the two in step when the rate, the start or the laws change.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from firmware_py.core.robot import RobotParams
from firmware_py.core.scenario_base import StartSpec
from firmware_py.scenario.spec import Resolved, load_scenario
from sim_target.physics.spec import PlantScenario, load_plant_scenario

__all__ = ["SimScenario", "load_sim_scenario"]


@dataclass(frozen=True, slots=True)
class SimScenario(Resolved):
    """:class:`~firmware_py.scenario.spec.Resolved` plus the plant it runs on."""

    plant: PlantScenario

    @property
    def true_robot(self) -> RobotParams:
        return self.plant.true_robot

    def with_start(self, start: StartSpec) -> SimScenario:
        return replace(self, scenario=replace(self.scenario, start=start),
                       plant=self.plant.with_start(start))

    def with_rate(self, rate_hz: float) -> SimScenario:
        if rate_hz == self.scenario.control_rate_hz:
            return self
        return replace(self, scenario=replace(self.scenario, control_rate_hz=float(rate_hz)),
                       plant=self.plant.with_rate(rate_hz))


def load_sim_scenario(name_or_path: str) -> SimScenario:
    """Both sides of a scenario file (a name in ``scenario/`` or a path)."""
    ctrl = load_scenario(name_or_path)
    plant = load_plant_scenario(name_or_path)
    return SimScenario(ctrl.scenario, ctrl.nominal, ctrl.controller, ctrl.source, plant)
