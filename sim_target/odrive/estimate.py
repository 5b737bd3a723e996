"""The emulated axis' position and velocity estimate: the plant's encoder plus an offset.

Set_Absolute_Position (0.6) and Set_Linear_Count (0.5) move the estimate without moving
the motor: the offset they set is added to every measured position. Units: turns, turns/s.
"""

from __future__ import annotations

from sim_target.odrive.numeric import is_finite_number

__all__ = ["LINEAR_COUNT_CPR", "PositionEstimate"]

LINEAR_COUNT_CPR = 8192
"""Encoder counts per turn assumed by 0.5's Set_Linear_Count / Get_Encoder_Count."""


class PositionEstimate:
    """The measured position and velocity of one motor and the offset added to the position.

    Attributes:
        pos_measured_turns: Last measured motor position [turns] (the plant's encoder).
        vel_turns_s: Last measured motor velocity [turns/s].
        offset_turns: Offset [turns] added to the measured position.
    """

    __slots__ = ("offset_turns", "pos_measured_turns", "vel_turns_s")

    def __init__(self) -> None:
        self.pos_measured_turns = 0.0
        self.vel_turns_s = 0.0
        self.offset_turns = 0.0

    @property
    def pos_turns(self) -> float:
        """Position estimate [turns]: the measured position plus the offset."""
        return self.pos_measured_turns + self.offset_turns

    def observe(self, pos_turns: float, vel_turns_s: float | None = None) -> None:
        """Record a measured position [turns] and, if given, velocity [turns/s]; values
        that are not finite numbers are ignored."""
        if is_finite_number(pos_turns):
            self.pos_measured_turns = float(pos_turns)
        if vel_turns_s is not None and is_finite_number(vel_turns_s):
            self.vel_turns_s = float(vel_turns_s)
