"""Reference trajectories with exact first and second time derivatives.

Each reference maps time t in s to a :class:`RefSample`: position (m), velocity (m/s) and
acceleration (m/s^2) in the world frame; from them the reference heading
theta_r = atan2(y', x'), speed v_r = |(x', y')| and turn rate
w_r = (x' y'' - y' x'') / v_r^2, which Kanayama's law uses as feedforward.

:meth:`Reference.sample` fills a :class:`RefSample`; the control cycle samples with the
kernel :func:`reference_sample` instead, on the ``F_`` block of its flat container
(:mod:`~firmware_py.control.layout`; the same numbers, ``tests/unit/test_references.py``),
and shows the sample as a :class:`RefView`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from firmware_py.control.layout import (
    F_AMP,
    F_CX,
    F_CY,
    F_DDX,
    F_DDY,
    F_DX,
    F_DY,
    F_KIND,
    F_SPEED,
    F_T0,
    F_W,
    F_X,
    F_Y,
    Slot,
)
from firmware_py.control.reference_spec import REF_KINDS, ReferenceSpec
from firmware_py.core.jit import compiled


class _Derived:
    """v_r, theta_r and w_r of a sample's (dx, dy, ddx, ddy)."""

    __slots__ = ()
    dx: float
    dy: float
    ddx: float
    ddy: float

    @property
    def speed(self) -> float:
        """v_r in m/s."""
        return math.hypot(self.dx, self.dy)

    @property
    def heading(self) -> float:
        """theta_r in rad (0 when standing)."""
        return math.atan2(self.dy, self.dx) if self.speed > 1e-9 else 0.0

    @property
    def turn_rate(self) -> float:
        """w_r in rad/s (0 when standing)."""
        v2 = self.dx * self.dx + self.dy * self.dy
        return (self.dx * self.ddy - self.dy * self.ddx) / v2 if v2 > 1e-12 else 0.0


@dataclass(slots=True)
class RefSample(_Derived):
    x: float = 0.0
    y: float = 0.0
    dx: float = 0.0
    dy: float = 0.0
    ddx: float = 0.0
    ddy: float = 0.0


class RefView(_Derived):
    """The sample in the ``F_`` block of a flat container (what :func:`reference_sample`
    wrote last), with :class:`RefSample`'s attributes: point (x, y) m, velocity (dx, dy)
    m/s, acceleration (ddx, ddy) m/s^2."""

    __slots__ = ("_s",)

    def __init__(self, s: Any) -> None:
        self._s = s

    x = Slot(F_X, "x_r, m.")
    y = Slot(F_Y, "y_r, m.")
    dx = Slot(F_DX, "x_r', m/s.")
    dy = Slot(F_DY, "y_r', m/s.")
    ddx = Slot(F_DDX, "x_r'', m/s^2.")
    ddy = Slot(F_DDY, "y_r'', m/s^2.")


@compiled
def reference_sample(s: Any, t: float) -> None:
    """:meth:`Reference.sample` at control time ``t`` s on the ``F_`` block of ``s`` (the
    reference's own time is t - F_T0; its constants as :meth:`Reference.bind` wrote
    them): the point, velocity and acceleration into F_X, F_Y, F_DX .. F_DDY, by the same
    operations in the same order. Compiled with numba when installed, the same function
    as Python on a list (:mod:`firmware_py.core.jit`)."""
    t = t - s[F_T0]
    kind = s[F_KIND]
    cx, cy, a, w = s[F_CX], s[F_CY], s[F_AMP], s[F_W]
    if kind == 0.0:  # setpoint
        x, y, dx, dy, ddx, ddy = cx, cy, 0.0, 0.0, 0.0, 0.0
    elif kind == 1.0:  # lemniscate (Gerono)
        sn, cs = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
        x, y = cx + a * sn, cy + 0.5 * a * s2
        dx, dy = a * w * cs, a * w * c2
        ddx, ddy = -a * w * w * sn, -2.0 * a * w * w * s2
    elif kind == 2.0:  # lemniscate_bernoulli
        sn, cs = math.sin(w * t), math.cos(w * t)
        s2 = sn * sn
        d = 1.0 + s2
        x, y = cx + a * cs / d, cy + a * sn * cs / d
        dx = a * w * (-sn * (3.0 - s2)) / (d * d)
        dy = a * w * (1.0 - 3.0 * s2) / (d * d)
        ddx = a * w * w * cs * (-3.0 + 12.0 * s2 - s2 * s2) / (d * d * d)
        ddy = a * w * w * sn * cs * (6.0 * s2 - 10.0) / (d * d * d)
    elif kind == 3.0:  # sinusoid
        vx = s[F_SPEED]
        sn, cs = math.sin(w * t), math.cos(w * t)
        x, y = cx + vx * t, cy + a * sn
        dx, dy = vx, a * w * cs
        ddx, ddy = 0.0, -a * w * w * sn
    else:  # circle
        sn, cs = math.sin(w * t), math.cos(w * t)
        x, y = cx + a * sn, cy + a * (1.0 - cs)
        dx, dy = a * w * cs, a * w * sn
        ddx, ddy = -a * w * w * sn, a * w * w * cs
    s[F_X], s[F_Y], s[F_DX], s[F_DY], s[F_DDX], s[F_DDY] = x, y, dx, dy, ddx, ddy


class Reference:
    """Evaluates a :class:`ReferenceSpec`; ``sample(t, out)`` fills ``out`` in place."""

    __slots__ = ("spec", "_w")

    def __init__(self, spec: ReferenceSpec) -> None:
        self.spec = spec
        self._w = 2.0 * math.pi / spec.period_s

    def bind(self, s: Any, t0_s: float = 0.0) -> None:
        """Write the reference's constants into the ``F_`` block of ``s`` for
        :func:`reference_sample`, its t = 0 at control time ``t0_s``."""
        spec = self.spec
        s[F_KIND] = float(REF_KINDS.index(spec.kind))
        s[F_CX], s[F_CY] = float(spec.centre[0]), float(spec.centre[1])
        s[F_AMP], s[F_W] = float(spec.amplitude_m), self._w
        s[F_SPEED], s[F_T0] = float(spec.speed_m_s), float(t0_s)

    def sample(self, t: float, out: RefSample | None = None) -> RefSample:
        s = out if out is not None else RefSample()
        cx, cy = self.spec.centre
        a, w, kind = self.spec.amplitude_m, self._w, self.spec.kind
        if kind == "setpoint":
            s.x, s.y, s.dx, s.dy, s.ddx, s.ddy = cx, cy, 0.0, 0.0, 0.0, 0.0
        elif kind == "lemniscate":
            sn, cs = math.sin(w * t), math.cos(w * t)
            s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
            s.x, s.y = cx + a * sn, cy + 0.5 * a * s2
            s.dx, s.dy = a * w * cs, a * w * c2
            s.ddx, s.ddy = -a * w * w * sn, -2.0 * a * w * w * s2
        elif kind == "lemniscate_bernoulli":
            # theta = W t; with s = sin, c = cos, D = 1 + s^2 (derivatives in theta):
            # x/a = c/D, x' = -s (3 - s^2)/D^2, x'' = c (-3 + 12 s^2 - s^4)/D^3
            # y/a = s c/D, y' = (1 - 3 s^2)/D^2, y'' = s c (6 s^2 - 10)/D^3
            sn, cs = math.sin(w * t), math.cos(w * t)
            s2 = sn * sn
            d = 1.0 + s2
            s.x, s.y = cx + a * cs / d, cy + a * sn * cs / d
            s.dx = a * w * (-sn * (3.0 - s2)) / (d * d)
            s.dy = a * w * (1.0 - 3.0 * s2) / (d * d)
            s.ddx = a * w * w * cs * (-3.0 + 12.0 * s2 - s2 * s2) / (d * d * d)
            s.ddy = a * w * w * sn * cs * (6.0 * s2 - 10.0) / (d * d * d)
        elif kind == "sinusoid":
            vx = self.spec.speed_m_s
            sn, cs = math.sin(w * t), math.cos(w * t)
            s.x, s.y = cx + vx * t, cy + a * sn
            s.dx, s.dy = vx, a * w * cs
            s.ddx, s.ddy = 0.0, -a * w * w * sn
        else:  # circle
            sn, cs = math.sin(w * t), math.cos(w * t)
            s.x, s.y = cx + a * sn, cy + a * (1.0 - cs)
            s.dx, s.dy = a * w * cs, a * w * sn
            s.ddx, s.ddy = -a * w * w * sn, a * w * w * cs
        return s
