"""Exact computed-torque controller: eq. (12) with the TRUE f(X) and g(X).

U = Bu^-1 (-f(X) + X_d' + K e), where f(X) is the plant's own drift (friction and the
mass-centre offset terms, from :mod:`firmware_py.core.dynamics`) and Bu the true input matrix.
It knows the plant it is built with; it is the upper bound the RBF network is measured
against, not a deployable controller.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_py.control.laws import LawEntry
from firmware_py.core.dynamics import Dynamics
from firmware_py.core.robot import RobotParams


@dataclass(frozen=True, slots=True)
class CtConfig:
    gain_k: tuple[float, float] = (1.5, 1.5)


class ComputedTorqueController:
    __slots__ = ("cfg", "dyn", "_bi", "params", "_offset_terms")

    def __init__(self, cfg: CtConfig, true_params: RobotParams, offset_terms: bool = True
                 ) -> None:
        self.cfg = cfg
        self._offset_terms = offset_terms
        self.follow(true_params)

    def follow(self, true_params: RobotParams) -> None:
        """Use these true parameters from now on: the oracle follows the plant through its
        events (a payload changes mass and inertia, hence f(X) and Bu)."""
        self.params = true_params
        self.dyn = Dynamics(true_params, self._offset_terms)
        (bv, _), (bw, _) = true_params.bu
        self._bi = (0.5 / bv, 0.5 / bw)  # Bu^-1 = [[1/(2bv), 1/(2bw)], [1/(2bv), -1/(2bw)]]

    def update(self, v: float, w: float, vd: float, wd: float, dvd: float, dwd: float,
               dt_s: float, adapt: bool = True) -> tuple[float, float]:
        fv, fw = self.dyn.body_accel(v, w, 0.0, 0.0)
        k = self.cfg.gain_k
        av = -fv + dvd + k[0] * (vd - v)
        aw = -fw + dwd + k[1] * (wd - w)
        return self._bi[0] * av + self._bi[1] * aw, self._bi[0] * av - self._bi[1] * aw


#: The law's registry entry (:mod:`firmware_py.control.registry`).
LAW = LawEntry("ct", CtConfig, lambda s, c: ComputedTorqueController(
    s, c.truth or c.nominal, c.offset_terms))
