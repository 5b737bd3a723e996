"""The batch kernel's stages on one lane: the scalar functions its period loop
(:mod:`firmware_py.sim.lanes.group`) calls for each robot, inlined into the loops over the
lanes. Where a stage is a law's, it calls the law's own equation
(:func:`firmware_py.core.jit.equation`); the departures from the single runs' arithmetic
are listed in :mod:`firmware_py.sim.batch_jit`."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from firmware_py.control.filters import filtered_derivative
from firmware_py.control.kanayama import kanayama_speeds, reference_feedforward
from firmware_py.control.torque_guard import guard_equation
from firmware_py.core import jit
from firmware_py.core.robot import body_from_wheels_equation
from firmware_py.sim.lanes.columns import (
    F_COS_H,
    F_HEADING,
    F_SIN_H,
    F_TURN,
    F_VR,
    F_X,
    F_Y,
    LANES,
    N_COLUMNS,
    ROTATE_TAYLOR_MAX,
    TWO_PI,
)

try:  # the optional extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is missing
    numba = None

def _jit(**kw: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """numba.njit with ``kw``, ``fastmath={'contract'}`` only (fused multiply-add; no
    flag that changes NaN, inf or signed zeros: see the module doc) and numpy's error
    model (a float division by zero gives inf or NaN as IEEE says instead of raising:
    Python's ZeroDivisionError check is a branch in every division, which stops a loop
    over lanes from vectorising; every divisor of the loop is a validated setting or is
    guarded, as in the single modules); the plain function where numba is missing (never
    called then: see run_kernel)."""
    def wrap(f: Callable[..., Any]) -> Callable[..., Any]:
        if numba is None:
            return f
        return numba.njit(cache=jit.CACHE, fastmath={"contract"}, error_model="numpy",
                          **kw)(f)
    return wrap


_prange = numba.prange if numba is not None else range


# 1/n! of the cos and sin series of :func:`_rotate`, rounded
_C4, _C6, _C8 = 1.0 / 24.0, 1.0 / 720.0, 1.0 / 40320.0
_S3, _S5, _S7, _S9 = 1.0 / 6.0, 1.0 / 120.0, 1.0 / 5040.0, 1.0 / 362880.0


@_jit(inline='always')
def _rotate_series(c: float, s: float, d: float) -> tuple[float, float]:
    """(cos(a + d), sin(a + d)) from (c, s) = (cos a, sin a) by the Taylor series of cos d
    and sin d (good for |d| < ROTATE_TAYLOR_MAX: see :func:`_rotate`); no branch, so a
    loop over lanes of it vectorises."""
    d2 = d * d
    cd = 1.0 - d2 * (0.5 - d2 * (_C4 - d2 * (_C6 - d2 * _C8)))
    sd = d * (1.0 - d2 * (_S3 - d2 * (_S5 - d2 * (_S7 - d2 * _S9))))
    return c * cd - s * sd, s * cd + c * sd


@_jit(inline='always')
def _small(d: float) -> bool:
    """|d| < ROTATE_TAYLOR_MAX: the series of :func:`_rotate_series` holds."""
    return -ROTATE_TAYLOR_MAX < d < ROTATE_TAYLOR_MAX


@_jit()
def _rotate(c: float, s: float, d: float) -> tuple[float, float]:
    """(cos(a + d), sin(a + d)) from (c, s) = (cos a, sin a): the rotation by d rad.

    For |d| < ROTATE_TAYLOR_MAX = 1/64, cos d = 1 - d^2/2 + d^4/24 - d^6/720 + d^8/8!
    and sin d = d - d^3/6 + d^5/120 - d^7/7! + d^9/9! (:func:`_rotate_series`): the first
    omitted terms, d^10/10! < 1e-24 and d^11/11! < 1e-27 relative to d, are far below an
    ulp. Otherwise libm's. The coefficients are rounded reciprocals, multiplied (d2 *
    (1/8!), not d2/8!: no division on the heading's chain); they round differently only
    in terms below 1e-19 of the result.
    """
    if _small(d):
        return _rotate_series(c, s, d)
    cd, sd = math.cos(d), math.sin(d)
    return c * cd - s * sd, s * cd + c * sd


@_jit(inline='always')
def _rot(c: float, s: float, d: float, series: bool) -> tuple[float, float]:
    """:func:`_rotate_series` if ``series`` (the caller checks |d|), else :func:`_rotate`."""
    if series:
        return _rotate_series(c, s, d)
    return _rotate(c, s, d)


@_jit(inline='always')
def _encoder(phi: float, omega: float, sign: float, cpr: float, inv_cpr: float,
             sign_turn: float, k_f: float, vel_f: float, first: bool) -> tuple[float, float]:
    """One wheel's (position turns, filtered velocity turns/s) as Encoder.sample: turns =
    floor(sign phi/2pi cpr)/cpr (cpr > 0), vel_f += (vel - vel_f) k_f (k_f = min(1,
    dt/tau), 0 for no filter; the first sample sets it), vel = sign omega/2pi formed as
    omega (sign/2pi) (sign_turn); the noise is added by the caller. The division by cpr
    is a multiplication by inv_cpr = 1/cpr (exact for a power of two)."""
    turns = sign * phi / TWO_PI
    if cpr > 0.0:
        turns = np.floor(turns * cpr) * inv_cpr
    vel = omega * sign_turn
    if first or k_f == 0.0:
        vel_f = vel
    else:
        vel_f += (vel - vel_f) * k_f
    return turns, vel_f


@_jit(inline='always')
def _odometry(pos_r: float, pos_l: float, vel_r: float, vel_l: float, prev_r: float,
              prev_l: float, x: float, y: float, th: float, c: float, s: float, r: float,
              track: float, primed: bool, series: bool
              ) -> tuple[float, float, float, float, float, float, float, bool]:
    """Odometry.update: (ds, dtheta) of the wheels' position change and (v, w) of their
    speeds by eq. (2), :func:`~firmware_py.core.robot.body_from_wheels`; the pose
    integrated at the midpoint heading theta + dtheta/2, rotated from (c, s) = cos, sin of
    theta. Wheel input in turns, turns/s. Returns (x m, y m, theta rad, cos theta,
    sin theta, v m/s, w rad/s, ok), cos and sin rotated by dtheta (by the series alone if
    ``series``; ok: then |dtheta| was small enough for it)."""
    ok = True
    if primed:
        d_r = (pos_r - prev_r) * TWO_PI
        d_l = (pos_l - prev_l) * TWO_PI
        ds, dth = body_from_wheels_equation(d_r, d_l, r, track)
        ok = _small(dth)
        cm, sm = _rot(c, s, 0.5 * dth, series)
        x += ds * cm
        y += ds * sm
        th += dth
        c, s = _rot(c, s, dth, series)
    v, w = body_from_wheels_equation(vel_r * TWO_PI, vel_l * TWO_PI, r, track)
    return x, y, th, c, s, v, w, ok


@_jit()
def _reference(kind: int, cx: float, cy: float, a: float, w: float, speed: float,
               t: float) -> tuple[float, float, float, float, float, float]:
    """Reference.sample at t s: (x, y m, x', y' m/s, x'', y'' m/s^2) of each kind."""
    if kind == 0:  # setpoint
        return cx, cy, 0.0, 0.0, 0.0, 0.0
    if kind == 1:  # Gerono lemniscate
        sn, cs = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
        return (cx + a * sn, cy + 0.5 * a * s2, a * w * cs, a * w * c2, -a * w * w * sn,
                -2.0 * a * w * w * s2)
    if kind == 2:  # Bernoulli lemniscate, D = 1 + sin^2(W t)
        sn, cs = math.sin(w * t), math.cos(w * t)
        s2 = sn * sn
        d = 1.0 + s2
        return (cx + a * cs / d, cy + a * sn * cs / d,
                a * w * (-sn * (3.0 - s2)) / (d * d), a * w * (1.0 - 3.0 * s2) / (d * d),
                a * w * w * cs * (-3.0 + 12.0 * s2 - s2 * s2) / (d * d * d),
                a * w * w * sn * cs * (6.0 * s2 - 10.0) / (d * d * d))
    if kind == 3:  # sinusoid
        sn, cs = math.sin(w * t), math.cos(w * t)
        return cx + speed * t, cy + a * sn, speed, a * w * cs, 0.0, -a * w * w * sn
    sn, cs = math.sin(w * t), math.cos(w * t)  # circle
    return (cx + a * sn, cy + a * (1.0 - cs), a * w * cs, a * w * sn, -a * w * w * sn,
            a * w * w * cs)


@_jit()
def _feedforward(dx: float, dy: float, ddx: float, ddy: float
                 ) -> tuple[float, float, float, float, float]:
    """(v_r m/s, w_r rad/s, theta_r rad, cos theta_r, sin theta_r) of a reference sample:
    v_r = |(x', y')|, theta_r and w_r by the kinematic law's own
    :func:`~firmware_py.control.kanayama.reference_feedforward`."""
    vr = math.hypot(dx, dy)
    heading, turn = reference_feedforward(dx, dy, ddx, ddy, vr)
    return vr, turn, heading, math.cos(heading), math.sin(heading)


@_jit()
def _reference_table(kind: int, cx: float, cy: float, a: float, w: float, speed: float,
                     k0: int, n_k: int, dt: float, out: np.ndarray) -> None:
    """The shared reference of steps k0 .. k0 + n_k - 1 (t = k dt) into ``out`` (F_ cols)."""
    for j in range(n_k):
        x, y, dx, dy, ddx, ddy = _reference(kind, cx, cy, a, w, speed, (k0 + j) * dt)
        vr, turn, heading, ch, sh = _feedforward(dx, dy, ddx, ddy)
        out[j, F_X], out[j, F_Y], out[j, F_VR], out[j, F_TURN] = x, y, vr, turn
        out[j, F_HEADING], out[j, F_COS_H], out[j, F_SIN_H] = heading, ch, sh


@_jit()
def _wrap(a: float) -> float:
    """wrap_angle: a into [-pi, pi) (Python's floored modulo)."""
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return -math.pi if w >= math.pi else w


@_jit(inline='always')
def _kanayama(x: float, y: float, c: float, s: float, rx: float, ry: float, vr: float,
              turn: float, ch: float, sh: float, kx: float, ky: float, kth: float
              ) -> tuple[float, float, float]:
    """Kanayama's law, :func:`~firmware_py.control.kanayama.kanayama_speeds`, with cos e_th
    and sin e_th of e_th = theta_r - theta formed from (ch, sh) = cos, sin theta_r and
    (c, s) = cos, sin theta (no libm call in the lanes). Returns (v_d, w_d, e_x)."""
    ce = ch * c + sh * s
    se = sh * c - ch * s
    vd, wd, ex, _ = kanayama_speeds(rx - x, ry - y, c, s, ce, se, vr, turn, kx, ky, kth)
    return vd, wd, ex


@_jit(inline='always')
def _derivative(a: float, b: float, pa: float, pb: float, da: float, db: float,
                tau: float, den: float, primed: bool) -> tuple[float, float]:
    """FilteredDerivativePair's step on a lane: each channel
    :func:`~firmware_py.control.filters.filtered_derivative` with den = tau + dt, the
    first sample (or dt <= 0, den = 0 here) keeping the previous values."""
    if not primed or den == 0.0:
        return da, db
    return (filtered_derivative(a, pa, da, tau, den),
            filtered_derivative(b, pb, db, tau, den))


@_jit(inline='always')
def _clip(x: float, lim: float) -> float:
    """x clipped to [-lim, lim], as guard_torques and Plant.step write it."""
    return lim if x > lim else -lim if x < -lim else x


@_jit(inline='always')
def _guard(tr: float, tl: float, lim: float) -> tuple[float, float]:
    """:func:`~firmware_py.control.torque_guard.guard_torques`: a non-finite torque
    zeroes both, then each clipped to +-lim Nm."""
    tr, tl, _ = guard_equation(tr, tl, lim)
    return tr, tl


@_jit(inline='always')
def _ident_applied(tau_r: float, tau_l: float, lim: float, bv: float, bw: float
                   ) -> tuple[float, float]:
    """GainIdentifier.applied: the commanded torques saturated as by the guard (a
    non-finite one zeroes both), as u = Bu U in the nominal units: returns (u_v, u_w) =
    (bv (tau_R + tau_L), bw (tau_R - tau_L))."""
    if not (math.isfinite(tau_r) and math.isfinite(tau_l)):
        tau_r = tau_l = 0.0
    tau_r, tau_l = _clip(tau_r, lim), _clip(tau_l, lim)
    return bv * (tau_r + tau_l), bw * (tau_r - tau_l)


@_jit(inline='always')
def _rk4_step(x: float, y: float, th: float, c1: float, s1: float, v: float, w: float,
              pr: float, pl: float, h: float, u_v: float, u_w: float, f_long: float,
              dfl: float, inv_r: float, big_r: float, inv_m: float, inv_j: float, fv: float,
              fw: float, md: float, series: bool
              ) -> tuple[float, float, float, float, float, float, float, float, float, bool]:
    """One classical RK4 step of h s of eq. (7)-(10) with the offset terms,

        v' = ((tR + tL)/r - (2 K1/r^2) v + M d w^2 + F_long) / M'
        w' = (R (tR - tL)/r - (2 K1 R^2/r^2) w - M d v w + d F_lat) / J'
        x' = v cos theta, y' = v sin theta, theta' = w, phi_R,L' = (v +- R w)/r,

    inputs held: u_v = (tR + tL)/r, u_w = R (tR - tL)/r, dfl = d F_lat (see :func:`_rk4`).
    (c1, s1) = (cos theta, sin theta) come in and go out with the state: every stage's and
    the next step's cos and sin are rotations of them by the heading increment
    (:func:`_rotate`). The wheel angles' slopes are summed before the division by r:
    phi_R += h/6 (S_v + R S_w)/r with S = k1 + 2 k2 + 2 k3 + k4 (as BatchPlant); every
    division by r is a multiplication by inv_r = 1/r. With ``series`` every rotation is
    the series alone (no branch: a loop over lanes vectorises), and ok says whether every
    increment was small enough for it.
    Returns (x, y, theta, cos theta, sin theta, v, w, phi_R, phi_L, ok)."""
    hh = 0.5 * h
    c6 = h / 6.0
    a_v = (u_v - fv * v + md * w * w + f_long) * inv_m
    a_w = (u_w - fw * w - md * v * w + dfl) * inv_j
    v2, w2 = v + hh * a_v, w + hh * a_w
    c2, s2 = _rot(c1, s1, hh * w, series)
    b_v = (u_v - fv * v2 + md * w2 * w2 + f_long) * inv_m
    b_w = (u_w - fw * w2 - md * v2 * w2 + dfl) * inv_j
    v3, w3 = v + hh * b_v, w + hh * b_w
    c3, s3 = _rot(c1, s1, hh * w2, series)
    c_v = (u_v - fv * v3 + md * w3 * w3 + f_long) * inv_m
    c_w = (u_w - fw * w3 - md * v3 * w3 + dfl) * inv_j
    v4, w4 = v + h * c_v, w + h * c_w
    c4, s4 = _rot(c1, s1, h * w3, series)
    d_v = (u_v - fv * v4 + md * w4 * w4 + f_long) * inv_m
    d_w = (u_w - fw * w4 - md * v4 * w4 + dfl) * inv_j
    x = x + c6 * (v * c1 + 2.0 * (v2 * c2) + 2.0 * (v3 * c3) + v4 * c4)
    y = y + c6 * (v * s1 + 2.0 * (v2 * s2) + 2.0 * (v3 * s3) + v4 * s4)
    sum_v = v + 2.0 * v2 + 2.0 * v3 + v4
    sum_w = w + 2.0 * w2 + 2.0 * w3 + w4
    dth = c6 * sum_w
    th = th + dth
    ok = _small(hh * w) & _small(hh * w2) & _small(h * w3) & _small(dth)
    c1, s1 = _rot(c1, s1, dth, series)
    rw = big_r * sum_w
    pr = pr + c6 * (sum_v + rw) * inv_r
    pl = pl + c6 * (sum_v - rw) * inv_r
    v = v + c6 * (a_v + 2.0 * b_v + 2.0 * c_v + d_v)
    w = w + c6 * (a_w + 2.0 * b_w + 2.0 * c_w + d_w)
    return x, y, th, c1, s1, v, w, pr, pl, ok


@_jit(inline='always')
def _rk4_inputs(tau_r: float, tau_l: float, f_lat: float, inv_r: float, big_r: float,
                d: float) -> tuple[float, float, float]:
    """The inputs :func:`_rk4_step` holds: (u_v, u_w, dfl) = ((tR + tL)/r, R (tR - tL)/r,
    d F_lat), the divisions by r multiplications by inv_r."""
    return (tau_r + tau_l) * inv_r, big_r * (tau_r - tau_l) * inv_r, d * f_lat


@_jit()
def _rk4(x: float, y: float, th: float, c1: float, s1: float, v: float, w: float, pr: float,
         pl: float, h: float, n: int, tau_r: float, tau_l: float, f_long: float,
         f_lat: float, inv_r: float, big_r: float, inv_m: float, inv_j: float, fv: float,
         fw: float, md: float, d: float
         ) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Dynamics.rk4_steps: ``n`` steps of :func:`_rk4_step` (libm's cos and sin for a
    large heading increment). Returns (x, y, theta, cos theta, sin theta, v, w, phi_R,
    phi_L)."""
    u_v, u_w, dfl = _rk4_inputs(tau_r, tau_l, f_lat, inv_r, big_r, d)
    for _ in range(n):
        x, y, th, c1, s1, v, w, pr, pl, _ok = _rk4_step(x, y, th, c1, s1, v, w, pr, pl, h,
                                                        u_v, u_w, f_long, dfl, inv_r,
                                                        big_r, inv_m, inv_j, fv, fw, md,
                                                        False)
    return x, y, th, c1, s1, v, w, pr, pl


@_jit(inline='always')
def _pulses(t: float, i0: int, i1: int, pulses: np.ndarray
            ) -> tuple[float, float, float, float]:
    """Plant._disturbance: the sums (extra tau_R Nm, extra tau_L Nm, F_long N, F_lat N) of
    the pulses rows i0 .. i1 - 1 (t0, t1, F_long, F_lat, tau_R, tau_L) acting at t."""
    tr = tl = fl = ft = 0.0
    for q in range(i0, i1):
        if pulses[q, 0] <= t < pulses[q, 1]:  # EventSpec.active
            fl += pulses[q, 2]
            ft += pulses[q, 3]
            tr += pulses[q, 4]
            tl += pulses[q, 5]
    return tr, tl, fl, ft


@_jit(inline='always')
def _delay(tau_r: float, tau_l: float, ring: np.ndarray, i: int, slot: int, d: int
           ) -> tuple[float, float, int]:
    """The delay line of Plant.step: the torques commanded ``d`` steps ago (0 before the
    first), the new ones kept in robot i's ring. Returns (tau_R, tau_L, next slot)."""
    if d == 0:
        return tau_r, tau_l, slot
    old_r, old_l = ring[i, slot, 0], ring[i, slot, 1]
    ring[i, slot, 0], ring[i, slot, 1] = tau_r, tau_l
    return old_r, old_l, slot + 1 if slot + 1 < d else 0


@_jit(inline='always')
def _record(rec: np.ndarray, j: int, i: int, row: tuple[float, ...]) -> None:
    """Row j of robot i of the record: the runner's 20 columns (runner.COLUMNS)."""
    for c in range(N_COLUMNS):
        rec[j, i, c] = row[c]


@_jit(inline='always')
def _lane(buf: np.ndarray, q: int, a: np.ndarray, col: int, b: int, m: int
          ) -> tuple[np.ndarray, int]:
    """Row q of ``buf`` filled with column ``col`` of rows b .. b + m - 1 of ``a`` (the
    lanes past m repeat row b: they are computed, never stored, as every lane loop has
    LANES turns); returns it and the next free row."""
    out = buf[q]
    for ln in range(LANES):
        out[ln] = a[b + ln if ln < m else b, col]
    return out, q + 1


@_jit(inline='always')
def _row(buf: np.ndarray, q: int) -> tuple[np.ndarray, int]:
    """Row q of ``buf`` (a lane array) and the next free row."""
    return buf[q], q + 1


@_jit(inline='always')
def _store(a: np.ndarray, col: int, b: int, m: int, lanes: np.ndarray) -> None:
    """Lanes 0 .. m - 1 back into column ``col`` of rows b .. b + m - 1 of ``a``."""
    for ln in range(m):
        a[b + ln, col] = lanes[ln]


