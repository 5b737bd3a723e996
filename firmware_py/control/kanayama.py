"""Kanayama's tracking law (Kanayama et al., 1990) with reference feedforward.

Errors in the robot frame:
    e_x = cos(th) dx + sin(th) dy,  e_y = -sin(th) dx + cos(th) dy,  e_th = wrap(th_r - th)
Law:
    v_d = v_r cos(e_th) + kx e_x
    w_d = w_r + v_r (ky e_y + kth sin(e_th))
where v_r, w_r, th_r come from the reference's own derivatives. Not in the paper: it
removes the positioning PD's lag on a moving reference (docs/paper.md, Errata, E10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from firmware_py.control.laws import LawEntry
from firmware_py.control.layout import K_END, K_ETH, K_EX, K_EY, K_KTH, K_KX, K_KY, Slot
from firmware_py.control.references import RefSample
from firmware_py.core import jit
from firmware_py.core.config import rng
from firmware_py.core.jit import compiled, equation
from firmware_py.core.robot import wrap_angle_kernel


@dataclass(frozen=True, slots=True)
class KanayamaGains:
    kx: float = field(default=1.0, metadata=rng(0.0, 100.0, doc="1/s"))
    ky: float = field(default=8.0, metadata=rng(0.0, 1000.0, doc="1/m^2"))
    kth: float = field(default=3.0, metadata=rng(0.0, 100.0, doc="1/m"))


@equation
def reference_feedforward(rdx: float, rdy: float, rddx: float, rddy: float, vr: float
                          ) -> tuple[float, float]:
    """(theta_r rad, w_r rad/s) of a reference sample with velocity (rdx, rdy) m/s,
    acceleration (rddx, rddy) m/s^2 and speed vr = |r'| m/s: theta_r = atan2(r') (0 when
    standing, vr <= 1e-9), w_r = (r'_x r''_y - r'_y r''_x) / |r'|^2 (0 below 1e-12)."""
    heading = math.atan2(rdy, rdx) if vr > 1e-9 else 0.0
    v2 = rdx * rdx + rdy * rdy
    turn = (rdx * rddy - rdy * rddx) / v2 if v2 > 1e-12 else 0.0
    return heading, turn


@equation
def kanayama_speeds(dx: float, dy: float, c: float, sn: float, ce: float, se: float,
                    vr: float, wr: float, kx: float, ky: float, kth: float
                    ) -> tuple[float, float, float, float]:
    """The law of the module doc: (v_d m/s, w_d rad/s, e_x m, e_y m) for the position error
    (dx, dy) = r - p in the world frame (m), (c, sn) = (cos theta, sin theta) of the
    robot's heading, (ce, se) = (cos e_th, sin e_th) of the heading error, the reference's
    speed vr m/s and turn rate wr rad/s, and the gains kx 1/s, ky 1/m^2, kth 1/m."""
    ex, ey = c * dx + sn * dy, -sn * dx + c * dy
    vd = vr * ce + kx * ex
    return vd, wr + vr * (ky * ey + kth * se), ex, ey


@compiled
def kanayama_law(s: Any, x: float, y: float, theta: float, rx: float, ry: float,
                 rdx: float, rdy: float, rddx: float, rddy: float, vr: float
                 ) -> tuple[float, float]:
    """:func:`kanayama_speeds` on the law's block of ``s`` (the ``K_`` positions of
    :mod:`~firmware_py.control.layout`; the errors are stored there): (v_d m/s,
    w_d rad/s) for the pose (x m, y m, theta rad) and the reference's point (rx, ry) m,
    velocity (rdx, rdy) m/s and acceleration (rddx, rddy) m/s^2, with theta_r and w_r
    from :func:`reference_feedforward` and e_th = wrap(theta_r - theta). ``vr`` = |r'| =
    math.hypot(rdx, rdy) comes in formed: CPython's hypot and the libm one numba calls
    differ in the last bit now and then. Compiled with numba when installed, the same
    function as Python on a list (:mod:`firmware_py.core.jit`)."""
    heading, turn = reference_feedforward(rdx, rdy, rddx, rddy, vr)
    eth = wrap_angle_kernel(heading - theta)
    vd, wd, ex, ey = kanayama_speeds(rx - x, ry - y, math.cos(theta), math.sin(theta),
                                     math.cos(eth), math.sin(eth), vr, turn, s[K_KX],
                                     s[K_KY], s[K_KTH])
    s[K_EX], s[K_EY], s[K_ETH] = ex, ey, eth
    return vd, wd


class Kanayama:
    __slots__ = ("g", "_s")

    def __init__(self, gains: KanayamaGains) -> None:
        self.g = gains
        self._s: Any = jit.buffer_for(kanayama_law, K_END)
        s = self._s
        s[K_KX], s[K_KY], s[K_KTH] = float(gains.kx), float(gains.ky), float(gains.kth)
        self.reset()

    def bind(self, s: Any) -> None:
        """Move the state into ``s``, a container of the same kind (at the same
        positions): the control stack's."""
        s[K_KX:K_END] = self._s[K_KX:K_END]
        self._s = s

    def reset(self) -> None:
        s = self._s
        s[K_EX] = s[K_EY] = s[K_ETH] = 0.0

    e_x = Slot(K_EX, "Along-track error of the last update, m.", writable=False)
    e_y = Slot(K_EY, "Cross-track error of the last update, m.", writable=False)
    e_theta = Slot(K_ETH, "Heading error of the last update, rad.", writable=False)

    def tracking_errors(self) -> tuple[float, float]:
        """(e_x m, e_theta rad) of the last update."""
        return self.e_x, self.e_theta

    def update(self, x: float, y: float, theta: float, ref: RefSample, dt_s: float
               ) -> tuple[float, float]:
        """(v_d m/s, w_d rad/s); ``dt_s`` is unused (the law is static).

        v_r, theta_r and w_r are :class:`RefSample`'s ``speed``, ``heading`` and
        ``turn_rate``, computed in :func:`kanayama_law` once from the same terms (the hot
        path)."""
        rdx, rdy = ref.dx, ref.dy
        return kanayama_law(self._s, x, y, theta, ref.x, ref.y, rdx, rdy, ref.ddx,
                            ref.ddy, math.hypot(rdx, rdy))


#: The law's registry entry (:mod:`firmware_py.control.registry`).
LAW = LawEntry("kanayama", KanayamaGains, lambda s, _c: Kanayama(s), lanes=True)
