"""Dead reckoning from wheel encoder positions, and body speeds from wheel speeds.

Wheel positions and speeds arrive in turns and turns/s in the WHEEL frame (positive = the
wheel rolls forward; the HAL has already applied each drive's direction sign). Per period,
ds = r (dphi_R + dphi_L)/2 and dtheta = r (dphi_R - dphi_L)/D, integrated at the midpoint
heading (exact for arcs to second order).
"""

from __future__ import annotations

import math

from firmware_py.core.robot import body_from_wheels

TWO_PI = 2.0 * math.pi


class Odometry:
    __slots__ = ("r", "track", "x", "y", "theta", "v", "w", "_prev", "_primed")

    def __init__(self, wheel_radius_m: float, track_width_m: float,
                 pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.r, self.track = wheel_radius_m, track_width_m
        self.x, self.y, self.theta = pose
        self.v = self.w = 0.0
        self._prev = (0.0, 0.0)
        self._primed = False

    def reset(self, pose: tuple[float, float, float]) -> None:
        self.x, self.y, self.theta = pose
        self._primed = False

    def update(self, pos_r_turns: float, pos_l_turns: float, vel_r_turns_s: float,
               vel_l_turns_s: float) -> None:
        if self._primed:
            d_r = (pos_r_turns - self._prev[0]) * TWO_PI
            d_l = (pos_l_turns - self._prev[1]) * TWO_PI
            ds, dth = body_from_wheels(d_r, d_l, self.r, self.track)
            mid = self.theta + 0.5 * dth
            self.x += ds * math.cos(mid)
            self.y += ds * math.sin(mid)
            self.theta += dth
        self._prev = (pos_r_turns, pos_l_turns)
        self._primed = True
        self.v, self.w = body_from_wheels(vel_r_turns_s * TWO_PI, vel_l_turns_s * TWO_PI,
                                          self.r, self.track)
