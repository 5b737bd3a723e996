"""What both readers of a scenario file share: its name, duration, rate, robot and start.

A scenario file (``config/scenario/*.yaml``) is read by two sides that must not import
each other: the controller side (:mod:`firmware_py.scenario.spec`: reference, controller,
metrics) and the plant side (:mod:`sim_target.physics.spec`: true robot, plant options,
encoder, events). Each side's config class extends :class:`ScenarioBase` and skips the
keys of the other side (``ignore`` of :func:`firmware_py.core.config.build`), so a key
that neither side knows is still an error on both. ``tests/unit/test_scenario_views.py``
checks that the two key lists match the two classes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_py.core.config import rng


@dataclass(frozen=True, slots=True)
class StartSpec:
    #: (x m, y m, theta deg): the paper's start pose by default.
    pose: tuple[float, float, float] = field(default=(1.0, 3.0, 30.0),
                                             metadata=rng(-1e4, 1e4))
    #: (v m/s, w rad/s): the paper's start velocities by default.
    velocity: tuple[float, float] = field(default=(0.1, 1.0), metadata=rng(-100.0, 100.0))

    @property
    def pose_rad(self) -> tuple[float, float, float]:
        return self.pose[0], self.pose[1], math.radians(self.pose[2])


@dataclass(frozen=True, slots=True, kw_only=True)
class ScenarioBase:
    name: str
    duration_s: float = field(metadata=rng(0.0, 1e5, lo_open=True))
    description: str = ""
    control_rate_hz: float = field(default=1000.0, metadata=rng(1.0, 20000.0))
    #: Robot file the controller believes (config/robot/<name>.yaml).
    robot: str = "paper"
    start: StartSpec = StartSpec()
