"""Reference trajectories with exact first and second time derivatives.

Each reference maps time t in s to a :class:`RefSample`: position (m), velocity (m/s) and
acceleration (m/s^2) in the world frame; from them the reference heading
theta_r = atan2(y', x'), speed v_r = |(x', y')| and turn rate
w_r = (x' y'' - y' x'') / v_r^2, which Kanayama's law uses as feedforward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_py.core.config import ConfigError, choice, rng


@dataclass(slots=True)
class RefSample:
    x: float = 0.0
    y: float = 0.0
    dx: float = 0.0
    dy: float = 0.0
    ddx: float = 0.0
    ddy: float = 0.0

    @property
    def speed(self) -> float:
        """v_r in m/s."""
        return math.hypot(self.dx, self.dy)

    @property
    def heading(self) -> float:
        """theta_r in rad (0 when standing)."""
        return math.atan2(self.dy, self.dx) if self.speed > 1e-9 else 0.0

    @property
    def turn_rate(self) -> float:
        """w_r in rad/s (0 when standing)."""
        v2 = self.dx * self.dx + self.dy * self.dy
        return (self.dx * self.ddy - self.dy * self.ddx) / v2 if v2 > 1e-12 else 0.0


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

    kind: str = field(metadata=choice("setpoint", "lemniscate", "lemniscate_bernoulli",
                                      "sinusoid", "circle"))
    centre: tuple[float, float] = (0.0, 0.0)
    amplitude_m: float = field(default=1.0, metadata=rng(0.0, 100.0))
    period_s: float = field(default=60.0, metadata=rng(0.0, 1e5, lo_open=True))
    speed_m_s: float = field(default=0.2, metadata=rng(-10.0, 10.0))

    def validate(self, source: str, prefix: str) -> None:
        if self.kind != "setpoint" and self.amplitude_m <= 0.0:
            raise ConfigError(source, f"{prefix}.amplitude_m", "must be > 0 for a trajectory")


class Reference:
    """Evaluates a :class:`ReferenceSpec`; ``sample(t, out)`` fills ``out`` in place."""

    __slots__ = ("spec", "_w")

    def __init__(self, spec: ReferenceSpec) -> None:
        self.spec = spec
        self._w = 2.0 * math.pi / spec.period_s

    def sample(self, t: float, out: RefSample | None = None) -> RefSample:
        s = out if out is not None else RefSample()
        cx, cy = self.spec.centre
        a, w, kind = self.spec.amplitude_m, self._w, self.spec.kind
        if kind == "setpoint":
            s.x, s.y, s.dx, s.dy, s.ddx, s.ddy = cx, cy, 0.0, 0.0, 0.0, 0.0
        elif kind == "lemniscate":
            sn, cs = math.sin(w * t), math.cos(w * t)
            s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
            s.x, s.y = cx + a * sn, cy + 0.5 * a * s2
            s.dx, s.dy = a * w * cs, a * w * c2
            s.ddx, s.ddy = -a * w * w * sn, -2.0 * a * w * w * s2
        elif kind == "lemniscate_bernoulli":
            # theta = W t; with s = sin, c = cos, D = 1 + s^2 (derivatives in theta):
            # x/a = c/D, x' = -s (3 - s^2)/D^2, x'' = c (-3 + 12 s^2 - s^4)/D^3
            # y/a = s c/D, y' = (1 - 3 s^2)/D^2, y'' = s c (6 s^2 - 10)/D^3
            sn, cs = math.sin(w * t), math.cos(w * t)
            s2 = sn * sn
            d = 1.0 + s2
            s.x, s.y = cx + a * cs / d, cy + a * sn * cs / d
            s.dx = a * w * (-sn * (3.0 - s2)) / (d * d)
            s.dy = a * w * (1.0 - 3.0 * s2) / (d * d)
            s.ddx = a * w * w * cs * (-3.0 + 12.0 * s2 - s2 * s2) / (d * d * d)
            s.ddy = a * w * w * sn * cs * (6.0 * s2 - 10.0) / (d * d * d)
        elif kind == "sinusoid":
            vx = self.spec.speed_m_s
            sn, cs = math.sin(w * t), math.cos(w * t)
            s.x, s.y = cx + vx * t, cy + a * sn
            s.dx, s.dy = vx, a * w * cs
            s.ddx, s.ddy = 0.0, -a * w * w * sn
        else:  # circle
            sn, cs = math.sin(w * t), math.cos(w * t)
            s.x, s.y = cx + a * sn, cy + a * (1.0 - cs)
            s.dx, s.dy = a * w * cs, a * w * sn
            s.ddx, s.ddy = -a * w * w * sn, a * w * w * cs
        return s
