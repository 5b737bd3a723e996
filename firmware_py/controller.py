"""The control stack of Fig. 8: kinematic law -> X_d, X_d' -> torque law -> guard.

One :meth:`ControlStack.step` is one control period. It is pure computation on its
explicit state: no clock (dt comes in), no I/O. The same step runs in the scenario runner,
the SIL loop and the daemon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_py.computed_torque import ComputedTorqueController, CtConfig
from firmware_py.config import choice, rng
from firmware_py.filters import FilteredDerivative
from firmware_py.kanayama import Kanayama, KanayamaGains
from firmware_py.pd_torque import PdConfig, PdTorqueController
from firmware_py.positioning_pd import PositioningPd, PositioningPdGains
from firmware_py.rbf_torque import RbfConfig, RbfTorqueController
from firmware_py.references import RefSample
from firmware_py.robot_model import RobotParams
from firmware_py.torque_guard import guard_torques


@dataclass(frozen=True, slots=True)
class LimitsConfig:
    #: Motor torque limit in Nm applied by the controller; 0 = the robot file's limit.
    torque_nm: float = field(default=0.0, metadata=rng(0.0, 100.0))
    #: Desired wheel speed limit in rad/s (v_d, w_d are scaled together to respect it).
    wheel_speed_rad_s: float = field(default=15.0, metadata=rng(0.0, 1e3, lo_open=True))
    #: Rate limit on v_d in m/s^2; 0 = off.
    accel_m_s2: float = field(default=0.0, metadata=rng(0.0, 1e3))


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    kinematic: str = field(default="kanayama", metadata=choice("kanayama", "positioning_pd"))
    torque: str = field(default="rbf", metadata=choice("rbf", "pd", "ct"))
    #: Time constant of the filtered derivative that gives X_d', s.
    xd_dot_tau_s: float = field(default=0.02, metadata=rng(0.0, 10.0))
    positioning_pd: PositioningPdGains = PositioningPdGains()
    kanayama: KanayamaGains = KanayamaGains()
    rbf: RbfConfig = RbfConfig()
    pd: PdConfig = PdConfig()
    ct: CtConfig = CtConfig()
    limits: LimitsConfig = LimitsConfig()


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
    reference law.
    """

    def __init__(self, cfg: ControllerConfig, nominal: RobotParams,
                 true_params: RobotParams | None = None, offset_terms: bool = True) -> None:
        self.cfg = cfg
        self.nominal = nominal
        if cfg.kinematic == "kanayama":
            self.kinematic: Kanayama | PositioningPd = Kanayama(cfg.kanayama)
        else:
            self.kinematic = PositioningPd(cfg.positioning_pd)
        self.rbf: RbfTorqueController | None = None
        if cfg.torque == "rbf":
            self.rbf = RbfTorqueController(cfg.rbf, nominal)
            self.torque: RbfTorqueController | PdTorqueController | ComputedTorqueController = (
                self.rbf)
        elif cfg.torque == "pd":
            self.torque = PdTorqueController(cfg.pd)
        else:
            self.torque = ComputedTorqueController(cfg.ct, true_params or nominal, offset_terms)
        self.torque_limit_nm = cfg.limits.torque_nm or nominal.torque_limit_nm
        r, big_r = nominal.wheel_radius_m, nominal.half_track_m
        self._r, self._big_r = r, big_r
        self._dvd = FilteredDerivative(cfg.xd_dot_tau_s)
        self._dwd = FilteredDerivative(cfg.xd_dot_tau_s)
        self._vd_prev = 0.0
        self.out = StepOut()

    def _limit(self, vd: float, wd: float, dt_s: float) -> tuple[float, float]:
        lim = self.cfg.limits
        wmax = max(abs(vd + self._big_r * wd), abs(vd - self._big_r * wd)) / self._r
        if wmax > lim.wheel_speed_rad_s:
            k = lim.wheel_speed_rad_s / wmax
            vd, wd = vd * k, wd * k
        if lim.accel_m_s2 > 0.0 and dt_s > 0.0:
            dv = lim.accel_m_s2 * dt_s
            vd = min(max(vd, self._vd_prev - dv), self._vd_prev + dv)
        self._vd_prev = vd
        return vd, wd

    def step(self, x: float, y: float, theta: float, v: float, w: float, ref: RefSample,
             dt_s: float, adapt: bool = True) -> StepOut:
        """One control period from the estimated pose (m, rad) and body speeds (m/s, rad/s)."""
        o = self.out
        vd, wd = self.kinematic.update(x, y, theta, ref, dt_s)
        vd, wd = self._limit(vd, wd, dt_s)
        dvd = self._dvd.update(vd, dt_s)
        dwd = self._dwd.update(wd, dt_s)
        tr, tl = self.torque.update(v, w, vd, wd, dvd, dwd, dt_s, adapt and math.isfinite(v + w))
        o.vd, o.wd, o.dvd, o.dwd = vd, wd, dvd, dwd
        o.tau_r, o.tau_l, o.ok = guard_torques(tr, tl, self.torque_limit_nm)
        return o
