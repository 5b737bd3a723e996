"""A reference trajectory as a scenario, daemon or command names it: the settings only.

The trajectories themselves (:mod:`firmware_py.control.references`) are compiled kernels;
this module is what the daemon file's loader and the command socket need, without them
(``rbfbot ctl`` then starts without numba: ``tests/unit/test_cli_startup.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_py.core.config import ConfigError, choice, rng

__all__ = ["REF_KINDS", "ReferenceSpec"]

#: The reference kinds, in the order of their codes in the kernel's block (F_KIND).
REF_KINDS = ("setpoint", "lemniscate", "lemniscate_bernoulli", "sinusoid", "circle")


@dataclass(frozen=True, slots=True)
class ReferenceSpec:
    """A reference trajectory from a scenario file.

    - ``setpoint``: fixed target ``centre``.
    - ``lemniscate``: Gerono, x = cx + a sin(W t), y = cy + (a/2) sin(2 W t), W = 2 pi/T.
    - ``lemniscate_bernoulli``: Bernoulli, x = cx + a cos(W t)/D, y = cy + a sin(W t)
      cos(W t)/D, D = 1 + sin^2(W t); it starts at (cx + a, cy) heading along +y.
    - ``sinusoid``: x = cx + speed t, y = cy + a sin(2 pi t/T).
    - ``circle``: x = cx + a sin(W t), y = cy + a (1 - cos(W t)), counter-clockwise, so the
      reference starts at the centre point heading along +x.
    """

    kind: str = field(metadata=choice(*REF_KINDS))
    centre: tuple[float, float] = (0.0, 0.0)
    amplitude_m: float = field(default=1.0, metadata=rng(0.0, 100.0))
    period_s: float = field(default=60.0, metadata=rng(0.0, 1e5, lo_open=True))
    speed_m_s: float = field(default=0.2, metadata=rng(-10.0, 10.0))

    def validate(self, source: str, prefix: str) -> None:
        if self.kind != "setpoint" and self.amplitude_m <= 0.0:
            raise ConfigError(source, f"{prefix}.amplitude_m", "must be > 0 for a trajectory")
