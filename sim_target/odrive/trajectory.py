"""Trapezoidal moves of ODrive's TRAP_TRAJ input mode: accelerate, cruise, decelerate.

Times in s, positions in turns, velocities in turns/s, accelerations in turns/s^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Trapezoid"]


@dataclass(frozen=True, slots=True)
class Trapezoid:
    """A trapezoidal move: accelerate, cruise, decelerate to rest at ``end_pos``.

    Times in s, positions in turns, velocities in turns/s, accelerations in turns/s^2.
    """

    start_pos: float
    start_vel: float
    end_pos: float
    accel: float      # signed acceleration of the first phase
    cruise_vel: float  # signed
    decel: float      # signed acceleration of the last phase
    t_accel: float
    t_cruise: float
    t_decel: float

    @property
    def duration_s(self) -> float:
        """Total duration [s]."""
        return self.t_accel + self.t_cruise + self.t_decel

    @staticmethod
    def plan(x0: float, v0: float, x1: float, vmax: float, amax: float,
             dmax: float) -> Trapezoid:
        """Plan a move from ``(x0, v0)`` to rest at ``x1`` within the given limits (> 0)."""
        vmax, amax, dmax = max(vmax, 1e-9), max(amax, 1e-9), max(dmax, 1e-9)
        dx = x1 - x0
        stop_dist = v0 * v0 / (2.0 * dmax)
        direction = 1.0 if dx - math.copysign(stop_dist, v0) >= 0.0 else -1.0
        a, vr, d = direction * amax, direction * vmax, -direction * dmax
        ta = (vr - v0) / a
        td = -vr / d
        dist_ad = 0.5 * (v0 + vr) * ta + 0.5 * vr * td
        tv = (dx - dist_ad) / vr
        if tv < 0.0:
            # No cruise: the peak velocity where the two ramps meet.
            sq = (d * v0 * v0 + 2.0 * a * d * dx) / (d - a)
            vr = direction * math.sqrt(max(0.0, sq))
            ta = max(0.0, (vr - v0) / a)
            td = max(0.0, -vr / d)
            tv = 0.0
        return Trapezoid(x0, v0, x1, a, vr, d, ta, tv, td)

    def at(self, t: float) -> tuple[float, float, float]:
        """``(pos, vel, accel)`` at ``t`` s after the start."""
        if t < self.t_accel:
            return (self.start_pos + self.start_vel * t + 0.5 * self.accel * t * t,
                    self.start_vel + self.accel * t, self.accel)
        xa = self.start_pos + 0.5 * (self.start_vel + self.cruise_vel) * self.t_accel
        t -= self.t_accel
        if t < self.t_cruise:
            return xa + self.cruise_vel * t, self.cruise_vel, 0.0
        xc = xa + self.cruise_vel * self.t_cruise
        t -= self.t_cruise
        if t < self.t_decel:
            return (xc + self.cruise_vel * t + 0.5 * self.decel * t * t,
                    self.cruise_vel + self.decel * t, self.decel)
        return self.end_pos, 0.0, 0.0
