"""Full rigid-body dynamics of the differential-drive robot, in (v, w) form, and RK4.

With the mass centre C a distance d ahead of the axle centre A, the Lagrangian with the
rolling constraints gives (reduced to the body speeds v of A in m/s and w in rad/s):

    M' v' = (tR + tL)/r - (2 K1/r^2) v + M d w^2        + F_long
    J' w' = R (tR - tL)/r - (2 K1 R^2/r^2) w - M d v w  + d F_lat

with M' = M + 2 I0/r^2, J' = I_A + M d^2 + 2 R^2 I0/r^2. Multiplying by r^2/2 and
r^2/(2 R^2) gives exactly the decoupled form of the paper's eq. (7)-(10) with
A + B and A - B, plus the offset terms ``M d w^2`` and ``-M d v w`` the paper drops
(PAPER_NOTES.md). Those two terms do no work (v M d w^2 - w M d v w = 0), which the
energy-balance test checks. F_long and F_lat are an external force at C, in N, along and
across the heading.

State vector: (x, y, theta, v, w, phi_R, phi_L); m, m, rad, m/s, rad/s, rad, rad.
"""

from __future__ import annotations

import math

from firmware_py.core.robot import RobotParams

State = tuple[float, float, float, float, float, float, float]


class Dynamics:
    """The equations of motion for one set of (true) robot parameters.

    ``offset_terms=False`` gives the paper's literal linear model (f(X) = Ax X).
    """

    __slots__ = ("params", "offset_terms", "_r", "_big_r", "_inv_m", "_inv_j", "_fv", "_fw",
                 "_md", "_d")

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
        f = self.derivative
        k1 = f(s, tau_r, tau_l, f_long, f_lat)
        h = 0.5 * dt
        s2 = tuple(a + h * b for a, b in zip(s, k1))
        k2 = f(s2, tau_r, tau_l, f_long, f_lat)  # type: ignore[arg-type]
        s3 = tuple(a + h * b for a, b in zip(s, k2))
        k3 = f(s3, tau_r, tau_l, f_long, f_lat)  # type: ignore[arg-type]
        s4 = tuple(a + dt * b for a, b in zip(s, k3))
        k4 = f(s4, tau_r, tau_l, f_long, f_lat)  # type: ignore[arg-type]
        c = dt / 6.0
        return tuple(  # type: ignore[return-value]
            a + c * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)
        )

    def kinetic_energy(self, v: float, w: float) -> float:
        """T = M' v^2/2 + J' w^2/2 in J (platform plus wheel spin)."""
        return 0.5 * v * v / self._inv_m + 0.5 * w * w / self._inv_j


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
