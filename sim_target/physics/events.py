"""Scenario events on the plant's time line: pushes, wheel torque pulses, payload changes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_py.core.config import ConfigError, choice, rng


@dataclass(frozen=True, slots=True)
class EventSpec:
    """One event. ``kind`` selects which of the other fields apply.

    - ``force``: a body force of ``magnitude_n`` N at the mass centre, ``direction_deg``
      in the robot frame (0 = forward, 90 = to the left), for ``duration_s`` s.
    - ``wheel_torque``: extra motor torques ``right_nm``/``left_nm`` Nm for ``duration_s``.
    - ``payload``: ``mass_kg`` and ``inertia_kgm2`` (about C) added at ``at_s``, kept.
    """

    at_s: float = field(metadata=rng(0.0, 1e6))
    kind: str = field(metadata=choice("force", "wheel_torque", "payload"))
    duration_s: float = field(default=0.2, metadata=rng(0.0, 1e6))
    magnitude_n: float = field(default=0.0, metadata=rng(-1e4, 1e4))
    direction_deg: float = field(default=90.0, metadata=rng(-360.0, 360.0))
    right_nm: float = field(default=0.0, metadata=rng(-100.0, 100.0))
    left_nm: float = field(default=0.0, metadata=rng(-100.0, 100.0))
    mass_kg: float = field(default=0.0, metadata=rng(0.0, 1000.0))
    inertia_kgm2: float = field(default=0.0, metadata=rng(0.0, 100.0))

    def validate(self, source: str, prefix: str) -> None:
        if self.kind == "payload" and self.mass_kg == 0.0 and self.inertia_kgm2 == 0.0:
            raise ConfigError(source, prefix, "a payload event needs mass_kg or inertia_kgm2 > 0")
        if self.kind in ("force", "wheel_torque") and self.duration_s <= 0.0:
            raise ConfigError(source, f"{prefix}.duration_s", "must be > 0 for a pulse")

    def active(self, t_s: float) -> bool:
        """True while a pulse acts (half-open window [at_s, at_s + duration_s))."""
        return self.at_s <= t_s < self.at_s + self.duration_s

    @property
    def force_body_n(self) -> tuple[float, float]:
        """(F_long, F_lat) in N in the robot frame."""
        a = math.radians(self.direction_deg)
        return self.magnitude_n * math.cos(a), self.magnitude_n * math.sin(a)
