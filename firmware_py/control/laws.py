"""The two kinds of control law and what the stack needs of each.

A kinematic law (Fig. 8, outer loop) turns the pose error into desired body speeds
X_d = (v_d, w_d); a torque law (inner loop, eq. 12) turns X_d, its derivative and the
measured speeds into the two wheel torques. Laws are small classes with explicit state: no
clock (``dt_s`` comes in), no I/O. A new law is one module implementing one of these
protocols, with a :class:`LawEntry` named ``LAW`` (its settings, how to build it, the
engines it runs on), plus its line in :mod:`firmware_py.control.law_names`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from firmware_py.control.references import RefSample
from firmware_py.core.robot import RobotParams


class KinematicLaw(Protocol):
    """Pose (m, rad) and reference sample -> (v_d m/s, w_d rad/s)."""

    def reset(self) -> None:
        """Forget any internal state (filters, integrators, last errors)."""

    def update(self, x: float, y: float, theta: float, ref: RefSample, dt_s: float
               ) -> tuple[float, float]:
        """One control period: the desired body speeds (v_d m/s, w_d rad/s)."""
        ...

    def tracking_errors(self) -> tuple[float, float]:
        """The last update's errors in the law's own terms: (along-track or distance m,
        heading rad), for the time series."""
        ...


class TorqueLaw(Protocol):
    """Measured and desired body speeds -> wheel torques (tau_R Nm, tau_L Nm)."""

    def update(self, v: float, w: float, vd: float, wd: float, dvd: float, dwd: float,
               dt_s: float, adapt: bool = True) -> tuple[float, float]:
        """One control period; ``adapt`` False freezes any learning for this step."""
        ...


@runtime_checkable
class AdaptiveTorqueLaw(TorqueLaw, Protocol):
    """A torque law with learnt weights that can be saved and restored (the RBF law)."""

    weights: np.ndarray
    centres: np.ndarray
    update_count: int

    @property
    def weight_norm(self) -> float:
        """|W|_F of the learnt weights."""
        ...

    def load_weights(self, w: np.ndarray, update_count: int = 0) -> None:
        """Replace the learnt weights (shape checked by the law)."""

    @property
    def learns_gain(self) -> bool:
        """True when the law learns its input gain (rho_hat, saved with the weights)."""
        ...

    @property
    def gain_estimate(self) -> tuple[float, float]:
        """rho_hat = (rho_v, rho_w) (1, 1 when the gain is not learnt)."""
        ...

    def load_gain_estimate(self, rho_v: float, rho_w: float) -> bool:
        """Start from a stored rho_hat; False when the law does not learn the gain."""
        ...

    def interrupt(self) -> None:
        """The loop did not run this law's last output (a fault, a stop, another torque
        sent): what it learns from consecutive periods (the input-gain identifier's
        filters) starts again from the next update."""


@dataclass(frozen=True, slots=True)
class LawContext:
    """What a law may know besides its own settings."""

    #: The parameters the controller believes (Bu for the RBF law).
    nominal: RobotParams
    #: The plant's true parameters: only the computed-torque oracle uses them (None: the
    #: nominal ones, e.g. in the daemon, which knows no truth).
    truth: RobotParams | None = None
    #: The plant keeps the mass-centre offset terms (for the oracle's model).
    offset_terms: bool = True


@dataclass(frozen=True, slots=True)
class LawEntry:
    #: Key of the law's settings in a controller file.
    section: str
    #: The settings dataclass (its defaults are the law's defaults).
    settings: type
    #: ``make(settings, context)`` builds the law.
    make: Callable[[Any, LawContext], Any]
    #: One line for ``--help`` (filled in from :mod:`firmware_py.control.law_names`).
    summary: str = ""
    #: The batch's compiled lanes kernel implements this law (``rbfbot batch``'s default
    #: engine); a law without it runs robot by robot (``--engine serial``).
    lanes: bool = False
