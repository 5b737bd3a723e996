"""The control daemon's task: the reference the robot follows and the law that tracks it.

A task is a reference (a trajectory, or a setpoint to hold) handed to the
:class:`~firmware_py.control.cycle.ControlCycle` from a control time on, and the kinematic
law of the :class:`~firmware_py.control.stack.ControlStack` that tracks it (a setpoint is
held by ``positioning_pd``), with the operator's names for it: ``mode`` (follow, hold,
goto) and ``target`` (what is followed, or where the robot holds).
"""

from __future__ import annotations

from firmware_py.control.cycle import ControlCycle
from firmware_py.control.laws import KinematicLaw
from firmware_py.control.references import ReferenceSpec
from firmware_py.control.registry import KINEMATIC_LAWS, make_kinematic
from firmware_py.control.stack import ControllerConfig

__all__ = ["DaemonTask"]


class DaemonTask:
    """What the robot is asked to do; starts following ``control``'s reference, named
    ``target``, with the controller's kinematic law.

    Args:
        control: the control cycle (its stack's kinematic law is the one in use).
        controller: the controller's settings, for every kinematic law it can switch to.
        target: the name of the reference followed at start.
    """

    def __init__(self, control: ControlCycle, controller: ControllerConfig,
                 target: str) -> None:
        self.control = control
        self._laws: dict[str, KinematicLaw] = {
            name: make_kinematic(name, controller) for name in KINEMATIC_LAWS}
        self._laws[controller.kinematic] = control.stack.kinematic
        self.mode = "follow"
        self.target = target
        self.law = controller.kinematic

    def _use_law(self, name: str) -> None:
        law = self._laws[name]
        law.reset()
        self.control.stack.kinematic = law
        self.law = name

    def set_reference(self, spec: ReferenceSpec, law: str, mode: str, target: str,
                      t0_s: float) -> None:
        """Follow ``spec`` from control time ``t0_s`` on, with the kinematic law ``law``."""
        self.control.set_reference(spec, t0_s)
        self.mode, self.target = mode, target
        self._use_law(law)

    def hold(self, x: float, y: float, target: str, t0_s: float, mode: str = "hold") -> None:
        """Hold the position (x m, y m) from control time ``t0_s`` on."""
        self.set_reference(ReferenceSpec(kind="setpoint", centre=(x, y)), "positioning_pd",
                           mode, target, t0_s)
