"""How the SIL target's emulated drives behave: section ``target`` of a bus file.

Real drives ignore that section (the HAL skips it, :data:`hal.bus_config.TARGET_SECTION`);
it stands for what a user would set on a board with odrivetool.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_py.core.config import build, read_yaml, resolve, rng
from hal.bus_config import TARGET_SECTION

__all__ = ["TargetSpec", "load_target_spec"]


@dataclass(frozen=True, slots=True)
class TargetSpec:
    """How the SIL target's emulated drives behave (section ``target`` of a bus file; real
    drives ignore it)."""

    watchdog_timeout_s: float = field(default=0.1, metadata=rng(0.0, 10.0))
    watchdog_enabled: bool = True
    heartbeat_period_s: float = field(default=0.1, metadata=rng(0.0, 10.0))
    #: CAN, real time: cyclic encoder estimates every this many s; 0 = one per control
    #: period. Lockstep always sends one per SYNC; ASCII answers ``f`` queries only.
    encoder_period_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    transport_delay_s: float = field(default=0.0, metadata=rng(0.0, 1.0))
    vel_gain_nm_per_turn_s: float = field(default=0.5, metadata=rng(0.0, 100.0))
    vel_integrator_gain_nm_per_turn: float = field(default=2.0, metadata=rng(0.0, 1000.0))


def load_target_spec(name_or_path: str) -> TargetSpec:
    """The ``target`` section of a bus file (a name in ``bus/`` or a path); defaults when
    the file has none."""
    path = resolve(name_or_path, "bus")
    section = read_yaml(path).get(TARGET_SECTION)
    return build(TargetSpec, section, str(path), TARGET_SECTION)
