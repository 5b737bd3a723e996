"""The update step of read -> update -> write, shared by the scenario runner and the daemon.

One control period, after the caller has read the drives and before it writes them:

    wheel feedback -> odometry (pose, body speeds) -> reference sample at t
                   -> ControlStack.step (kinematic law -> X_d, X_d' -> torque law -> guard)

:class:`ControlCycle` holds the state this needs (odometry, reference, the stack) and
does no I/O and reads no clock: the caller's loop owns time (``t_s``, ``dt_s``) and the
transport (poll before, send after). The daemon puts its supervisor between
:meth:`observe` and :meth:`act`; the runner calls both back to back.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from firmware_py.control.odometry import Odometry
from firmware_py.control.references import Reference, ReferenceSpec, RefSample
from firmware_py.control.stack import ControlStack, StepOut

__all__ = ["ControlCycle", "WheelFeedback"]

RIGHT, LEFT = 0, 1


class WheelFeedback(Protocol):
    """One wheel's encoder estimate, in the wheel frame (positive = rolls forward)."""

    pos_turns: float
    vel_turns_s: float


class ControlCycle:
    """Odometry, reference and control stack of one robot (see the module doc).

    Args:
        stack: the control laws.
        start_pose: (x m, y m, theta rad) the odometry starts from.
        reference: the trajectory to follow; :meth:`set_reference` replaces it.
    """

    def __init__(self, stack: ControlStack, start_pose: tuple[float, float, float],
                 reference: ReferenceSpec) -> None:
        nominal = stack.nominal
        self.stack = stack
        self.odo = Odometry(nominal.wheel_radius_m, nominal.track_width_m, start_pose)
        self.ref = Reference(reference)
        self.rs = RefSample()
        #: Reference time zero, s of the caller's control time.
        self.ref_t0_s = 0.0

    def set_reference(self, spec: ReferenceSpec, t0_s: float) -> None:
        """Follow ``spec`` from control time ``t0_s`` on (its own t = 0 there)."""
        self.ref = Reference(spec)
        self.ref_t0_s = t0_s

    def observe(self, feedback: Sequence[WheelFeedback], t_s: float,
                odometry: bool = True) -> None:
        """Odometry from the wheels' feedback (right, left; skipped when ``odometry`` is
        False, e.g. while the feedback is not trusted), then the reference at control time
        ``t_s``."""
        if odometry:
            r, lft = feedback[RIGHT], feedback[LEFT]
            self.odo.update(r.pos_turns, lft.pos_turns, r.vel_turns_s, lft.vel_turns_s)
        self.ref.sample(t_s - self.ref_t0_s, self.rs)

    def act(self, dt_s: float, adapt: bool = True) -> StepOut:
        """The control step for the last :meth:`observe`; ``dt_s`` is the period to
        integrate over (nominal in lockstep, measured in real time)."""
        o = self.odo
        return self.stack.step(o.x, o.y, o.theta, o.v, o.w, self.rs, dt_s, adapt)
