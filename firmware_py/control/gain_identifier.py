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
the single-robot form (plain floats, preallocated lists, no allocation per step);
:class:`BatchGainIdentifier` the same operations, in the same order, on arrays of N robots.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["COULOMB_V_M_S", "COULOMB_W_RAD_S", "N_PARAMS", "RIDGE", "SOLVE_PERIOD_S",
           "BatchGainIdentifier", "GainIdentifier"]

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


class _Channel:
    """The least squares of one channel: R (packed lower triangle), theta_hat, and the
    Cholesky factor L and the step Delta as preallocated work space."""

    __slots__ = ("r", "theta", "chol", "delta", "info")

    def __init__(self) -> None:
        n = N_PARAMS
        self.r = [0.0] * (n * (n + 1) // 2)
        self.theta = [0.0] * n
        self.chol = [0.0] * (n * (n + 1) // 2)
        self.delta = [0.0] * n
        self.info = 0.0
        self.reset()

    def reset(self) -> None:
        for k in range(len(self.r)):
            self.r[k] = 0.0
        for i in _DIAG:
            self.r[i] = RIDGE
        for i in range(N_PARAMS - 1):
            self.theta[i] = 0.0
        self.theta[N_PARAMS - 1] = 1.0  # theta0: beta = 1, the nominal robot
        self.info = RIDGE

    def tick(self, z0: float, z1: float, z2: float, z3: float, z4: float, y: float,
             h: float, lam: float) -> None:
        """One block: the RLS update above with zetabar = (z0..z4), ybar = y."""
        r, th, L, d = self.r, self.theta, self.chol, self.delta
        eps = y - (z0 * th[0] + z1 * th[1] + z2 * th[2] + z3 * th[3] + z4 * th[4])
        prior = (1.0 - lam) * RIDGE
        he = h * eps
        # R <- lam R + h z z^T + prior I, row by row of the lower triangle
        r[0] = lam * r[0] + h * z0 * z0 + prior
        r[1] = lam * r[1] + h * z1 * z0
        r[2] = lam * r[2] + h * z1 * z1 + prior
        r[3] = lam * r[3] + h * z2 * z0
        r[4] = lam * r[4] + h * z2 * z1
        r[5] = lam * r[5] + h * z2 * z2 + prior
        r[6] = lam * r[6] + h * z3 * z0
        r[7] = lam * r[7] + h * z3 * z1
        r[8] = lam * r[8] + h * z3 * z2
        r[9] = lam * r[9] + h * z3 * z3 + prior
        r[10] = lam * r[10] + h * z4 * z0
        r[11] = lam * r[11] + h * z4 * z1
        r[12] = lam * r[12] + h * z4 * z2
        r[13] = lam * r[13] + h * z4 * z3
        r[14] = lam * r[14] + h * z4 * z4 + prior
        # g = h z eps + prior (theta0 - theta_hat), into d
        d[0] = he * z0 - prior * th[0]
        d[1] = he * z1 - prior * th[1]
        d[2] = he * z2 - prior * th[2]
        d[3] = he * z3 - prior * th[3]
        d[4] = he * z4 + prior * (1.0 - th[4])
        # Cholesky R = L L^T (packed), forward L c = g, back L^T Delta = c, in place in d
        sqrt = math.sqrt
        for i in range(N_PARAMS):
            ti = _TRI[i]
            for j in range(i + 1):
                tj = _TRI[j]
                s = r[ti[j]]
                for k in range(j):
                    s -= L[ti[k]] * L[tj[k]]
                if j == i:
                    if s <= 0.0:  # cannot happen with R >= RIDGE I; keep theta_hat
                        return
                    L[ti[i]] = sqrt(s)
                else:
                    L[ti[j]] = s / L[tj[j]]
        for i in range(N_PARAMS):
            ti = _TRI[i]
            s = d[i]
            for k in range(i):
                s -= L[ti[k]] * d[k]
            d[i] = s / L[ti[i]]
        for i in range(N_PARAMS - 1, -1, -1):
            s = d[i]
            for k in range(i + 1, N_PARAMS):
                s -= L[_TRI[k][i]] * d[k]
            d[i] = s / L[_TRI[i][i]]
        for i in range(N_PARAMS):
            th[i] += d[i]
        last = L[_DIAG[N_PARAMS - 1]]
        self.info = last * last  # I_beta = 1 / (R^-1)_bb, the Schur complement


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
    """

    __slots__ = ("_tau", "_forget", "_min_info", "_lo", "_hi", "_bv", "_bw", "_lim",
                 "rho_v", "rho_w", "ch_v", "ch_w", "_primed", "_uv", "_uw", "_xv", "_xw",
                 "_p", "_q", "_h", "_n", "_sum", "_pend", "_pend_h", "_pend_n")

    def __init__(self, tau_s: float, forget_s: float, excitation: tuple[float, float],
                 rho_bounds: tuple[float, float], bu_nominal: tuple[float, float],
                 torque_limit_nm: float) -> None:
        self._tau = float(tau_s)
        self._forget = float(forget_s)
        self._min_info = (float(excitation[0]) ** 2 * self._forget,
                          float(excitation[1]) ** 2 * self._forget)
        self._lo, self._hi = float(rho_bounds[0]), float(rho_bounds[1])
        self._bv, self._bw = float(bu_nominal[0]), float(bu_nominal[1])
        self._lim = float(torque_limit_nm)
        self.ch_v = _Channel()
        self.ch_w = _Channel()
        #: psi at the last step: (v, w^2, tanh_v, w, v w, tanh_w)
        self._p = [0.0] * 6
        #: filter states: F[psi] (the six of _p), F[1], F[u_v], F[u_w]
        self._q = [0.0] * 9
        #: block sums: the nine filter states, then y_v, y_w; and the block before (pending)
        self._sum = [0.0] * 11
        self._pend = [0.0] * 11
        self._pend_h = 0.0
        self._pend_n = 0
        self.reset()

    def reset(self) -> None:
        """Back to the nominal robot, no data (rho_hat = 1)."""
        self.rho_v = self.rho_w = 1.0
        self.ch_v.reset()
        self.ch_w.reset()
        self._primed = False
        self._uv = self._uw = 0.0
        self._xv = self._xw = 0.0
        self._h = 0.0
        self._n = 0
        self._pend_n = 0

    def interrupt(self) -> None:
        """The data stop being consecutive (the torque recorded by :meth:`applied` was not
        applied, or periods were skipped): the filters restart at the next :meth:`step`,
        which drops the pending block; rho_hat and the least squares are kept."""
        self._primed = False

    @property
    def information(self) -> tuple[float, float]:
        """(I_beta_v, I_beta_w): the information about beta left after the nuisance terms
        ((m/s^2)^2 s, (rad/s^2)^2 s)."""
        return self.ch_v.info, self.ch_w.info

    def applied(self, tau_r: float, tau_l: float) -> None:
        """The torques (Nm) commanded for the next period, saturated as by the guard
        (a non-finite one zeroes both), as u = Bu U in the nominal units."""
        lim = self._lim
        if not (math.isfinite(tau_r) and math.isfinite(tau_l)):
            tau_r = tau_l = 0.0
        tau_r = lim if tau_r > lim else -lim if tau_r < -lim else tau_r
        tau_l = lim if tau_l > lim else -lim if tau_l < -lim else tau_l
        self._uv = self._bv * (tau_r + tau_l)
        self._uw = self._bw * (tau_r - tau_l)

    def _prime(self, v: float, w: float) -> None:
        """Restart the filters at zero state from the sample X = (v, w)."""
        p, q, s = self._p, self._q, self._sum
        p[0], p[1], p[2] = v, w * w, math.tanh(v / COULOMB_V_M_S)
        p[3], p[4], p[5] = w, v * w, math.tanh(w / COULOMB_W_RAD_S)
        for k in range(9):
            q[k] = 0.0
        for k in range(11):
            s[k] = 0.0
        self._xv, self._xw = v, w
        self._h = 0.0
        self._n = 0
        self._pend_n = 0  # the pending block is dropped: it may hold the disturbance's onset
        self._primed = True

    def step(self, v: float, w: float, dt_s: float, evidence: bool) -> None:
        """One control period with the measured X = (v m/s, w rad/s): filters, block sums
        and, at the end of a block, the least squares and rho_hat. ``evidence`` False
        (outside the gate, learning frozen) restarts the filters instead."""
        if not evidence:
            self._primed = False
            return
        if not self._primed:
            self._prime(v, w)
            return
        tau = self._tau
        a = dt_s / (tau + dt_s)
        inv = 1.0 / (tau + dt_s)
        p, q, s = self._p, self._q, self._sum
        yv = (v - self._xv) * inv  # F[s v] = (v - F[v]) / tau, discretely
        yw = (w - self._xw) * inv
        self._xv += a * (v - self._xv)
        self._xw += a * (w - self._xw)
        w2, tv, vw, tw = w * w, math.tanh(v / COULOMB_V_M_S), v * w, math.tanh(
            w / COULOMB_W_RAD_S)
        # F[psi], psi by the trapezoid; F[1]; F[u], the torque held over the last period;
        # and each into the block sums
        q0 = q[0] = q[0] + a * (0.5 * (p[0] + v) - q[0])
        q1 = q[1] = q[1] + a * (0.5 * (p[1] + w2) - q[1])
        q2 = q[2] = q[2] + a * (0.5 * (p[2] + tv) - q[2])
        q3 = q[3] = q[3] + a * (0.5 * (p[3] + w) - q[3])
        q4 = q[4] = q[4] + a * (0.5 * (p[4] + vw) - q[4])
        q5 = q[5] = q[5] + a * (0.5 * (p[5] + tw) - q[5])
        q6 = q[6] = q[6] + a * (1.0 - q[6])
        q7 = q[7] = q[7] + a * (self._uv - q[7])
        q8 = q[8] = q[8] + a * (self._uw - q[8])
        p[0], p[1], p[2], p[3], p[4], p[5] = v, w2, tv, w, vw, tw
        s[0] += q0
        s[1] += q1
        s[2] += q2
        s[3] += q3
        s[4] += q4
        s[5] += q5
        s[6] += q6
        s[7] += q7
        s[8] += q8
        s[9] += yv
        s[10] += yw
        self._n += 1
        self._h += dt_s
        if self._h >= SOLVE_PERIOD_S:  # end of a block: commit the pending one, hold this
            if self._pend_n:
                self._solve()
            pend = self._pend
            for k in range(11):
                pend[k] = s[k]
                s[k] = 0.0
            self._pend_h, self._pend_n = self._h, self._n
            self._h = 0.0
            self._n = 0

    def _solve(self) -> None:
        """The least squares on the pending block, then rho_hat."""
        s, h = self._pend, self._pend_h
        m = 1.0 / self._pend_n
        lam = math.exp(-h / self._forget)
        c = s[6] * m
        self.ch_v.tick(s[0] * m, s[1] * m, c, s[2] * m, s[7] * m, s[9] * m, h, lam)
        self.ch_w.tick(s[3] * m, s[4] * m, c, s[5] * m, s[8] * m, s[10] * m, h, lam)
        lo, hi = self._lo, self._hi
        b = self.ch_v.theta[N_PARAMS - 1]
        if self.ch_v.info >= self._min_info[0] and b > 0.0:
            r = 1.0 / b
            self.rho_v = lo if r < lo else (hi if r > hi else r)
        b = self.ch_w.theta[N_PARAMS - 1]
        if self.ch_w.info >= self._min_info[1] and b > 0.0:
            r = 1.0 / b
            self.rho_w = lo if r < lo else (hi if r > hi else r)


class BatchGainIdentifier:
    """:class:`GainIdentifier` for N robots at once, arrays of shape (N,): the same
    operations in the same order (so the same numbers, up to the last bits of exp and
    tanh), for :class:`~firmware_py.control.batch.BatchControl`. Robots outside
    ``active`` are never changed (rho_hat stays 1).

    Args: as :class:`GainIdentifier`, one value per robot (arrays of shape (N,)).
    """

    def __init__(self, active: np.ndarray, tau_s: np.ndarray, forget_s: np.ndarray,
                 excitation_v: np.ndarray, excitation_w: np.ndarray, rho_min: np.ndarray,
                 rho_max: np.ndarray, b_v: np.ndarray, b_w: np.ndarray,
                 torque_limit_nm: np.ndarray) -> None:
        n = len(active)
        self.active = np.asarray(active, dtype=bool)
        self._tau, self._forget = tau_s, forget_s
        self._min_info_v = excitation_v ** 2 * forget_s
        self._min_info_w = excitation_w ** 2 * forget_s
        self._lo, self._hi = rho_min, rho_max
        self._bv, self._bw, self._lim = b_v, b_w, torque_limit_nm
        self.rho_v = np.ones(n)
        self.rho_w = np.ones(n)
        m = N_PARAMS * (N_PARAMS + 1) // 2
        self.r_v, self.r_w = np.zeros((m, n)), np.zeros((m, n))
        for i in _DIAG:
            self.r_v[i] = RIDGE
            self.r_w[i] = RIDGE
        self.theta_v, self.theta_w = np.zeros((N_PARAMS, n)), np.zeros((N_PARAMS, n))
        self.theta_v[-1] = 1.0
        self.theta_w[-1] = 1.0
        self.info_v, self.info_w = np.full(n, RIDGE), np.full(n, RIDGE)
        self._primed = np.zeros(n, dtype=bool)
        self._uv, self._uw = np.zeros(n), np.zeros(n)
        self._xv, self._xw = np.zeros(n), np.zeros(n)
        self._p = np.zeros((6, n))
        self._q = np.zeros((9, n))
        self._sum = np.zeros((11, n))
        self._h = np.zeros(n)
        self._n = np.zeros(n)
        self._pend = np.zeros((11, n))
        self._pend_h = np.zeros(n)
        self._pend_n = np.zeros(n)

    def applied(self, tau_r: np.ndarray, tau_l: np.ndarray) -> None:
        """:meth:`GainIdentifier.applied` for the active robots."""
        ok = np.isfinite(tau_r) & np.isfinite(tau_l)
        lim = self._lim
        tr = np.clip(np.where(ok, tau_r, 0.0), -lim, lim)
        tl = np.clip(np.where(ok, tau_l, 0.0), -lim, lim)
        act = self.active
        self._uv = np.where(act, self._bv * (tr + tl), self._uv)
        self._uw = np.where(act, self._bw * (tr - tl), self._uw)

    def step(self, v: np.ndarray, w: np.ndarray, dt_s: float, evidence: np.ndarray) -> None:
        """:meth:`GainIdentifier.step` for the active robots."""
        act = self.active
        ev = act & evidence
        run = ev & self._primed  # filters and sums advance
        prime = ev & ~self._primed  # restart at zero state
        self._primed = np.where(act, ev, self._primed)
        p, q, s = self._p, self._q, self._sum
        if prime.any():
            psi = np.stack((v, w * w, np.tanh(v / COULOMB_V_M_S), w, v * w,
                            np.tanh(w / COULOMB_W_RAD_S)))
            p[:, prime] = psi[:, prime]
            q[:, prime] = 0.0
            s[:, prime] = 0.0
            self._xv = np.where(prime, v, self._xv)
            self._xw = np.where(prime, w, self._xw)
            self._h = np.where(prime, 0.0, self._h)
            self._n = np.where(prime, 0.0, self._n)
            self._pend_n = np.where(prime, 0.0, self._pend_n)
        if not run.any():
            return
        tau = self._tau
        a = dt_s / (tau + dt_s)
        inv = 1.0 / (tau + dt_s)
        yv = (v - self._xv) * inv
        yw = (w - self._xw) * inv
        self._xv = np.where(run, self._xv + a * (v - self._xv), self._xv)
        self._xw = np.where(run, self._xw + a * (w - self._xw), self._xw)
        w2, tv, vw, tw = w * w, np.tanh(v / COULOMB_V_M_S), v * w, np.tanh(
            w / COULOMB_W_RAD_S)
        new = np.empty_like(q)
        new[0] = q[0] + a * (0.5 * (p[0] + v) - q[0])
        new[1] = q[1] + a * (0.5 * (p[1] + w2) - q[1])
        new[2] = q[2] + a * (0.5 * (p[2] + tv) - q[2])
        new[3] = q[3] + a * (0.5 * (p[3] + w) - q[3])
        new[4] = q[4] + a * (0.5 * (p[4] + vw) - q[4])
        new[5] = q[5] + a * (0.5 * (p[5] + tw) - q[5])
        new[6] = q[6] + a * (1.0 - q[6])
        new[7] = q[7] + a * (self._uv - q[7])
        new[8] = q[8] + a * (self._uw - q[8])
        q[:, run] = new[:, run]
        psi = np.stack((v, w2, tv, w, vw, tw))
        p[:, run] = psi[:, run]
        s[:9, run] += q[:, run]
        s[9, run] += yv[run]
        s[10, run] += yw[run]
        self._n = np.where(run, self._n + 1.0, self._n)
        self._h = np.where(run, self._h + dt_s, self._h)
        end = run & (self._h >= SOLVE_PERIOD_S)
        if end.any():
            due = end & (self._pend_n > 0.0)
            if due.any():
                self._solve(due)
            pend = self._pend
            pend[:, end] = s[:, end]
            s[:, end] = 0.0
            self._pend_h = np.where(end, self._h, self._pend_h)
            self._pend_n = np.where(end, self._n, self._pend_n)
            self._h = np.where(end, 0.0, self._h)
            self._n = np.where(end, 0.0, self._n)

    def _solve(self, due: np.ndarray) -> None:
        s, h = self._pend, self._pend_h
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            m = 1.0 / np.where(due, self._pend_n, 1.0)
            lam = np.exp(-h / self._forget)
            c = s[6] * m
            self.info_v = _tick(self.r_v, self.theta_v, self.info_v, due, s[0] * m, s[1] * m,
                                c, s[2] * m, s[7] * m, s[9] * m, h, lam)
            self.info_w = _tick(self.r_w, self.theta_w, self.info_w, due, s[3] * m, s[4] * m,
                                c, s[5] * m, s[8] * m, s[10] * m, h, lam)
            lo, hi = self._lo, self._hi
            b = self.theta_v[-1]
            take = due & (self.info_v >= self._min_info_v) & (b > 0.0)
            r = 1.0 / np.where(take, b, 1.0)
            self.rho_v = np.where(take, np.where(r < lo, lo, np.where(r > hi, hi, r)),
                                  self.rho_v)
            b = self.theta_w[-1]
            take = due & (self.info_w >= self._min_info_w) & (b > 0.0)
            r = 1.0 / np.where(take, b, 1.0)
            self.rho_w = np.where(take, np.where(r < lo, lo, np.where(r > hi, hi, r)),
                                  self.rho_w)


def _tick(r: np.ndarray, th: np.ndarray, info: np.ndarray, due: np.ndarray,
          z0: np.ndarray, z1: np.ndarray, z2: np.ndarray, z3: np.ndarray, z4: np.ndarray,
          y: np.ndarray, h: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """:meth:`_Channel.tick` on the robots in ``due`` (r and th in place); returns the new
    I_beta (the old one where not due or where a pivot fails)."""
    eps = y - (z0 * th[0] + z1 * th[1] + z2 * th[2] + z3 * th[3] + z4 * th[4])
    prior = (1.0 - lam) * RIDGE
    he = h * eps
    z = (z0, z1, z2, z3, z4)
    new = np.empty_like(r)
    for i in range(N_PARAMS):
        for j in range(i + 1):
            k = _TRI[i][j]
            new[k] = lam * r[k] + h * z[i] * z[j] + (prior if i == j else 0.0)
    # the single form adds ``prior`` only on the diagonal: x + 0.0 == x, bit for bit
    r[:, due] = new[:, due]
    d = [he * z0 - prior * th[0], he * z1 - prior * th[1], he * z2 - prior * th[2],
         he * z3 - prior * th[3], he * z4 + prior * (1.0 - th[4])]
    L = np.zeros_like(r)
    ok = due.copy()
    for i in range(N_PARAMS):
        ti = _TRI[i]
        for j in range(i + 1):
            tj = _TRI[j]
            s = r[ti[j]].copy()
            for k in range(j):
                s = s - L[ti[k]] * L[tj[k]]
            if j == i:
                ok &= s > 0.0
                L[ti[i]] = np.sqrt(np.where(s > 0.0, s, 1.0))
            else:
                L[ti[j]] = s / L[tj[j]]
    for i in range(N_PARAMS):
        ti = _TRI[i]
        s = d[i]
        for k in range(i):
            s = s - L[ti[k]] * d[k]
        d[i] = s / L[ti[i]]
    for i in range(N_PARAMS - 1, -1, -1):
        s = d[i]
        for k in range(i + 1, N_PARAMS):
            s = s - L[_TRI[k][i]] * d[k]
        d[i] = s / L[_TRI[i][i]]
    for i in range(N_PARAMS):
        th[i] = np.where(ok, th[i] + d[i], th[i])
    last = L[_DIAG[-1]]
    return np.where(ok, last * last, info)
