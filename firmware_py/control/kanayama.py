"""Kanayama's tracking law (Kanayama et al., 1990) with reference feedforward.

Errors in the robot frame:
    e_x = cos(th) dx + sin(th) dy,  e_y = -sin(th) dx + cos(th) dy,  e_th = wrap(th_r - th)
Law:
    v_d = v_r cos(e_th) + kx e_x
    w_d = w_r + v_r (ky e_y + kth sin(e_th))
where v_r, w_r, th_r come from the reference's own derivatives. Not in the paper: it
removes the positioning PD's lag on a moving reference (PAPER_NOTES.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_py.control.references import RefSample
from firmware_py.core.config import rng
from firmware_py.core.robot import wrap_angle


@dataclass(frozen=True, slots=True)
class KanayamaGains:
    kx: float = field(default=1.0, metadata=rng(0.0, 100.0, doc="1/s"))
    ky: float = field(default=8.0, metadata=rng(0.0, 1000.0, doc="1/m^2"))
    kth: float = field(default=3.0, metadata=rng(0.0, 100.0, doc="1/m"))


class Kanayama:
    __slots__ = ("g", "e_x", "e_y", "e_theta", "_kx", "_ky", "_kth")

    def __init__(self, gains: KanayamaGains) -> None:
        self.g = gains
        self._kx, self._ky, self._kth = float(gains.kx), float(gains.ky), float(gains.kth)
        self.e_x = self.e_y = self.e_theta = 0.0

    def reset(self) -> None:
        self.e_x = self.e_y = self.e_theta = 0.0

    def tracking_errors(self) -> tuple[float, float]:
        """(e_x m, e_theta rad) of the last update."""
        return self.e_x, self.e_theta

    def update(self, x: float, y: float, theta: float, ref: RefSample, dt_s: float
               ) -> tuple[float, float]:
        """(v_d m/s, w_d rad/s); ``dt_s`` is unused (the law is static).

        v_r, theta_r and w_r are :class:`RefSample`'s ``speed``, ``heading`` and
        ``turn_rate``, computed here once from the same terms (the hot path)."""
        dx, dy = ref.x - x, ref.y - y
        c, s = math.cos(theta), math.sin(theta)
        ex, ey = c * dx + s * dy, -s * dx + c * dy
        rdx, rdy = ref.dx, ref.dy
        vr = math.hypot(rdx, rdy)
        heading = math.atan2(rdy, rdx) if vr > 1e-9 else 0.0
        v2 = rdx * rdx + rdy * rdy
        turn = (rdx * ref.ddy - rdy * ref.ddx) / v2 if v2 > 1e-12 else 0.0
        eth = wrap_angle(heading - theta)
        self.e_x, self.e_y, self.e_theta = ex, ey, eth
        vd = vr * math.cos(eth) + self._kx * ex
        return vd, turn + vr * (self._ky * ey + self._kth * math.sin(eth))
