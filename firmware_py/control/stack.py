"""The control stack of Fig. 8: kinematic law -> X_d, X_d' -> torque law -> guard.

One :meth:`ControlStack.step` is one control period. It is pure computation on its
explicit state: no clock (dt comes in), no I/O. The same step runs in the scenario runner,
the SIL loop and the daemon.

With Kanayama's law and the RBF law (the default controller) the whole period is one call
of :func:`stack_step` on one flat block of state (the limits, the X_d' filter, the laws',
the identifier's), compiled with numba when installed (:mod:`firmware_py.core.jit`); the
laws keep their objects, which read and write their parts of that block.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from firmware_py.control.filters import FilteredDerivativePair, derivative_pair
from firmware_py.control.kanayama import Kanayama, kanayama_law
from firmware_py.control.laws import AdaptiveTorqueLaw, KinematicLaw, TorqueLaw
from firmware_py.control.layout import (
    K_END,
    S_ACCEL,
    S_BIG_R,
    S_R,
    S_TORQUE_LIM,
    S_VD_PREV,
    S_WHEEL_MAX,
)
from firmware_py.control.rbf_torque import RbfTorqueController, rbf_update
from firmware_py.control.references import RefSample
from firmware_py.control.registry import (
    KINEMATIC_LAWS,
    TORQUE_LAWS,
    LawContext,
    make_kinematic,
    make_torque,
)
from firmware_py.control.torque_guard import guard_kernel, guard_torques
from firmware_py.core import jit
from firmware_py.core.config import choice, rng
from firmware_py.core.jit import compiled, equation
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


@equation
def limit_speeds(vd: float, wd: float, vd_prev: float, r: float, big_r: float,
                 wheel_max: float, accel: float, dt_s: float) -> tuple[float, float]:
    """(v_d m/s, w_d rad/s) scaled together so that neither wheel's speed
    |v_d +- R w_d| / r (r the wheel radius m, R the half track m) exceeds wheel_max
    rad/s, then v_d rate-limited to accel m/s^2 (0 = off) against the last v_d,
    vd_prev m/s."""
    rw = big_r * wd
    a, b = abs(vd + rw), abs(vd - rw)
    wmax = (a if a > b else b) / r
    if wmax > wheel_max:
        k = wheel_max / wmax
        vd, wd = vd * k, wd * k
    if accel > 0.0 and dt_s > 0.0:
        dv = accel * dt_s
        lo, hi = vd_prev - dv, vd_prev + dv
        vd = lo if lo > vd else vd  # max(vd, lo), then min(., hi), as Python's builtins
        vd = hi if hi < vd else vd
    return vd, wd


@compiled
def limit_xd(s: Any, vd: float, wd: float, dt_s: float) -> tuple[float, float]:
    """:func:`limit_speeds` on the stack's block (the ``S_`` positions): the limits
    S_WHEEL_MAX and S_ACCEL, the last v_d S_VD_PREV (updated)."""
    vd, wd = limit_speeds(vd, wd, s[S_VD_PREV], s[S_R], s[S_BIG_R], s[S_WHEEL_MAX],
                          s[S_ACCEL], dt_s)
    s[S_VD_PREV] = vd
    return vd, wd


@compiled
def stack_step(s: Any, x: float, y: float, theta: float, v: float, w: float, rx: float,
               ry: float, rdx: float, rdy: float, rddx: float, rddy: float, vr: float,
               dt_s: float, adapt: bool
               ) -> tuple[float, float, float, float, float, float, bool]:
    """One period of Kanayama + limits + X_d' filter + RBF law + guard on the stack's block
    ``s``: (v_d m/s, w_d rad/s, v_d' m/s^2, w_d' rad/s^2, tau_R Nm, tau_L Nm, ok) for the
    pose (m, rad), the body speeds (v m/s, w rad/s), the reference's point, velocity and
    acceleration and vr = hypot(rdx, rdy) (see :func:`~firmware_py.control.kanayama.
    kanayama_law`). Each stage is its law's kernel, the same the laws' objects run;
    compiled with numba when installed, one call per period."""
    vd, wd = kanayama_law(s, x, y, theta, rx, ry, rdx, rdy, rddx, rddy, vr)
    vd, wd = limit_xd(s, vd, wd, dt_s)
    dvd, dwd = derivative_pair(s, vd, wd, dt_s)
    tr, tl = rbf_update(s, v, w, vd, wd, dvd, dwd, dt_s,
                        adapt and math.isfinite(v + w))
    tr, tl, ok = guard_kernel(tr, tl, s[S_TORQUE_LIM])
    return vd, wd, dvd, dwd, tr, tl, ok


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
        lim = cfg.limits
        # One block for the whole step: the limits (as plain floats: the config is
        # frozen), the X_d' filter, and Kanayama's law and the RBF law when they are used.
        kin = self.kinematic if isinstance(self.kinematic, Kanayama) else None
        rbf = self.torque if isinstance(self.torque, RbfTorqueController) else None
        self._s: Any = jit.buffer_for(stack_step, rbf.size if rbf else K_END)
        s = self._s
        s[S_R], s[S_BIG_R] = float(nominal.wheel_radius_m), float(nominal.half_track_m)
        s[S_WHEEL_MAX] = float(lim.wheel_speed_rad_s)
        s[S_ACCEL] = float(lim.accel_m_s2)
        s[S_TORQUE_LIM] = float(self.torque_limit_nm)
        self._dxd = FilteredDerivativePair(cfg.xd_dot_tau_s)
        self._dxd.bind(s)
        if kin is not None:
            kin.bind(s)
        if rbf is not None:
            rbf.bind(s)
        #: The Kanayama law whose state is in the block (the kinematic law can be
        #: swapped, by the daemon), and whether the torque law's is: both make the step one
        #: call of :func:`stack_step`.
        self._kan = kin
        self._fused = rbf is not None
        self.out = StepOut()

    @property
    def state(self) -> Any:
        """The step's flat state block (the laws' parts of it at their positions,
        :mod:`~firmware_py.control.layout`): what :func:`stack_step` runs on."""
        return self._s

    @property
    def fused(self) -> bool:
        """Whether a step is one call of :func:`stack_step` (Kanayama and the RBF law,
        both with their state in the block; the daemon may swap the kinematic law)."""
        return self._fused and self.kinematic is self._kan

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
        if self._fused and self.kinematic is self._kan:  # one call: stack_step
            rdx, rdy = ref.dx, ref.dy
            (o.vd, o.wd, o.dvd, o.dwd, o.tau_r, o.tau_l, o.ok) = stack_step(
                self._s, x, y, theta, v, w, ref.x, ref.y, rdx, rdy, ref.ddx, ref.ddy,
                math.hypot(rdx, rdy), dt_s, adapt)
            return o
        s = self._s
        if self.kinematic is self._kan:  # Kanayama.update's kernel, on the block
            rdx, rdy = ref.dx, ref.dy
            vd, wd = kanayama_law(s, x, y, theta, ref.x, ref.y, rdx, rdy, ref.ddx,
                                  ref.ddy, math.hypot(rdx, rdy))
        else:
            vd, wd = self.kinematic.update(x, y, theta, ref, dt_s)
        vd, wd = limit_xd(s, vd, wd, dt_s)
        dvd, dwd = derivative_pair(s, vd, wd, dt_s)  # self._dxd's
        tr, tl = self.torque.update(v, w, vd, wd, dvd, dwd, dt_s, adapt and math.isfinite(v + w))
        o.vd, o.wd, o.dvd, o.dwd = vd, wd, dvd, dwd
        o.tau_r, o.tau_l, o.ok = guard_torques(tr, tl, self.torque_limit_nm)
        return o
