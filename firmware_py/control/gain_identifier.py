"""Least-squares identifier of the input gain rho (beyond the paper; docs/paper.md,
"Learning the input gain").

The plant, per channel j in (v, w), in the nominal robot's units (Bu of eq. 10 with the
nominal parameters; rho_j the true effective mass or yaw inertia over the nominal one):

    rho_j X_j' = (Bu U)_j + f_j(X)               (Bu U)_v = b_v (tR + tL) in m/s^2,
                                                 (Bu U)_w = b_w (tR - tL) in rad/s^2

With beta_j = 1/rho_j and a small parametric model of f (``core/dynamics.py``: viscous
friction, the mass-centre offset terms M d w^2 and -M d v w; beyond the true plant a
constant and a smooth Coulomb term, for a real robot):

    X_v' = beta_v u_v + k_v1 v + k_v2 w^2   + k_v3 + k_v4 tanh(v / COULOMB_V_M_S)
    X_w' = beta_w u_w + k_w1 w + k_w2 v w   + k_w3 + k_w4 tanh(w / COULOMB_W_RAD_S)

linear in theta_j = (k_j1, k_j2, k_j3, k_j4, beta_j). No acceleration is taken from the
encoders: both sides go through the first-order filter F = 1/(tau s + 1), with
F[s X] = (X - F[X]) / tau, so that

    y_j = F[s X_j] = theta_j^T zeta_j,   zeta_j = (F[psi_j1], ..., F[psi_j4], F[u_j]).

Discretely (period dt, torque held over it): xf <- xf + a (x - xf) with a = dt/(tau + dt)
and y = (x - xf_prev)/(tau + dt); F[u] takes the torque applied over the last period
(saturated at the nominal torque limit, as the guard does) and F[psi] the trapezoid of
psi over it. Then y = theta^T zeta holds exactly up to the trapezoid (O(dt^2)). The filters
restart (zero state, xf = x) whenever the data are not evidence: outside the gate on the
tracking error (a start transient or a push: an external force is not in the model) or
when learning is frozen.

Every SOLVE_PERIOD_S the block means (ybar, zetabar) of the last steps (a box filter,
which keeps the relation exact and averages the noise) are held for one block: they enter
the least squares at the end of the next block, and only if the filters did not restart
in between (so the few steps of a push before the gate sees it are dropped with their
block). The least squares are recursive, with
exponential forgetting (time constant T) and a prior theta0 = (0, 0, 0, 0, 1) of weight
RIDGE, re-injected as it is forgotten (so R >= RIDGE I):

    lambda = exp(-h / T)                                       h = the block's duration
    eps = ybar - zetabar^T theta_hat                           prediction error
    R <- lambda R + h zetabar zetabar^T + (1 - lambda) RIDGE I
    theta_hat <- theta_hat + R^-1 (h zetabar eps + (1 - lambda) RIDGE (theta0 - theta_hat))

which is exactly theta_hat = argmin sum lambda^.. h (ybar - zetabar^T theta)^2 + prior.
With beta last in theta, the last Cholesky pivot of R squared is I_beta = 1/(R^-1)_bb,
the information about beta left after the four nuisance parameters are fitted. rho_hat
takes 1/beta_hat, projected onto [rho_min, rho_max], only while
I_beta >= excitation^2 T: the data of a forgetting window carry at least the RMS
``excitation`` (m/s^2, rad/s^2) of F[u] not explained by the nuisance terms. Otherwise
rho_hat holds its last value.

Pure: floats in, floats out; no clock (dt comes in), no I/O. :class:`GainIdentifier` is
the law's object (plain floats on one preallocated flat block, no allocation per step;
its kernels compiled with numba when installed).
"""

from __future__ import annotations

import math
from typing import Any

from firmware_py.control.layout import (
    G_BV,
    G_BW,
    G_END,
    G_FORGET,
    G_H,
    G_HI,
    G_INFO_V,
    G_INFO_W,
    G_LIM,
    G_LO,
    G_MIN_V,
    G_MIN_W,
    G_N,
    G_P0,
    G_P1,
    G_P2,
    G_P3,
    G_P4,
    G_P5,
    G_PEND,
    G_PEND_H,
    G_PEND_N,
    G_PRIMED,
    G_Q0,
    G_Q1,
    G_Q2,
    G_Q3,
    G_Q4,
    G_Q5,
    G_Q6,
    G_Q7,
    G_Q8,
    G_R_V,
    G_R_W,
    G_RHO_V,
    G_RHO_W,
    G_S0,
    G_S1,
    G_S2,
    G_S3,
    G_S4,
    G_S5,
    G_S6,
    G_S7,
    G_S8,
    G_S9,
    G_S10,
    G_TAU,
    G_TH_V,
    G_TH_W,
    G_UV,
    G_UW,
    G_XV,
    G_XW,
    R_END,
    Slot,
)
from firmware_py.core import jit
from firmware_py.core.jit import compiled, equation

__all__ = ["COULOMB_V_M_S", "COULOMB_W_RAD_S", "N_PARAMS", "RIDGE",
           "SOLVE_PERIOD_S", "GainIdentifier", "channel_tick", "identifier_commit",
           "identifier_applied", "identifier_step"]

#: Smoothing speed of the Coulomb regressor tanh(v / .), m/s.
COULOMB_V_M_S = 0.02
#: Smoothing rate of the Coulomb regressor tanh(w / .), rad/s.
COULOMB_W_RAD_S = 0.05
#: Weight of the prior theta0 in the normal equations ((regressor unit)^2 s): small
#: against the information the gate asks for (excitation^2 T, 2.5e-4 and more).
RIDGE = 1e-10
#: Duration of one block of the least squares, s.
SOLVE_PERIOD_S = 0.02
#: Parameters per channel: four nuisance terms of f, then beta = 1/rho.
N_PARAMS = 5
#: Index (i, j) -> position in the packed lower triangle of a 5 x 5 symmetric matrix.
_TRI = tuple(tuple((max(i, j) * (max(i, j) + 1)) // 2 + min(i, j) for j in range(N_PARAMS))
             for i in range(N_PARAMS))
_DIAG = tuple(_TRI[i][i] for i in range(N_PARAMS))
_N_TRI = N_PARAMS * (N_PARAMS + 1) // 2


@equation
def lowpass_step(q: float, a: float, x: float) -> float:
    """One step of the identifier's filter F = 1/(tau s + 1): q <- q + a (x - q), with
    a = dt / (tau + dt)."""
    return q + a * (x - q)


@equation
def lowpass_step_trapezoid(q: float, a: float, prev: float, x: float) -> float:
    """F on the trapezoid of the last two samples of a regressor: q <- q + a ((prev + x)/2
    - q), with a = dt / (tau + dt)."""
    return q + a * (0.5 * (prev + x) - q)


# The identifier's fields relative to the start of its block (R_END in the stack's
# container): the positions :func:`identifier_commit` reads at its offset.
(_RHO_V, _RHO_W, _H, _N, _PEND_H, _PEND_N, _INFO_V, _INFO_W, _FORGET, _MIN_V, _MIN_W, _LO,
 _HI, _S0, _PEND, _R_V, _R_W, _TH_V, _TH_W) = (
    g - R_END for g in (G_RHO_V, G_RHO_W, G_H, G_N, G_PEND_H, G_PEND_N, G_INFO_V, G_INFO_W,
                        G_FORGET, G_MIN_V, G_MIN_W, G_LO, G_HI, G_S0, G_PEND, G_R_V, G_R_W,
                        G_TH_V, G_TH_W))


@compiled
def channel_tick(s: Any, r: int, t: int, info: int, z0: float, z1: float, z2: float,
                 z3: float, z4: float, y: float, h: float, lam: float) -> None:
    """One block of one channel's least squares (the RLS update of the module docstring)
    with zetabar = (z0..z4), ybar = y, the block's duration h s and lambda = exp(-h/T):
    R <- lam R + h z z^T + (1 - lam) RIDGE I, theta_hat += R^-1 (h z eps + (1 - lam) RIDGE
    (theta0 - theta_hat)) through the Cholesky factor R = L L^T, and I_beta = the last
    pivot squared. ``r``, ``t``, ``info``: the positions of this channel's R (packed
    lower triangle), theta_hat and I_beta in ``s`` (:mod:`~firmware_py.control.layout`).
    Unrolled, with L (l0..l14, packed) and the step (d0..d4) in locals: the loops'
    operations in their order."""
    th0, th1, th2, th3, th4 = s[t], s[t + 1], s[t + 2], s[t + 3], s[t + 4]
    eps = y - (z0 * th0 + z1 * th1 + z2 * th2 + z3 * th3 + z4 * th4)
    prior = (1.0 - lam) * RIDGE
    he = h * eps
    # R <- lam R + h z z^T + prior I, row by row of the lower triangle
    a0 = s[r] = lam * s[r] + h * z0 * z0 + prior
    a1 = s[r + 1] = lam * s[r + 1] + h * z1 * z0
    a2 = s[r + 2] = lam * s[r + 2] + h * z1 * z1 + prior
    a3 = s[r + 3] = lam * s[r + 3] + h * z2 * z0
    a4 = s[r + 4] = lam * s[r + 4] + h * z2 * z1
    a5 = s[r + 5] = lam * s[r + 5] + h * z2 * z2 + prior
    a6 = s[r + 6] = lam * s[r + 6] + h * z3 * z0
    a7 = s[r + 7] = lam * s[r + 7] + h * z3 * z1
    a8 = s[r + 8] = lam * s[r + 8] + h * z3 * z2
    a9 = s[r + 9] = lam * s[r + 9] + h * z3 * z3 + prior
    a10 = s[r + 10] = lam * s[r + 10] + h * z4 * z0
    a11 = s[r + 11] = lam * s[r + 11] + h * z4 * z1
    a12 = s[r + 12] = lam * s[r + 12] + h * z4 * z2
    a13 = s[r + 13] = lam * s[r + 13] + h * z4 * z3
    a14 = s[r + 14] = lam * s[r + 14] + h * z4 * z4 + prior
    # g = h z eps + prior (theta0 - theta_hat)
    d0 = he * z0 - prior * th0
    d1 = he * z1 - prior * th1
    d2 = he * z2 - prior * th2
    d3 = he * z3 - prior * th3
    d4 = he * z4 + prior * (1.0 - th4)
    # Cholesky R = L L^T, packed: L_ij = l[i (i + 1)/2 + j]
    c = a0
    if c <= 0.0:  # cannot happen with R >= RIDGE I; keep theta_hat
        return
    l0 = math.sqrt(c)
    l1 = a1 / l0
    c = a2 - l1 * l1
    if c <= 0.0:  # cannot happen with R >= RIDGE I; keep theta_hat
        return
    l2 = math.sqrt(c)
    l3 = a3 / l0
    l4 = (a4 - l3 * l1) / l2
    c = a5 - l3 * l3 - l4 * l4
    if c <= 0.0:  # cannot happen with R >= RIDGE I; keep theta_hat
        return
    l5 = math.sqrt(c)
    l6 = a6 / l0
    l7 = (a7 - l6 * l1) / l2
    l8 = (a8 - l6 * l3 - l7 * l4) / l5
    c = a9 - l6 * l6 - l7 * l7 - l8 * l8
    if c <= 0.0:  # cannot happen with R >= RIDGE I; keep theta_hat
        return
    l9 = math.sqrt(c)
    l10 = a10 / l0
    l11 = (a11 - l10 * l1) / l2
    l12 = (a12 - l10 * l3 - l11 * l4) / l5
    l13 = (a13 - l10 * l6 - l11 * l7 - l12 * l8) / l9
    c = a14 - l10 * l10 - l11 * l11 - l12 * l12 - l13 * l13
    if c <= 0.0:  # cannot happen with R >= RIDGE I; keep theta_hat
        return
    l14 = math.sqrt(c)
    # forward L c = g, back L^T Delta = c (g in d0..d4)
    d0 = d0 / l0
    d1 = (d1 - l1 * d0) / l2
    d2 = (d2 - l3 * d0 - l4 * d1) / l5
    d3 = (d3 - l6 * d0 - l7 * d1 - l8 * d2) / l9
    d4 = (d4 - l10 * d0 - l11 * d1 - l12 * d2 - l13 * d3) / l14
    d4 = d4 / l14
    d3 = (d3 - l13 * d4) / l9
    d2 = (d2 - l8 * d3 - l12 * d4) / l5
    d1 = (d1 - l4 * d2 - l7 * d3 - l11 * d4) / l2
    d0 = (d0 - l1 * d1 - l3 * d2 - l6 * d3 - l10 * d4) / l0
    s[t], s[t + 1], s[t + 2], s[t + 3], s[t + 4] = (th0 + d0, th1 + d1, th2 + d2,
                                                    th3 + d3, th4 + d4)
    s[info] = l14 * l14  # I_beta = 1 / (R^-1)_bb, the Schur complement




@compiled
def identifier_applied(s: Any, tau_r: float, tau_l: float) -> None:
    """:meth:`GainIdentifier.applied` on the identifier's block of ``s`` (the ``G_``
    positions of :mod:`~firmware_py.control.layout`): the torques (Nm), saturated at
    G_LIM as by the guard (a non-finite one zeroes both), as u = Bu U in the nominal units
    (m/s^2, rad/s^2)."""
    lim = s[G_LIM]
    if not (math.isfinite(tau_r) and math.isfinite(tau_l)):
        tau_r = tau_l = 0.0
    tau_r = lim if tau_r > lim else -lim if tau_r < -lim else tau_r
    tau_l = lim if tau_l > lim else -lim if tau_l < -lim else tau_l
    s[G_UV] = s[G_BV] * (tau_r + tau_l)
    s[G_UW] = s[G_BW] * (tau_r - tau_l)


@compiled
def identifier_commit(s: Any, o: int) -> None:
    """The end of a block, on the identifier's block of ``s`` that starts at ``o`` (its
    fields at their ``G_`` positions less R_END, :mod:`~firmware_py.control.layout`; the
    stack's container has it at ``o = R_END``, the batch's lanes kernel one row per robot
    at ``o = 0``): commit the pending block (each channel's least squares,
    :func:`channel_tick`, with lambda = exp(-h/T), then rho_hat = 1/beta_hat projected onto
    [G_LO, G_HI] where I_beta >= the gate G_MIN_V, G_MIN_W), then hold this block's sums
    (G_S0..) pending and start the next block."""
    if s[o + _PEND_N] != 0.0:
        e = o + _PEND
        h = s[o + _PEND_H]
        m = 1.0 / s[o + _PEND_N]
        lam = math.exp(-h / s[o + _FORGET])
        c = s[e + 6] * m
        channel_tick(s, o + _R_V, o + _TH_V, o + _INFO_V, s[e] * m, s[e + 1] * m, c,
                     s[e + 2] * m, s[e + 7] * m, s[e + 9] * m, h, lam)
        channel_tick(s, o + _R_W, o + _TH_W, o + _INFO_W, s[e + 3] * m, s[e + 4] * m, c,
                     s[e + 5] * m, s[e + 8] * m, s[e + 10] * m, h, lam)
        lo, hi = s[o + _LO], s[o + _HI]
        b = s[o + _TH_V + N_PARAMS - 1]
        if s[o + _INFO_V] >= s[o + _MIN_V] and b > 0.0:
            r = 1.0 / b
            s[o + _RHO_V] = lo if r < lo else (hi if r > hi else r)
        b = s[o + _TH_W + N_PARAMS - 1]
        if s[o + _INFO_W] >= s[o + _MIN_W] and b > 0.0:
            r = 1.0 / b
            s[o + _RHO_W] = lo if r < lo else (hi if r > hi else r)
    for k in range(11):
        s[o + _PEND + k] = s[o + _S0 + k]
        s[o + _S0 + k] = 0.0
    s[o + _PEND_H], s[o + _PEND_N] = s[o + _H], s[o + _N]
    s[o + _H] = 0.0
    s[o + _N] = 0.0


@compiled
def identifier_step(s: Any, v: float, w: float, dt_s: float, evidence: bool) -> None:
    """:meth:`GainIdentifier.step` on the identifier's block of ``s`` (the ``G_``
    positions): with X = (v m/s, w rad/s) after ``dt_s`` s, restart (``evidence`` False:
    only marks the filters unprimed; the next evidence restarts them at zero state from
    its sample) or advance the filters F and the block sums; at the end of a block
    (SOLVE_PERIOD_S), the pending block's least squares (:func:`channel_tick` per channel)
    and rho_hat = 1/beta_hat, projected, where I_beta >= excitation^2 T; then this block
    pending. Compiled with numba when installed, the same function as Python on a list
    (:mod:`firmware_py.core.jit`)."""
    if not evidence:
        s[G_PRIMED] = 0.0
        return
    if s[G_PRIMED] == 0.0:  # restart the filters at zero state from this sample
        s[G_P0], s[G_P1], s[G_P2] = v, w * w, math.tanh(v / COULOMB_V_M_S)
        s[G_P3], s[G_P4], s[G_P5] = w, v * w, math.tanh(w / COULOMB_W_RAD_S)
        for k in range(G_Q0, G_S10 + 1):  # the filter states and the block sums
            s[k] = 0.0
        s[G_XV], s[G_XW] = v, w
        s[G_H] = 0.0
        s[G_N] = 0.0
        s[G_PEND_N] = 0.0  # the pending block is dropped: it may hold a push's onset
        s[G_PRIMED] = 1.0
        return
    tau = s[G_TAU]
    a = dt_s / (tau + dt_s)
    inv = 1.0 / (tau + dt_s)
    xv, xw = s[G_XV], s[G_XW]
    yv = (v - xv) * inv  # F[s v] = (v - F[v]) / tau, discretely
    yw = (w - xw) * inv
    s[G_XV] = lowpass_step(xv, a, v)
    s[G_XW] = lowpass_step(xw, a, w)
    w2, tv, vw, tw = w * w, math.tanh(v / COULOMB_V_M_S), v * w, math.tanh(
        w / COULOMB_W_RAD_S)
    # F[psi], psi by the trapezoid; F[1]; F[u], the torque held over the last period;
    # and each into the block sums
    q = s[G_Q0]
    q = s[G_Q0] = lowpass_step_trapezoid(q, a, s[G_P0], v)
    s[G_S0] += q
    q = s[G_Q1]
    q = s[G_Q1] = lowpass_step_trapezoid(q, a, s[G_P1], w2)
    s[G_S1] += q
    q = s[G_Q2]
    q = s[G_Q2] = lowpass_step_trapezoid(q, a, s[G_P2], tv)
    s[G_S2] += q
    q = s[G_Q3]
    q = s[G_Q3] = lowpass_step_trapezoid(q, a, s[G_P3], w)
    s[G_S3] += q
    q = s[G_Q4]
    q = s[G_Q4] = lowpass_step_trapezoid(q, a, s[G_P4], vw)
    s[G_S4] += q
    q = s[G_Q5]
    q = s[G_Q5] = lowpass_step_trapezoid(q, a, s[G_P5], tw)
    s[G_S5] += q
    q = s[G_Q6]
    q = s[G_Q6] = lowpass_step(q, a, 1.0)
    s[G_S6] += q
    q = s[G_Q7]
    q = s[G_Q7] = lowpass_step(q, a, s[G_UV])
    s[G_S7] += q
    q = s[G_Q8]
    q = s[G_Q8] = lowpass_step(q, a, s[G_UW])
    s[G_S8] += q
    s[G_S9] += yv
    s[G_S10] += yw
    s[G_P0], s[G_P1], s[G_P2], s[G_P3], s[G_P4], s[G_P5] = v, w2, tv, w, vw, tw
    s[G_N] += 1.0
    h = s[G_H] = s[G_H] + dt_s
    if h < SOLVE_PERIOD_S:
        return
    identifier_commit(s, R_END)


class _Channel:
    """A view of one channel's least squares in the identifier's block: R (packed lower
    triangle, ``r``) and theta_hat (``theta``) as lists (fresh copies), I_beta
    (``info``). The update itself is :func:`channel_tick`."""

    __slots__ = ("_ident", "_r0", "_t0", "_info")

    def __init__(self, ident: GainIdentifier, r0: int, t0: int, info: int) -> None:
        self._ident, self._r0, self._t0, self._info = ident, r0, t0, info

    def _slice(self, a: int, n: int) -> list[float]:
        return [float(x) for x in self._ident._s[a:a + n]]

    @property
    def r(self) -> list[float]:
        """R, the packed lower triangle of the 5 x 5 information matrix."""
        return self._slice(self._r0, _N_TRI)

    @property
    def theta(self) -> list[float]:
        """theta_hat = (k_1, k_2, k_3, k_4, beta)."""
        return self._slice(self._t0, N_PARAMS)

    @property
    def info(self) -> float:
        """I_beta, the information about beta after the nuisance terms."""
        return float(self._ident._s[self._info])


class GainIdentifier:
    """rho_hat = (rho_v, rho_w) from the filtered regressor form of the plant (above).

    Args:
        tau_s: the filter's time constant tau, s.
        forget_s: the forgetting time constant T, s.
        excitation: the RMS excitation the gate asks for, (m/s^2, rad/s^2).
        rho_bounds: the projection of rho_hat, (rho_min, rho_max).
        bu_nominal: (b_v, b_w) of the nominal Bu, 1/(kg m) and 1/(kg m^2) (eq. 10).
        torque_limit_nm: the saturation of the applied torque, Nm.

    Per control period: :meth:`step` with the measured X and whether the data are
    evidence, then :meth:`applied` with the torque the law commands (saturated here as
    by the guard), which acts over the next period.

    The state is the ``G_`` block of a flat container ``_s``
    (:mod:`~firmware_py.control.layout`): its own, or the RBF law's and the control
    stack's (:meth:`bind`), so that the stack's compiled step runs the identifier in the
    same call; :func:`identifier_step` and :func:`identifier_applied` are the kernels,
    compiled with numba when installed (:mod:`firmware_py.core.jit`).
    """

    __slots__ = ("_s", "ch_v", "ch_w")

    def __init__(self, tau_s: float, forget_s: float, excitation: tuple[float, float],
                 rho_bounds: tuple[float, float], bu_nominal: tuple[float, float],
                 torque_limit_nm: float) -> None:
        self._s: Any = jit.buffer_for(identifier_step, G_END)
        s = self._s
        s[G_TAU] = float(tau_s)
        s[G_FORGET] = forget = float(forget_s)
        s[G_MIN_V] = float(excitation[0]) ** 2 * forget
        s[G_MIN_W] = float(excitation[1]) ** 2 * forget
        s[G_LO], s[G_HI] = float(rho_bounds[0]), float(rho_bounds[1])
        s[G_BV], s[G_BW] = float(bu_nominal[0]), float(bu_nominal[1])
        s[G_LIM] = float(torque_limit_nm)
        self.ch_v = _Channel(self, G_R_V, G_TH_V, G_INFO_V)
        self.ch_w = _Channel(self, G_R_W, G_TH_W, G_INFO_W)
        self.reset()

    def bind(self, s: Any) -> None:
        """Move the state into ``s``, a container of the same kind (at the same
        positions)."""
        s[R_END:G_END] = self._s[R_END:G_END]
        self._s = s

    rho_v = Slot(G_RHO_V, "rho_hat_v: the effective mass over the nominal robot's.")
    rho_w = Slot(G_RHO_W, "rho_hat_w: the effective yaw inertia over the nominal robot's.")
    _uv = Slot(G_UV, "u_v = b_v (tR + tL) of the torque recorded by :meth:`applied`, m/s^2.",
               writable=False)
    _uw = Slot(G_UW, "u_w = b_w (tR - tL), rad/s^2.", writable=False)

    def reset(self) -> None:
        """Back to the nominal robot, no data (rho_hat = 1)."""
        s = self._s
        s[G_RHO_V] = s[G_RHO_W] = 1.0
        for k in (G_PRIMED, G_UV, G_UW, G_XV, G_XW, G_H, G_N, G_PEND_N):
            s[k] = 0.0
        for r0, t0, info in ((G_R_V, G_TH_V, G_INFO_V), (G_R_W, G_TH_W, G_INFO_W)):
            for k in range(_N_TRI):
                s[r0 + k] = 0.0
            for i in _DIAG:
                s[r0 + i] = RIDGE
            for i in range(N_PARAMS - 1):
                s[t0 + i] = 0.0
            s[t0 + N_PARAMS - 1] = 1.0  # theta0: beta = 1, the nominal robot
            s[info] = RIDGE

    def interrupt(self) -> None:
        """The data stop being consecutive (the torque recorded by :meth:`applied` was not
        applied, or periods were skipped): the filters restart at the next :meth:`step`,
        which drops the pending block; rho_hat and the least squares are kept."""
        self._s[G_PRIMED] = 0.0

    @property
    def information(self) -> tuple[float, float]:
        """(I_beta_v, I_beta_w): the information about beta left after the nuisance terms
        ((m/s^2)^2 s, (rad/s^2)^2 s)."""
        return float(self._s[G_INFO_V]), float(self._s[G_INFO_W])

    def applied(self, tau_r: float, tau_l: float) -> None:
        """The torques (Nm) commanded for the next period, saturated as by the guard
        (a non-finite one zeroes both), as u = Bu U in the nominal units."""
        identifier_applied(self._s, tau_r, tau_l)

    def step(self, v: float, w: float, dt_s: float, evidence: bool) -> None:
        """One control period with the measured X = (v m/s, w rad/s): filters, block sums
        and, at the end of a block, the least squares and rho_hat. ``evidence`` False
        (outside the gate, learning frozen) restarts the filters instead."""
        identifier_step(self._s, v, w, dt_s, evidence)

