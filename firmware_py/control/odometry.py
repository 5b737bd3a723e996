"""Dead reckoning from wheel encoder positions, and body speeds from wheel speeds.

Wheel positions and speeds arrive in turns and turns/s in the WHEEL frame (positive = the
wheel rolls forward; the HAL has already applied each drive's direction sign). Per period,
ds = r (dphi_R + dphi_L)/2 and dtheta = r (dphi_R - dphi_L)/D, integrated at the midpoint
heading (exact for arcs to second order).

The state is the ``O_`` block of a flat container (:mod:`~firmware_py.control.layout`),
updated by the kernel :func:`odometry_update`; the control cycle's container is the
odometry's, so that odometry and the control step are one compiled call
(:mod:`firmware_py.control.cycle`).
"""

from __future__ import annotations

import math
from typing import Any

from firmware_py.control.layout import (
    CYCLE_END,
    O_PREV_L,
    O_PREV_R,
    O_PRIMED,
    O_RADIUS,
    O_TH,
    O_TRACK,
    O_V,
    O_W,
    O_X,
    O_Y,
    Slot,
)
from firmware_py.core import jit
from firmware_py.core.jit import compiled
from firmware_py.core.robot import body_from_wheels_kernel

TWO_PI = 2.0 * math.pi


@compiled
def odometry_update(s: Any, pos_r_turns: float, pos_l_turns: float, vel_r_turns_s: float,
                    vel_l_turns_s: float) -> None:
    """One period of the module doc's dead reckoning on the ``O_`` block of ``s``: the pose
    (x m, y m, theta rad; theta not wrapped) advances by the wheels' position change since
    the last update (none at the first), and (v m/s, w rad/s) are eq. (2) of the wheel
    speeds. Compiled with numba when installed, the same function as Python on a list
    (:mod:`firmware_py.core.jit`)."""
    r, track = s[O_RADIUS], s[O_TRACK]
    if s[O_PRIMED] != 0.0:
        d_r = (pos_r_turns - s[O_PREV_R]) * TWO_PI
        d_l = (pos_l_turns - s[O_PREV_L]) * TWO_PI
        ds, dth = body_from_wheels_kernel(d_r, d_l, r, track)
        mid = s[O_TH] + 0.5 * dth
        s[O_X] += ds * math.cos(mid)
        s[O_Y] += ds * math.sin(mid)
        s[O_TH] += dth
    s[O_PREV_R], s[O_PREV_L] = pos_r_turns, pos_l_turns
    s[O_PRIMED] = 1.0
    s[O_V], s[O_W] = body_from_wheels_kernel(vel_r_turns_s * TWO_PI, vel_l_turns_s * TWO_PI,
                                             r, track)


class Odometry:
    """The pose and body speeds from the wheels (see the module doc); ``x``, ``y``,
    ``theta``, ``v``, ``w`` are views of the block."""

    __slots__ = ("r", "track", "_s")

    def __init__(self, wheel_radius_m: float, track_width_m: float,
                 pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.r, self.track = wheel_radius_m, track_width_m
        self._s: Any = jit.buffer_for(odometry_update, CYCLE_END)
        s = self._s
        s[O_RADIUS], s[O_TRACK] = float(wheel_radius_m), float(track_width_m)
        self.x, self.y, self.theta = pose
        self.v = self.w = 0.0

    @property
    def state(self) -> Any:
        """The flat container odometry's kernel runs on (the control cycle's, beside the
        reference and the record row)."""
        return self._s

    x = Slot(O_X, "x of the axle centre, m.")
    y = Slot(O_Y, "y of the axle centre, m.")
    theta = Slot(O_TH, "Heading, rad (not wrapped).")
    v = Slot(O_V, "Forward speed of the last update, m/s.")
    w = Slot(O_W, "Turn rate of the last update, rad/s.")

    def reset(self, pose: tuple[float, float, float]) -> None:
        self.x, self.y, self.theta = pose
        self._s[O_PRIMED] = 0.0

    def update(self, pos_r_turns: float, pos_l_turns: float, vel_r_turns_s: float,
               vel_l_turns_s: float) -> None:
        """One period from the wheels' positions (turns) and speeds (turns/s):
        :func:`odometry_update`."""
        odometry_update(self._s, pos_r_turns, pos_l_turns, vel_r_turns_s, vel_l_turns_s)
