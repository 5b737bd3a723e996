"""The control stack of Fig. 8: kinematic law -> X_d, X_d' -> torque law -> guard.

One :meth:`ControlStack.step` is one control period. It is pure computation on its
explicit state: no clock (dt comes in), no I/O. The same step runs in the scenario runner,
the SIL loop and the daemon.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from firmware_py.control.filters import FilteredDerivativePair
from firmware_py.control.laws import AdaptiveTorqueLaw, KinematicLaw, TorqueLaw
from firmware_py.control.references import RefSample
from firmware_py.control.registry import (
    KINEMATIC_LAWS,
    TORQUE_LAWS,
    LawContext,
    make_kinematic,
    make_torque,
)
from firmware_py.control.torque_guard import guard_torques
from firmware_py.core.config import choice, rng
from firmware_py.core.robot import RobotParams

__all__ = ["ControlStack", "ControllerConfig", "LimitsConfig", "StepOut"]


@dataclass(frozen=True, slots=True)
class LimitsConfig:
    #: Motor torque limit in Nm applied by the controller; 0 = the robot file's limit.
    torque_nm: float = field(default=0.0, metadata=rng(0.0, 100.0))
    #: Desired wheel speed limit in rad/s (v_d, w_d are scaled together to respect it).
    wheel_speed_rad_s: float = field(default=15.0, metadata=rng(0.0, 1e3, lo_open=True))
    #: Rate limit on v_d in m/s^2; 0 = off.
    accel_m_s2: float = field(default=0.0, metadata=rng(0.0, 1e3))


def _controller_config_class() -> type:
    """The schema of a controller file, from the law registry: the chosen laws, the
    derivative filter, one settings section per registered law, the limits."""
    fields: list[tuple[str, Any, Any]] = [
        ("kinematic", str, field(default="kanayama", metadata=choice(*KINEMATIC_LAWS))),
        ("torque", str, field(default="rbf", metadata=choice(*TORQUE_LAWS))),
        # Time constant of the filtered derivative that gives X_d', s.
        ("xd_dot_tau_s", float, field(default=0.02, metadata=rng(0.0, 10.0))),
    ]
    for entry in (*KINEMATIC_LAWS.values(), *TORQUE_LAWS.values()):
        fields.append((entry.section, entry.settings, field(default=entry.settings())))
    fields.append(("limits", LimitsConfig, field(default=LimitsConfig())))
    cls = dataclasses.make_dataclass("ControllerConfig", fields, frozen=True, slots=True)
    cls.__module__ = __name__
    return cls


#: A controller file (config/controller/*.yaml): a frozen dataclass with the fields
#: ``kinematic``, ``torque``, ``xd_dot_tau_s``, one section per law of
#: :mod:`firmware_py.control.registry` (``kanayama``, ``positioning_pd``, ``rbf``, ``pd``,
#: ``ct``) and ``limits``.
ControllerConfig: Any = _controller_config_class()


@dataclass(slots=True)
class StepOut:
    """Everything one step computed (filled in place)."""

    vd: float = 0.0
    wd: float = 0.0
    dvd: float = 0.0
    dwd: float = 0.0
    tau_r: float = 0.0
    tau_l: float = 0.0
    ok: bool = True


class ControlStack:
    """Kinematic controller + torque controller for one robot.

    ``nominal`` are the parameters the controller believes (Bu for the RBF law, wheel
    geometry for the limits); ``true_params`` is used only by the computed-torque
    reference law. The laws come from :mod:`firmware_py.control.registry` by name.
    """

    def __init__(self, cfg: Any, nominal: RobotParams,
                 true_params: RobotParams | None = None, offset_terms: bool = True) -> None:
        self.cfg = cfg
        self.nominal = nominal
        self.kinematic: KinematicLaw = make_kinematic(cfg.kinematic, cfg)
        self.torque: TorqueLaw = make_torque(cfg.torque, cfg,
                                             LawContext(nominal, true_params, offset_terms))
        #: The torque law's learnt network, when it has one (the RBF law).
        self.rbf: AdaptiveTorqueLaw | None = (
            self.torque if isinstance(self.torque, AdaptiveTorqueLaw) else None)
        self.torque_limit_nm = cfg.limits.torque_nm or nominal.torque_limit_nm
        r, big_r = nominal.wheel_radius_m, nominal.half_track_m
        self._r, self._big_r = r, big_r
        self._dxd = FilteredDerivativePair(cfg.xd_dot_tau_s)
        self._vd_prev = 0.0
        lim = cfg.limits
        # The limits as plain floats for the hot path (the config is frozen).
        self._wheel_max = float(lim.wheel_speed_rad_s)
        self._accel = float(lim.accel_m_s2)
        self.out = StepOut()

    def _limit(self, vd: float, wd: float, dt_s: float) -> tuple[float, float]:
        """(v_d, w_d) scaled together so that neither wheel's speed exceeds
        ``limits.wheel_speed_rad_s``, then v_d rate-limited to ``limits.accel_m_s2``."""
        rw = self._big_r * wd
        a, b = abs(vd + rw), abs(vd - rw)
        wmax = (a if a > b else b) / self._r
        if wmax > self._wheel_max:
            k = self._wheel_max / wmax
            vd, wd = vd * k, wd * k
        if self._accel > 0.0 and dt_s > 0.0:
            dv = self._accel * dt_s
            vd = min(max(vd, self._vd_prev - dv), self._vd_prev + dv)
        self._vd_prev = vd
        return vd, wd

    def interrupt(self) -> None:
        """The loop did not apply the last step's torques (a fault, a stop, or the safety
        gate changed them): learning that needs consecutive periods restarts
        (:meth:`AdaptiveTorqueLaw.interrupt`)."""
        if self.rbf is not None:
            self.rbf.interrupt()

    def step(self, x: float, y: float, theta: float, v: float, w: float, ref: RefSample,
             dt_s: float, adapt: bool = True) -> StepOut:
        """One control period from the estimated pose (m, rad) and body speeds (m/s, rad/s)."""
        o = self.out
        vd, wd = self.kinematic.update(x, y, theta, ref, dt_s)
        vd, wd = self._limit(vd, wd, dt_s)
        dvd, dwd = self._dxd.update(vd, wd, dt_s)
        tr, tl = self.torque.update(v, w, vd, wd, dvd, dwd, dt_s, adapt and math.isfinite(v + w))
        o.vd, o.wd, o.dvd, o.dwd = vd, wd, dvd, dwd
        o.tau_r, o.tau_l, o.ok = guard_torques(tr, tl, self.torque_limit_nm)
        return o
