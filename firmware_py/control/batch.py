"""The control stack of Fig. 8 for N independent robots at once: numpy over the batch axis.

The same laws as the single-robot modules, written on arrays of shape (N,) (one entry per
robot, each with its own gains, nominal robot, RBF network and reference), for the batch
runner (:mod:`firmware_py.sim.batch`):

    odometry (wheel encoders -> pose, body speeds)        :mod:`~firmware_py.control.odometry`
    reference sample at t                                 :mod:`~firmware_py.control.references`
    Kanayama | positioning PD, eq. (4)-(6): (v_d, w_d)    :mod:`~firmware_py.control.kanayama`
    wheel-speed / acceleration limits, filtered X_d'      :mod:`~firmware_py.control.stack`
    RBF law, eq. (12), (22) | PD | computed torque        :mod:`~firmware_py.control.rbf_torque`
    finite guard and saturation                           :mod:`~firmware_py.control.torque_guard`

Every operation is the single module's, in the same order, so a batch of N gives the N
single runs' numbers up to the last bits of numpy's transcendental functions
(``tests/unit/test_batch_runner.py`` checks 1e-9). Pure: no I/O, no clock (dt comes in).
Every law of the registry has its batch form here: kinematic ``kanayama`` and
``positioning_pd``, torque ``rbf``, ``pd`` (stable or literal) and ``ct``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from firmware_py.control.gain_identifier import BatchGainIdentifier
from firmware_py.control.references import Reference, ReferenceSpec, RefSample
from firmware_py.core.dynamics import Dynamics
from firmware_py.core.robot import RobotParams

__all__ = ["BATCH_KINEMATIC", "BATCH_TORQUE", "BatchControl", "BatchOut"]

TWO_PI = 2.0 * math.pi
#: The laws this module has batch forms of.
BATCH_KINEMATIC = ("kanayama", "positioning_pd")
BATCH_TORQUE = ("rbf", "pd", "ct")


def _col(values: Sequence[float]) -> np.ndarray:
    return np.array([float(x) for x in values], dtype=float)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """:func:`firmware_py.core.robot.wrap_angle` elementwise: into [-pi, pi)."""
    w = np.mod(a + math.pi, 2.0 * math.pi) - math.pi
    return np.where(w >= math.pi, -math.pi, w)


class _FilteredDerivative:
    """:class:`~firmware_py.control.filters.FilteredDerivativePair`'s equation for N signals updated
    together: d_k = (tau d_{k-1} + (u_k - u_{k-1})) / (tau + dt), the first sample 0."""

    def __init__(self, tau_s: np.ndarray) -> None:
        self.tau = tau_s
        self.prev = np.zeros_like(tau_s)
        self.d = np.zeros_like(tau_s)
        self.primed = False

    def update(self, u: np.ndarray, dt_s: float) -> np.ndarray:
        if not self.primed or dt_s <= 0.0:
            self.prev = u
            self.primed = True
            return self.d
        self.d = (self.tau * self.d + (u - self.prev)) / (self.tau + dt_s)
        self.prev = u
        return self.d


class _MaskedFilteredDerivative:
    """:class:`_FilteredDerivative` where each robot may be reset on its own: robots
    outside ``active`` are reset (prev 0, d 0, not primed), as PositioningPd.reset."""

    def __init__(self, tau_s: np.ndarray) -> None:
        self.tau = tau_s
        self.prev = np.zeros_like(tau_s)
        self.d = np.zeros_like(tau_s)
        self.primed = np.zeros(tau_s.shape, dtype=bool)

    def update(self, u: np.ndarray, dt_s: float, active: np.ndarray) -> np.ndarray:
        if dt_s > 0.0:
            step = active & self.primed
            d = np.where(step, (self.tau * self.d + (u - self.prev)) / (self.tau + dt_s),
                         self.d)
        else:
            d = self.d
        self.d = np.where(active, d, 0.0)
        self.prev = np.where(active, u, 0.0)
        self.primed = active.copy()
        return self.d


class BatchOut:
    """What one batch step computed, arrays of shape (N,)."""

    __slots__ = ("vd", "wd", "dvd", "dwd", "tau_r", "tau_l", "ok", "e_1", "e_theta")

    def __init__(self, n: int) -> None:
        z = np.zeros(n)
        self.vd = self.wd = self.dvd = self.dwd = self.tau_r = self.tau_l = z
        self.e_1 = self.e_theta = z
        self.ok = np.ones(n, dtype=bool)


class BatchControl:
    """Odometry, reference, kinematic law, limits, torque law and guard of N robots.

    Args:
        controllers: each robot's controller file (:data:`~firmware_py.control.stack.
            ControllerConfig`); all must name the same kinematic and torque laws, and RBF
            networks the same number of units.
        nominals: each robot's nominal parameters (what its controller believes).
        references: each robot's reference; all of one kind.
        start_poses: each robot's odometry start (x m, y m, theta rad).
        truths: each robot's true parameters, for the computed-torque oracle only (None:
            the nominal ones); ``offset_terms``: the oracle's model keeps them.
    """

    def __init__(self, controllers: Sequence[Any], nominals: Sequence[RobotParams],
                 references: Sequence[ReferenceSpec],
                 start_poses: Sequence[tuple[float, float, float]],
                 truths: Sequence[RobotParams] | None = None,
                 offset_terms: bool = True) -> None:
        n = len(controllers)
        if not (n == len(nominals) == len(references) == len(start_poses)) or n == 0:
            raise ValueError("one controller, nominal robot, reference and start per robot")
        kin = {c.kinematic for c in controllers}
        tq = {c.torque for c in controllers}
        kinds = {r.kind for r in references}
        if len(kin) != 1 or not kin <= set(BATCH_KINEMATIC):
            raise ValueError(f"batch kinematic laws: one of {BATCH_KINEMATIC}, got {sorted(kin)}")
        if len(tq) != 1 or not tq <= set(BATCH_TORQUE):
            raise ValueError(f"batch torque laws: one of {BATCH_TORQUE}, got {sorted(tq)}")
        if len(kinds) != 1:
            raise ValueError(f"batch references must be of one kind, got {sorted(kinds)}")
        self.n = n
        self.kinematic_law = kin.pop()
        self.torque_law = tq.pop()
        self.ref_kind = kinds.pop()
        # odometry (nominal geometry)
        self.r = _col([p.wheel_radius_m for p in nominals])
        self.track = _col([p.track_width_m for p in nominals])
        self.big_r = _col([p.half_track_m for p in nominals])
        self.x = _col([p[0] for p in start_poses])
        self.y = _col([p[1] for p in start_poses])
        self.theta = _col([p[2] for p in start_poses])
        self.v = np.zeros(n)
        self.w = np.zeros(n)
        self._prev_r = np.zeros(n)
        self._prev_l = np.zeros(n)
        self._primed = False
        # reference: one for all (sampled once per period, in floats) or one per robot
        self._shared_ref = Reference(references[0]) if all(
            r == references[0] for r in references) else None
        self._rs = RefSample()
        self.ref_cx = _col([r.centre[0] for r in references])
        self.ref_cy = _col([r.centre[1] for r in references])
        self.ref_a = _col([r.amplitude_m for r in references])
        self.ref_w = _col([2.0 * math.pi / r.period_s for r in references])
        self.ref_speed = _col([r.speed_m_s for r in references])
        # kinematic law
        if self.kinematic_law == "kanayama":
            self.kx = _col([c.kanayama.kx for c in controllers])
            self.ky = _col([c.kanayama.ky for c in controllers])
            self.kth = _col([c.kanayama.kth for c in controllers])
        else:
            self._init_positioning_pd(controllers)
        # limits and X_d' filters
        self.wheel_lim = _col([c.limits.wheel_speed_rad_s for c in controllers])
        self.accel_lim = _col([c.limits.accel_m_s2 for c in controllers])
        self._any_accel = bool(np.any(self.accel_lim > 0.0))
        self._vd_prev = np.zeros(n)
        self.torque_lim = _col([c.limits.torque_nm or p.torque_limit_nm
                                for c, p in zip(controllers, nominals)])
        tau_xd = _col([c.xd_dot_tau_s for c in controllers])
        self._dvd = _FilteredDerivative(tau_xd)
        self._dwd = _FilteredDerivative(tau_xd.copy())
        if self.torque_law == "rbf":
            self._init_rbf(controllers, nominals)
        elif self.torque_law == "pd":
            self._init_pd(controllers)
        else:
            self._init_ct(controllers, truths or nominals, offset_terms)
        self.out = BatchOut(n)

    # --- the laws' settings -----------------------------------------------------------------
    def _init_rbf(self, controllers: Sequence[Any], nominals: Sequence[RobotParams]) -> None:
        cfgs = [c.rbf for c in controllers]
        units = {cfg.n_units for cfg in cfgs}
        if len(units) != 1:
            raise ValueError(f"batch RBF networks must have one size, got {sorted(units)}")
        centres = np.array([cfg.centres for cfg in cfgs], dtype=float)  # (N, n, 2)
        self._cv, self._cw = centres[:, :, 0].copy(), centres[:, :, 1].copy()
        inv_w = 1.0 / np.array([cfg.widths for cfg in cfgs], dtype=float)  # (N, 2)
        self._iv, self._iw = inv_w[:, 0:1], inv_w[:, 1:2]
        bi = np.linalg.inv(np.array([p.bu for p in nominals], dtype=float))  # (N, 2, 2)
        self._b00, self._b01 = bi[:, 0, 0].copy(), bi[:, 0, 1].copy()
        self._b10, self._b11 = bi[:, 1, 0].copy(), bi[:, 1, 1].copy()
        self._k0 = _col([cfg.gain_k[0] for cfg in cfgs])
        self._k1 = _col([cfg.gain_k[1] for cfg in cfgs])
        sign = _col([1.0 if cfg.paper_sign else -1.0 for cfg in cfgs])
        self._sign_rate = sign * _col([cfg.learning_rate for cfg in cfgs])
        self._decay_rate = _col([cfg.learning_rate * cfg.sigma for cfg in cfgs])
        self._any_decay = bool(np.any(self._decay_rate > 0.0))
        self._bound = _col([cfg.weight_bound for cfg in cfgs])
        self._any_bound = bool(np.any(self._bound > 0.0))
        n_units = units.pop()
        # W of each robot as its two columns, (N, n_units) each (contiguous: fast sums)
        w0 = _col([cfg.initial_weight for cfg in cfgs])[:, None]
        self._w0 = np.repeat(w0, n_units, axis=1)
        self._w1 = self._w0.copy()
        self.update_count = np.zeros(self.n, dtype=np.int64)
        # the learnt input gain rho_hat (beyond the paper), see RbfTorqueController
        self.rho_v = np.ones(self.n)
        self.rho_w = np.ones(self.n)
        self._gain_on = np.array([bool(cfg.gain_adapt) for cfg in cfgs])
        self._any_gain = bool(self._gain_on.any())
        self._gv = _col([cfg.gain_rate_v for cfg in cfgs])
        self._gw = _col([cfg.gain_rate_w for cfg in cfgs])
        self._rho_lo = _col([cfg.gain_min for cfg in cfgs])
        self._rho_hi = _col([cfg.gain_max for cfg in cfgs])
        self._gate_v = _col([cfg.gain_gate_v_m_s or math.inf for cfg in cfgs])
        self._gate_w = _col([cfg.gain_gate_w_rad_s or math.inf for cfg in cfgs])
        # robots whose rho_hat comes from the least-squares identifier (gain_law)
        ident = self._gain_on & np.array([cfg.gain_law == "identifier" for cfg in cfgs])
        self._ident: BatchGainIdentifier | None = None
        if ident.any():
            bu = np.array([p.bu for p in nominals], dtype=float)
            self._ident = BatchGainIdentifier(
                ident, _col([cfg.gain_id_tau_s for cfg in cfgs]),
                _col([cfg.gain_id_forget_s for cfg in cfgs]),
                _col([cfg.gain_id_excitation_v_m_s2 for cfg in cfgs]),
                _col([cfg.gain_id_excitation_w_rad_s2 for cfg in cfgs]), self._rho_lo,
                self._rho_hi, bu[:, 0, 0].copy(), bu[:, 1, 0].copy(),
                _col([p.torque_limit_nm for p in nominals]))
            self._id_gate_v = _col([cfg.gain_id_gate_v_m_s or math.inf for cfg in cfgs])
            self._id_gate_w = _col([cfg.gain_id_gate_w_rad_s or math.inf for cfg in cfgs])
            self._gain_on = self._gain_on & ~ident  # the gradient law's robots
            self._any_gain = bool(self._gain_on.any())

    def _init_pd(self, controllers: Sequence[Any]) -> None:
        cfgs = [c.pd for c in controllers]
        forms = {cfg.form for cfg in cfgs}
        if len(forms) != 1:
            raise ValueError(f"batch PD laws must have one form, got {sorted(forms)}")
        self.pd_literal = forms.pop() == "literal"
        self.kv, self.kvd = _col([c.kv for c in cfgs]), _col([c.kvd for c in cfgs])
        self.kw, self.kwd = _col([c.kw for c in cfgs]), _col([c.kwd for c in cfgs])
        tau = _col([c.deriv_tau_s for c in cfgs])
        self._dev = _FilteredDerivative(tau)
        self._dew = _FilteredDerivative(tau.copy())

    @property
    def weights(self) -> np.ndarray:
        """W of every robot, (N, n_units, 2): a copy."""
        return np.stack((self._w0, self._w1), axis=-1)

    def _init_positioning_pd(self, controllers: Sequence[Any]) -> None:
        g = [c.positioning_pd for c in controllers]
        self.ks, self.kth_pd = _col([x.ks for x in g]), _col([x.kth for x in g])
        self.ksd, self.kthd = _col([x.ksd for x in g]), _col([x.kthd for x in g])
        self.stop_radius = _col([x.stop_radius_m for x in g])
        tau = _col([x.deriv_tau_s for x in g])
        self._des = _MaskedFilteredDerivative(tau)
        self._deth = _MaskedFilteredDerivative(tau.copy())
        self._pd_e_s = np.zeros(self.n)
        self._pd_e_theta = np.zeros(self.n)

    def _init_ct(self, controllers: Sequence[Any], truths: Sequence[RobotParams],
                 offset_terms: bool) -> None:
        self._ct_offset_terms = offset_terms
        self._init_ct_model(truths)
        self._ct_k0 = _col([c.ct.gain_k[0] for c in controllers])
        self._ct_k1 = _col([c.ct.gain_k[1] for c in controllers])

    def _init_ct_model(self, truths: Sequence[RobotParams]) -> None:
        coef = np.array([Dynamics(p, self._ct_offset_terms).coefficients() for p in truths]).T
        self._ct_fv, self._ct_fw, self._ct_md = coef[4], coef[5], coef[6]
        self._ct_im, self._ct_ij = coef[2], coef[3]
        bu = [p.bu for p in truths]
        self._ct_bv = _col([0.5 / b[0][0] for b in bu])  # Bu^-1 = [[1/(2bv), 1/(2bw)],
        self._ct_bw = _col([0.5 / b[1][0] for b in bu])  # [1/(2bv), -1/(2bw)]]

    def follow(self, truths: Sequence[RobotParams]) -> None:
        """The computed-torque oracle uses these true parameters from now on (the plant's,
        after a payload change), as :meth:`ComputedTorqueController.follow` does."""
        if hasattr(self, "_ct_offset_terms"):  # the torque law is ct
            self._init_ct_model(truths)

    def load_weights(self, i: int, w: np.ndarray, update_count: int = 0) -> None:
        """Robot ``i`` starts from the weights ``w`` (n_units x 2)."""
        if w.shape != (self._w0.shape[1], 2):
            raise ValueError(f"weights shape {w.shape} does not fit {(self._w0.shape[1], 2)}")
        self._w0[i], self._w1[i] = w[:, 0], w[:, 1]
        self.update_count[i] = update_count

    @property
    def gain_estimate(self) -> np.ndarray:
        """rho_hat of each robot, (N, 2): effective mass and yaw inertia over the nominal
        robot's (beyond the paper); ones for a torque law without it."""
        if self.torque_law != "rbf":
            return np.ones((self.n, 2))
        return np.stack((self.rho_v, self.rho_w), axis=-1)

    @property
    def weight_norm(self) -> np.ndarray:
        """|W|_F of each robot, (N,)."""
        if self.torque_law != "rbf":
            return np.zeros(self.n)
        return np.sqrt(np.einsum("ij,ij->i", self._w0, self._w0)
                       + np.einsum("ij,ij->i", self._w1, self._w1))

    # --- one period -------------------------------------------------------------------------
    def observe(self, pos_r: np.ndarray, pos_l: np.ndarray, vel_r: np.ndarray,
                vel_l: np.ndarray, t_s: float) -> None:
        """Odometry from the wheel feedback (turns, turns/s, wheel frame), then the
        reference at ``t_s`` (as :meth:`firmware_py.control.cycle.ControlCycle.observe`)."""
        r, track = self.r, self.track
        if self._primed:
            d_r = (pos_r - self._prev_r) * TWO_PI
            d_l = (pos_l - self._prev_l) * TWO_PI
            ds = 0.5 * r * (d_r + d_l)  # eq. (2)
            dth = r * (d_r - d_l) / track
            mid = self.theta + 0.5 * dth
            self.x = self.x + ds * np.cos(mid)
            self.y = self.y + ds * np.sin(mid)
            self.theta = self.theta + dth
        self._prev_r, self._prev_l = pos_r, pos_l
        self._primed = True
        self.v = 0.5 * r * (vel_r * TWO_PI + vel_l * TWO_PI)
        self.w = r * (vel_r * TWO_PI - vel_l * TWO_PI) / track
        self._sample_reference(t_s)

    def _sample_reference(self, t: float) -> None:
        """Position, velocity, acceleration of each reference at t (m, m/s, m/s^2)."""
        if self._shared_ref is not None:
            rs = self._shared_ref.sample(t, self._rs)
            self.rx, self.ry, self.rdx, self.rdy, self.rddx, self.rddy = (
                rs.x, rs.y, rs.dx, rs.dy, rs.ddx, rs.ddy)
            return
        cx, cy, a, w, kind = self.ref_cx, self.ref_cy, self.ref_a, self.ref_w, self.ref_kind
        if kind == "setpoint":
            z = np.zeros(self.n)
            self.rx, self.ry, self.rdx, self.rdy, self.rddx, self.rddy = cx, cy, z, z, z, z
        elif kind == "lemniscate":
            wt, w2t = w * t, 2 * w * t
            sn, cs, s2, c2 = np.sin(wt), np.cos(wt), np.sin(w2t), np.cos(w2t)
            self.rx, self.ry = cx + a * sn, cy + 0.5 * a * s2
            self.rdx, self.rdy = a * w * cs, a * w * c2
            self.rddx, self.rddy = -a * w * w * sn, -2.0 * a * w * w * s2
        elif kind == "sinusoid":
            vx = self.ref_speed
            sn, cs = np.sin(w * t), np.cos(w * t)
            self.rx, self.ry = cx + vx * t, cy + a * sn
            self.rdx, self.rdy = vx, a * w * cs
            self.rddx, self.rddy = np.zeros(self.n), -a * w * w * sn
        else:  # circle
            sn, cs = np.sin(w * t), np.cos(w * t)
            self.rx, self.ry = cx + a * sn, cy + a * (1.0 - cs)
            self.rdx, self.rdy = a * w * cs, a * w * sn
            self.rddx, self.rddy = -a * w * w * sn, a * w * w * cs

    def act(self, dt_s: float, adapt: bool = True) -> BatchOut:
        """The control step for the last :meth:`observe` (as ControlStack.step)."""
        o = self.out
        if self.kinematic_law == "kanayama":
            vd, wd = self._kanayama()
        else:
            vd, wd = self._positioning_pd(dt_s)
        vd, wd = self._limit(vd, wd, dt_s)
        dvd = self._dvd.update(vd, dt_s)
        dwd = self._dwd.update(wd, dt_s)
        v, w = self.v, self.w
        if self.torque_law == "rbf":
            tr, tl = self._rbf(v, w, vd, wd, dvd, dwd, dt_s, adapt)
        elif self.torque_law == "pd":
            tr, tl = self._pd(v, w, vd, wd, dt_s)
        else:
            tr, tl = self._ct(v, w, vd, wd, dvd, dwd)
        # guard_torques: a non-finite torque zeroes both, then +-limit
        ok = np.isfinite(tr) & np.isfinite(tl)
        lim = self.torque_lim
        o.tau_r = np.where(ok, np.clip(tr, -lim, lim), 0.0)
        o.tau_l = np.where(ok, np.clip(tl, -lim, lim), 0.0)
        o.vd, o.wd, o.dvd, o.dwd, o.ok = vd, wd, dvd, dwd, ok
        return o

    def _kanayama(self) -> tuple[np.ndarray, np.ndarray]:
        """Kanayama's law with feedforward (see :mod:`~firmware_py.control.kanayama`)."""
        dx, dy = self.rx - self.x, self.ry - self.y
        c, s = np.cos(self.theta), np.sin(self.theta)
        ex, ey = c * dx + s * dy, -s * dx + c * dy
        vr: np.ndarray | float
        heading: np.ndarray | float
        turn: np.ndarray | float
        if self._shared_ref is not None:  # the RefSample's own figures, floats
            rs = self._rs
            vr, heading, turn = rs.speed, rs.heading, rs.turn_rate
        else:
            rdx, rdy = self.rdx, self.rdy
            vr = np.hypot(rdx, rdy)
            heading = np.where(vr > 1e-9, np.arctan2(rdy, rdx), 0.0)
            v2 = rdx * rdx + rdy * rdy
            moving = v2 > 1e-12
            turn = np.where(moving, (rdx * self.rddy - rdy * self.rddx)
                            / np.where(moving, v2, 1.0), 0.0)
        eth = wrap_angle(heading - self.theta)
        o = self.out
        o.e_1, o.e_theta = ex, eth
        vd = vr * np.cos(eth) + self.kx * ex
        return vd, turn + vr * (self.ky * ey + self.kth * np.sin(eth))

    def _positioning_pd(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The paper's positioning PD, eq. (4)-(6) (see :mod:`~firmware_py.control.
        positioning_pd`); inside the stop radius a robot stops and its filters reset."""
        dx, dy = self.rx - self.x, self.ry - self.y
        dist = np.hypot(dx, dy)
        run = dist > self.stop_radius
        e_th = np.where(run, wrap_angle(np.arctan2(dy, dx) - self.theta), self._pd_e_theta)
        e_s = dist * np.cos(e_th)
        self._pd_e_s, self._pd_e_theta = e_s, e_th
        o = self.out
        o.e_1, o.e_theta = e_s, e_th
        de_s = self._des.update(e_s, dt_s, run)
        de_th = self._deth.update(e_th, dt_s, run)
        vd = np.where(run, self.ks * e_s + self.ksd * de_s, 0.0)
        wd = np.where(run, self.kth_pd * e_th + self.kthd * de_th, 0.0)
        return vd, wd

    def _limit(self, vd: np.ndarray, wd: np.ndarray, dt_s: float
               ) -> tuple[np.ndarray, np.ndarray]:
        """Scale (v_d, w_d) to the wheel-speed limit, then the optional v_d rate limit."""
        big_r = self.big_r
        wmax = np.maximum(np.abs(vd + big_r * wd), np.abs(vd - big_r * wd)) / self.r
        over = wmax > self.wheel_lim
        k = np.where(over, self.wheel_lim / np.where(over, wmax, 1.0), 1.0)
        vd = np.where(over, vd * k, vd)
        wd = np.where(over, wd * k, wd)
        if self._any_accel and dt_s > 0.0:
            dv = self.accel_lim * dt_s
            lim = np.minimum(np.maximum(vd, self._vd_prev - dv), self._vd_prev + dv)
            vd = np.where(self.accel_lim > 0.0, lim, vd)
        self._vd_prev = vd
        return vd, wd

    def _rbf(self, v: np.ndarray, w: np.ndarray, vd: np.ndarray, wd: np.ndarray,
             dvd: np.ndarray, dwd: np.ndarray, dt_s: float, adapt: bool
             ) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (12) and (22) with the options, per robot (see RbfTorqueController)."""
        ev, ew = vd - v, wd - w
        zv = (v[:, None] - self._cv) * self._iv
        zw = (w[:, None] - self._cw) * self._iw
        zv *= zv
        zw *= zw
        zv += zw
        zv *= -0.5
        phi = np.exp(zv, out=zv)  # (N, n_units)
        w0, w1 = self._w0, self._w1
        f0 = np.einsum("ij,ij->i", phi, w0)  # f^ = W^T phi
        f1 = np.einsum("ij,ij->i", phi, w1)
        y0 = dvd - f0  # y = X_d' - f^, a = diag(rho_hat) y + K e
        y1 = dwd - f1
        learn = np.isfinite(v + w) if adapt else np.zeros(self.n, dtype=bool)
        ident = self._ident
        if ident is not None:  # least squares on the filtered plant, inside the gate
            ident.step(v, w, dt_s, learn & (np.abs(ev) < self._id_gate_v)
                       & (np.abs(ew) < self._id_gate_w))
            self.rho_v = np.where(ident.active, ident.rho_v, self.rho_v)
            self.rho_w = np.where(ident.active, ident.rho_w, self.rho_w)
        a0 = self.rho_v * y0 + self._k0 * ev
        a1 = self.rho_w * y1 + self._k1 * ew
        tr = self._b00 * a0 + self._b01 * a1
        tl = self._b10 * a0 + self._b11 * a1
        if ident is not None:
            ident.applied(tr, tl)  # acts over the next period
        if self._any_gain and learn.any():  # rho_hat' = Gamma e y in the gate, projected
            gate = (learn & self._gain_on & (np.abs(ev) < self._gate_v)
                    & (np.abs(ew) < self._gate_w))
            rv = self.rho_v + self._gv * dt_s * ev * y0
            rw = self.rho_w + self._gw * dt_s * ew * y1
            self.rho_v = np.where(gate, np.minimum(np.maximum(rv, self._rho_lo),
                                                   self._rho_hi), self.rho_v)
            self.rho_w = np.where(gate, np.minimum(np.maximum(rw, self._rho_lo),
                                                   self._rho_hi), self.rho_w)
        if learn.any():
            g = self._sign_rate * dt_s
            if self._any_decay:  # sigma-modification, on the robots that learn
                keep = np.where(learn & (self._decay_rate > 0.0),
                                1.0 - self._decay_rate * dt_s, 1.0)[:, None]
                w0 *= keep
                w1 *= keep
            dw0 = phi * ev[:, None]
            dw0 *= g[:, None]
            dw1 = phi * ew[:, None]
            dw1 *= g[:, None]
            if learn.all():
                w0 += dw0
                w1 += dw1
            else:
                w0[learn] += dw0[learn]
                w1[learn] += dw1[learn]
            if self._any_bound:
                norm = self.weight_norm
                proj = (self._bound > 0.0) & (norm > self._bound)
                if proj.any():
                    k = (self._bound[proj] / norm[proj])[:, None]
                    w0[proj] *= k
                    w1[proj] *= k
            self.update_count += learn
        return tr, tl

    def _ct(self, v: np.ndarray, w: np.ndarray, vd: np.ndarray, wd: np.ndarray,
            dvd: np.ndarray, dwd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Computed torque with the true model: U = Bu^-1 (-f(X) + X_d' + K e), eq. (12)."""
        fv = (0.0 - self._ct_fv * v + self._ct_md * w * w + 0.0) * self._ct_im
        fw = (0.0 - self._ct_fw * w - self._ct_md * v * w + 0.0) * self._ct_ij
        av = -fv + dvd + self._ct_k0 * (vd - v)
        aw = -fw + dwd + self._ct_k1 * (wd - w)
        return self._ct_bv * av + self._ct_bw * aw, self._ct_bv * av - self._ct_bw * aw

    def _pd(self, v: np.ndarray, w: np.ndarray, vd: np.ndarray, wd: np.ndarray,
            dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The dynamic PD baseline (Section VI.B), literal or stable form."""
        ev, ew = vd - v, wd - w
        tv = self.kv * ev + self.kvd * self._dev.update(ev, dt_s)
        tw = self.kw * ew + self.kwd * self._dew.update(ew, dt_s)
        if self.pd_literal:
            return tv, tw
        return 0.5 * (tv + tw), 0.5 * (tv - tw)
