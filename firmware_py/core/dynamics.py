"""Full rigid-body dynamics of the differential-drive robot, in (v, w) form, and RK4.

With the mass centre C a distance d ahead of the axle centre A, the Lagrangian with the
rolling constraints gives (reduced to the body speeds v of A in m/s and w in rad/s):

    M' v' = (tR + tL)/r - (2 K1/r^2) v + M d w^2        + F_long
    J' w' = R (tR - tL)/r - (2 K1 R^2/r^2) w - M d v w  + d F_lat

with M' = M + 2 I0/r^2, J' = I_A + M d^2 + 2 R^2 I0/r^2. Multiplying by r^2/2 and
r^2/(2 R^2) gives exactly the decoupled form of the paper's eq. (7)-(10) with
A + B and A - B, plus the offset terms ``M d w^2`` and ``-M d v w`` the paper drops
(docs/paper.md, Errata, E5). Those two terms do no work (v M d w^2 - w M d v w = 0), which the
energy-balance test checks. F_long and F_lat are an external force at C, in N, along and
across the heading.

State vector: (x, y, theta, v, w, phi_R, phi_L); m, m, rad, m/s, rad/s, rad, rad.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from firmware_py.core import jit
from firmware_py.core.jit import compiled
from firmware_py.core.robot import RobotParams

State = tuple[float, float, float, float, float, float, float]


class Dynamics:
    """The equations of motion for one set of (true) robot parameters.

    ``offset_terms=False`` gives the paper's literal linear model (f(X) = Ax X).
    """

    __slots__ = ("params", "offset_terms", "_r", "_big_r", "_inv_m", "_inv_j", "_fv", "_fw",
                 "_md", "_d", "_rk4_coef")

    def __init__(self, params: RobotParams, offset_terms: bool = True) -> None:
        self.params = params
        self.offset_terms = offset_terms
        r = params.wheel_radius_m
        big_r = params.half_track_m
        m_eff = params.mass_kg + 2.0 * params.wheel_inertia_kgm2 / (r * r)
        j_eff = params.yaw_inertia_about_axle + 2.0 * big_r * big_r * params.wheel_inertia_kgm2 / (
            r * r)
        k1 = params.friction_nms_per_rad
        self._r = r
        self._big_r = big_r
        self._inv_m = 1.0 / m_eff
        self._inv_j = 1.0 / j_eff
        self._fv = 2.0 * k1 / (r * r)
        self._fw = 2.0 * k1 * big_r * big_r / (r * r)
        self._md = params.mass_kg * params.com_offset_m if offset_terms else 0.0
        self._d = params.com_offset_m
        coef = (r, big_r, self._fv, self._fw, self._md, self._inv_m, self._inv_j)
        # the compiled kernel takes an array; the Python one plain floats (an array's
        # items would be numpy scalars, slower and allocated)
        self._rk4_coef = np.array(coef, dtype=np.float64) if jit.ENABLED else coef

    def coefficients(self) -> tuple[float, float, float, float, float, float, float, float]:
        """(r m, R m, 1/M' 1/kg, 1/J' 1/(kg m^2), 2 K1/r^2, 2 K1 R^2/r^2, M d kg m, d m): the
        numbers :meth:`body_accel` uses, for batch forms of the same model."""
        return (self._r, self._big_r, self._inv_m, self._inv_j, self._fv, self._fw, self._md,
                self._d)

    @property
    def effective_mass(self) -> float:
        """M' = M + 2 I0/r^2, kg."""
        return 1.0 / self._inv_m

    @property
    def effective_inertia(self) -> float:
        """J' = I_A + M d^2 + 2 R^2 I0/r^2, kg m^2."""
        return 1.0 / self._inv_j

    def body_accel(self, v: float, w: float, tau_r: float, tau_l: float,
                   f_long: float = 0.0, f_lat: float = 0.0) -> tuple[float, float]:
        """(v', w') in m/s^2 and rad/s^2 for wheel torques in Nm and a force at C in N."""
        r = self._r
        dv = ((tau_r + tau_l) / r - self._fv * v + self._md * w * w + f_long) * self._inv_m
        dw = (self._big_r * (tau_r - tau_l) / r - self._fw * w - self._md * v * w
              + self._d * f_lat) * self._inv_j
        return dv, dw

    def derivative(self, s: State, tau_r: float, tau_l: float, f_long: float, f_lat: float
                   ) -> State:
        _, _, th, v, w, _, _ = s
        dv, dw = self.body_accel(v, w, tau_r, tau_l, f_long, f_lat)
        r, big_r = self._r, self._big_r
        return (v * math.cos(th), v * math.sin(th), w, dv, dw, (v + big_r * w) / r,
                (v - big_r * w) / r)

    def rk4(self, s: State, dt: float, tau_r: float, tau_l: float, f_long: float = 0.0,
            f_lat: float = 0.0) -> State:
        """One classical Runge-Kutta step of ``dt`` s with inputs held constant."""
        return self.rk4_steps(s, dt, 1, tau_r, tau_l, f_long, f_lat)

    def rk4_steps(self, s: State, h: float, n: int, tau_r: float, tau_l: float,
                  f_long: float = 0.0, f_lat: float = 0.0) -> State:
        """``n`` classical RK4 steps of ``h`` s each, inputs held constant (the plant step):
        :func:`rk4_body_steps` with this robot's coefficients (compiled with the ``fast``
        extra, :mod:`firmware_py.core.jit`)."""
        x, y, th, v, w, pr, pl = s
        r = self._r
        return rk4_body_steps(x, y, th, v, w, pr, pl, h, n, (tau_r + tau_l) / r,
                              self._big_r * (tau_r - tau_l) / r, f_long, self._d * f_lat,
                              self._rk4_coef)

    def kinetic_energy(self, v: float, w: float) -> float:
        """T = M' v^2/2 + J' w^2/2 in J (platform plus wheel spin)."""
        return 0.5 * v * v / self._inv_m + 0.5 * w * w / self._inv_j


@compiled
def rk4_body_steps(x: float, y: float, th: float, v: float, w: float, pr: float,
                   pl: float, h: float, n: int, u_v: float, u_w: float, f_long: float,
                   dfl: float, coef: Any) -> State:
    """``n`` classical RK4 steps of ``h`` s of the equations of motion above, inputs held.

    Compiled when numba is installed (:mod:`firmware_py.core.jit`; the Python function
    is ``python_of(rk4_body_steps)``). In plain floats, valid Python and numba alike: the
    inputs' terms u_v = (tR + tL)/r and u_w = R (tR - tL)/r (eq. 10) and d F_lat come in
    formed, and the stages carry only (theta, v, w), on which the derivative depends;
    x, y, phi_R, phi_L are summed from the stage slopes. Every operation is the one
    :meth:`Dynamics.derivative` and the textbook stage sums do, in the same order, so the
    result is identical to them (``tests/unit/test_dynamics.py`` compares with a
    reference RK4). ``coef`` is (r m, R m, 2 K1/r^2, 2 K1 R^2/r^2, M d kg m, 1/M' 1/kg,
    1/J' 1/(kg m^2)): a float64 array for the compiled kernel (one array costs a call
    about what two floats do, and 20 arguments or more make every call build an argument
    tuple that waits for the garbage collector), a tuple of floats for the Python one.
    """
    r, big_r, fv, fw, md, inv_m, inv_j = (coef[0], coef[1], coef[2], coef[3], coef[4],
                                          coef[5], coef[6])
    hh = 0.5 * h
    c6 = h / 6.0
    for _ in range(n):
        # k1 at (th, v, w)
        a_x, a_y = v * math.cos(th), v * math.sin(th)
        a_v = (u_v - fv * v + md * w * w + f_long) * inv_m
        a_w = (u_w - fw * w - md * v * w + dfl) * inv_j
        a_r, a_l = (v + big_r * w) / r, (v - big_r * w) / r
        # k2 at s + h/2 k1
        t2, v2, w2 = th + hh * w, v + hh * a_v, w + hh * a_w
        b_x, b_y = v2 * math.cos(t2), v2 * math.sin(t2)
        b_v = (u_v - fv * v2 + md * w2 * w2 + f_long) * inv_m
        b_w = (u_w - fw * w2 - md * v2 * w2 + dfl) * inv_j
        b_r, b_l = (v2 + big_r * w2) / r, (v2 - big_r * w2) / r
        # k3 at s + h/2 k2
        t3, v3, w3 = th + hh * w2, v + hh * b_v, w + hh * b_w
        c_x, c_y = v3 * math.cos(t3), v3 * math.sin(t3)
        c_v = (u_v - fv * v3 + md * w3 * w3 + f_long) * inv_m
        c_w = (u_w - fw * w3 - md * v3 * w3 + dfl) * inv_j
        c_r, c_l = (v3 + big_r * w3) / r, (v3 - big_r * w3) / r
        # k4 at s + h k3
        t4, v4, w4 = th + h * w3, v + h * c_v, w + h * c_w
        d_x, d_y = v4 * math.cos(t4), v4 * math.sin(t4)
        d_v = (u_v - fv * v4 + md * w4 * w4 + f_long) * inv_m
        d_w = (u_w - fw * w4 - md * v4 * w4 + dfl) * inv_j
        d_r, d_l = (v4 + big_r * w4) / r, (v4 - big_r * w4) / r
        x = x + c6 * (a_x + 2.0 * b_x + 2.0 * c_x + d_x)
        y = y + c6 * (a_y + 2.0 * b_y + 2.0 * c_y + d_y)
        th = th + c6 * (w + 2.0 * w2 + 2.0 * w3 + w4)
        v = v + c6 * (a_v + 2.0 * b_v + 2.0 * c_v + d_v)
        w = w + c6 * (a_w + 2.0 * b_w + 2.0 * c_w + d_w)
        pr = pr + c6 * (a_r + 2.0 * b_r + 2.0 * c_r + d_r)
        pl = pl + c6 * (a_l + 2.0 * b_l + 2.0 * c_l + d_l)
    return x, y, th, v, w, pr, pl


def wheel_accel_mass_matrix(params: RobotParams, wr: float, wl: float, tau_r: float,
                            tau_l: float, offset_terms: bool = True) -> tuple[float, float]:
    """Wheel accelerations from the paper's mass-matrix form, eq. (7)-(8), in rad/s^2.

    [[A, B], [B, A]] [wR', wL'] = [tR - K1 wR, tL - K1 wL] + h, where h maps the offset
    terms (generalised forces M d w^2 on v and -M d v w on w) to the wheels through
    dv/dwR = r/2, dw/dwR = r/(2R). Used to cross-check :class:`Dynamics`.
    """
    r, big_r = params.wheel_radius_m, params.half_track_m
    v = 0.5 * r * (wr + wl)
    w = r * (wr - wl) / (2.0 * big_r)
    md = params.mass_kg * params.com_offset_m if offset_terms else 0.0
    q_v, q_w = md * w * w, -md * v * w
    h_r = q_v * r / 2.0 + q_w * r / (2.0 * big_r)
    h_l = q_v * r / 2.0 - q_w * r / (2.0 * big_r)
    a, b = params.coeff_a, params.coeff_b
    k1 = params.friction_nms_per_rad
    rhs_r = tau_r - k1 * wr + h_r
    rhs_l = tau_l - k1 * wl + h_l
    det = a * a - b * b
    return (a * rhs_r - b * rhs_l) / det, (-b * rhs_r + a * rhs_l) / det
