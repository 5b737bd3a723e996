"""Robot parameters, the wheel/body velocity maps and the paper's dynamic coefficients.

This is the one piece shared by the controller (which knows only the *nominal* parameters)
and the plant (which integrates the *true* ones): the kinematic maps of eq. (2) and the
coefficients A, B of eq. (9) are written once, here.

Conventions: r is the wheel RADIUS in m, D the track width in m, R = D/2 the half track,
d the distance of the mass centre C ahead of the axle centre A in m. Wheel speeds are in
rad/s, body speeds v in m/s and w in rad/s, torques in Nm. ``I_A`` follows the paper's
eq. (9), where ``I_A + M d^2`` is the yaw inertia about A: so ``I_A`` is the yaw inertia
about C (docs/paper.md, Errata, E6).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from firmware_py.core.config import ConfigError, rng
from firmware_py.core.jit import compiled, equation


@dataclass(frozen=True, slots=True)
class RobotParams:
    """Physical parameters of the differential-drive robot (the paper's Section VI.A)."""

    wheel_radius_m: float = field(default=0.08, metadata=rng(0.0, 1.0, lo_open=True))
    track_width_m: float = field(default=0.4, metadata=rng(0.0, 5.0, lo_open=True))
    com_offset_m: float = field(default=0.1, metadata=rng(-1.0, 1.0))
    mass_kg: float = field(default=5.0, metadata=rng(0.0, 1000.0, lo_open=True))
    yaw_inertia_kgm2: float = field(default=0.05, metadata=rng(0.0, 100.0, lo_open=True))
    wheel_mass_kg: float = field(default=0.1, metadata=rng(0.0, 100.0))
    wheel_inertia_kgm2: float = field(default=0.0005, metadata=rng(0.0, 10.0))
    #: Viscous friction per wheel K1 in N m s/rad; the paper fixes K1/A = 0.5 1/s.
    friction_nms_per_rad: float = field(default=0.00625, metadata=rng(0.0, 10.0))
    torque_limit_nm: float = field(default=2.0, metadata=rng(0.0, 100.0, lo_open=True))

    def validate(self, source: str, prefix: str) -> None:
        if self.coeff_a - self.coeff_b <= 0.0:
            raise ConfigError(source, prefix or "robot", "A - B must be > 0 (yaw inertia)")

    # --- eq. (9) -------------------------------------------------------------------------
    @property
    def half_track_m(self) -> float:
        return 0.5 * self.track_width_m

    @property
    def yaw_inertia_about_axle(self) -> float:
        """I_A + M d^2 of eq. (9), kg m^2."""
        return self.yaw_inertia_kgm2 + self.mass_kg * self.com_offset_m**2

    @property
    def coeff_a(self) -> float:
        """A = M r^2/4 + (I_A + M d^2) r^2/(4 R^2) + I_0, eq. (9), kg m^2."""
        r, big_r = self.wheel_radius_m, self.half_track_m
        return (self.mass_kg * r * r / 4.0
                + self.yaw_inertia_about_axle * r * r / (4.0 * big_r * big_r)
                + self.wheel_inertia_kgm2)

    @property
    def coeff_b(self) -> float:
        """B = M r^2/4 - (I_A + M d^2) r^2/(4 R^2), eq. (9), kg m^2."""
        r, big_r = self.wheel_radius_m, self.half_track_m
        return (self.mass_kg * r * r / 4.0
                - self.yaw_inertia_about_axle * r * r / (4.0 * big_r * big_r))

    # --- decoupled (v, w) form of eq. (10) ---------------------------------------------
    @property
    def ax_diag(self) -> tuple[float, float]:
        """Ax = diag(-K1/(A+B), -K1/(A-B)) in 1/s (eq. 10, linear part)."""
        k1 = self.friction_nms_per_rad
        return (-k1 / (self.coeff_a + self.coeff_b), -k1 / (self.coeff_a - self.coeff_b))

    @property
    def bu(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Bu of eq. (10): [[b_v, b_v], [b_w, -b_w]], b_v = r/(2(A+B)), b_w = r/(2R(A-B))."""
        r = self.wheel_radius_m
        b_v = r / (2.0 * (self.coeff_a + self.coeff_b))
        b_w = r / (2.0 * self.half_track_m * (self.coeff_a - self.coeff_b))
        return ((b_v, b_v), (b_w, -b_w))

    def with_payload(self, mass_kg: float, inertia_kgm2: float) -> RobotParams:
        """The same robot carrying a payload at its mass centre."""
        return dataclasses.replace(self, mass_kg=self.mass_kg + mass_kg,
                                   yaw_inertia_kgm2=self.yaw_inertia_kgm2 + inertia_kgm2)


def body_from_wheels(wr_rad_s: float, wl_rad_s: float, r: float, track: float
                     ) -> tuple[float, float]:
    """Eq. (2), corrected: v = r/2 (wR + wL) m/s, w = r/D (wR - wL) rad/s."""
    return 0.5 * r * (wr_rad_s + wl_rad_s), r * (wr_rad_s - wl_rad_s) / track


#: :func:`body_from_wheels` compiled for the kernels of the hot path (the same function
#: without numba or with RBFBOT_JIT=0; :mod:`firmware_py.core.jit`).
body_from_wheels_kernel = compiled(body_from_wheels)
#: :func:`body_from_wheels` for kernels that inline the equations (the batch's lanes).
body_from_wheels_equation = equation(body_from_wheels)


def wheels_from_body(v_m_s: float, w_rad_s: float, r: float, track: float
                     ) -> tuple[float, float]:
    """Inverse of eq. (2): wR = (v + w D/2)/r, wL = (v - w D/2)/r in rad/s."""
    half = 0.5 * track
    return (v_m_s + w_rad_s * half) / r, (v_m_s - w_rad_s * half) / r


def wrap_angle(a: float) -> float:
    """Wrap an angle in rad into [-pi, pi)."""
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return -math.pi if w >= math.pi else w  # the modulo can round up to exactly 2 pi


#: :func:`wrap_angle` compiled for the kernels of the hot path (the same function without
#: numba or with RBFBOT_JIT=0; :mod:`firmware_py.core.jit`).
wrap_angle_kernel = compiled(wrap_angle)


def load_robot(name_or_path: str) -> RobotParams:
    """A robot file: a name in ``robot/`` of the config folders, or a path."""
    from firmware_py.core.config import load, resolve

    return load(RobotParams, resolve(name_or_path, "robot"))
