"""The paper's positioning PD kinematic controller, eq. (4)-(6).

    theta_ref = atan2(dy, dx)                         (4)
    e_theta   = wrap(theta_ref - theta)   in [-pi, pi)
    e_s       = sqrt(dx^2 + dy^2) cos(e_theta)        (5)
    v_d = ks e_s + ksd e_s',  w_d = kth e_theta + kthd e_theta'   (6)

with dx = x_ref - x, dy = y_ref - y. The derivatives go through first-order filters. Inside
``stop_radius_m`` of the target, atan2 is singular: the law holds the heading and stops
(v_d = w_d = 0). It has no feedforward, so it trails a moving reference by about v_ref/ks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_py.control.filters import FilteredDerivativePair
from firmware_py.control.laws import LawEntry
from firmware_py.control.references import RefSample
from firmware_py.core.config import rng
from firmware_py.core.robot import wrap_angle


@dataclass(frozen=True, slots=True)
class PositioningPdGains:
    ks: float = field(default=0.21, metadata=rng(0.0, 100.0))
    kth: float = field(default=0.6, metadata=rng(0.0, 100.0))
    ksd: float = field(default=0.01, metadata=rng(0.0, 100.0))
    kthd: float = field(default=0.01, metadata=rng(0.0, 100.0))
    deriv_tau_s: float = field(default=0.02, metadata=rng(0.0, 10.0))
    stop_radius_m: float = field(default=0.01, metadata=rng(0.0, 10.0))


class PositioningPd:
    """Eq. (4)-(6); state: the two derivative filters and the last errors."""

    __slots__ = ("g", "_de", "e_s", "e_theta", "distance")

    def __init__(self, gains: PositioningPdGains) -> None:
        self.g = gains
        self._de = FilteredDerivativePair(gains.deriv_tau_s)  # (e_s', e_theta')
        self.e_s = 0.0
        self.e_theta = 0.0
        self.distance = 0.0

    def reset(self) -> None:
        self._de.reset()

    def tracking_errors(self) -> tuple[float, float]:
        """(e_s m, e_theta rad) of the last update."""
        return self.e_s, self.e_theta

    def update(self, x: float, y: float, theta: float, ref: RefSample, dt_s: float
               ) -> tuple[float, float]:
        """(v_d m/s, w_d rad/s) for the robot pose and the reference point."""
        dx, dy = ref.x - x, ref.y - y
        dist = math.hypot(dx, dy)
        self.distance = dist
        g = self.g
        if dist <= g.stop_radius_m:
            self.e_s = dist * math.cos(self.e_theta)
            self._de.reset()
            return 0.0, 0.0
        e_th = wrap_angle(math.atan2(dy, dx) - theta)
        e_s = dist * math.cos(e_th)
        self.e_s, self.e_theta = e_s, e_th
        de_s, de_th = self._de.update(e_s, e_th, dt_s)
        return g.ks * e_s + g.ksd * de_s, g.kth * e_th + g.kthd * de_th


#: The law's registry entry (:mod:`firmware_py.control.registry`).
LAW = LawEntry("positioning_pd", PositioningPdGains, lambda s, _c: PositioningPd(s))
