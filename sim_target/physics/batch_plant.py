"""N independent plants advanced together: numpy over the batch axis.

:class:`BatchPlant` is :class:`~sim_target.physics.plant.Plant` for N robots, each with
its own true parameters, events and encoders, built from N single plants (which parse the
scenario's events and seed the encoders' noise streams). One :meth:`BatchPlant.step`
is N single steps: torque limits, the pulses acting at the step's start, payload changes
when due, and ``substeps`` RK4 steps of the dynamics of :mod:`firmware_py.core.dynamics`
(eq. 7-10 with the mass-centre offset terms). The encoders quantise and filter as
:mod:`sim_target.physics.encoder` does, and draw their noise from the same per-encoder
generators, so a batch reproduces the single plants' numbers (to the last bits of numpy's
sin and cos).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from firmware_py.core.dynamics import Dynamics
from sim_target.physics.encoder import TWO_PI
from sim_target.physics.plant import Plant

__all__ = ["BatchPlant"]

#: The RK4 weights of the four stages.
_RK4_W = np.array((1.0, 2.0, 2.0, 1.0))
#: Steps of encoder noise drawn at once per noisy encoder.
NOISE_BLOCK = 1024


class BatchPlant:
    """N robots; ``state`` is (7, N): x, y, theta, v, w, phi_R, phi_L (m, rad, m/s, rad/s).

    Args:
        plants: fresh single plants, one per robot, all with the same ``substeps`` and
            ``offset_terms``; the batch takes over their events and noise generators.
    """

    def __init__(self, plants: Sequence[Plant]) -> None:
        if not plants:
            raise ValueError("a batch needs at least one plant")
        subs = {p.options.substeps for p in plants}
        offs = {p.options.offset_terms for p in plants}
        if len(subs) != 1 or len(offs) != 1:
            raise ValueError("batch plants must share substeps and offset_terms")
        self.n = n = len(plants)
        self.substeps = subs.pop()
        self.offset_terms = offs.pop()
        self.t_s = 0.0
        self.state = np.array([p.state for p in plants], dtype=float).T.copy()
        self.params = [p.params for p in plants]
        self._coef = np.array([p.dynamics.coefficients() for p in plants], dtype=float).T.copy()
        self._set_rates()
        self.torque_limit = np.array([p.params.torque_limit_nm for p in plants])
        # pulses: (robot, t0, t1, F_long, F_lat, tau_R, tau_L), in each plant's order
        rows = [(i, *pulse) for i, p in enumerate(plants) for pulse in p._pulses]
        pulses = np.array(rows, dtype=float).reshape(-1, 7)
        self._p_idx = pulses[:, 0].astype(np.intp)
        self._p_t0, self._p_t1 = pulses[:, 1], pulses[:, 2]
        self._p_loads = pulses[:, 3:7].T.copy()  # (4, P)
        #: Payload changes applied so far (the oracle follows them).
        self.payload_changes = 0
        self._payloads = [sorted(p._payloads, key=lambda e: e.at_s) for p in plants]
        times = [q[0].at_s for q in self._payloads if q]
        self._next_payload_s = min(times) if times else math.inf
        # encoders: right (0) and left (1) of every robot
        enc = [p.encoders for p in plants]
        self._sign = np.array([[e[0].sign for e in enc], [e[1].sign for e in enc]], dtype=float)
        cpr = np.array([p.encoders[0].spec.counts_per_rev for p in plants], dtype=float)
        self._quantise = cpr > 0
        self._cpr = np.where(self._quantise, cpr, 1.0)
        tau = np.array([p.encoders[0].spec.vel_filter_tau_s for p in plants], dtype=float)
        self._filtered = tau > 0.0
        self._tau = np.where(self._filtered, tau, 1.0)
        self._vel_f = np.zeros((2, n))
        self._first = True
        sd = np.array([p.encoders[0].spec.vel_noise_turns_s for p in plants], dtype=float)
        self._noisy = np.flatnonzero(sd > 0.0)
        self._noise_sd = sd[self._noisy]
        self._noise_rngs = [(enc[i][0]._rng, enc[i][1]._rng) for i in self._noisy]
        self._noise = np.zeros((2, self._noisy.size, 0))
        self._noise_k = 0
        self.applied_torque_nm = (np.zeros(n), np.zeros(n))
        # The delay line (PlantOptions.delay_steps, each robot its own): a ring of the
        # last L = max delay + 1 commanded torques, (L, 2, N); step k writes slot k mod L
        # and robot i reads slot (k - d_i) mod L, which zero-fills before the first command.
        delays = np.array([p.options.delay_steps for p in plants], dtype=np.intp)
        self._delays = delays
        self._ring = np.zeros((int(delays.max()) + 1, 2, n)) if delays.any() else None
        self._ring_k = 0
        self._robots = np.arange(n)

    # --- stepping --------------------------------------------------------------------------
    def _apply_due_payloads(self) -> None:
        t = self.t_s + 1e-12
        for i, queue in enumerate(self._payloads):
            changed = False
            while queue and queue[0].at_s <= t:
                e = queue.pop(0)
                self.params[i] = self.params[i].with_payload(e.mass_kg, e.inertia_kgm2)
                self.payload_changes += 1
                changed = True
            if changed:
                self._coef[:, i] = Dynamics(self.params[i], self.offset_terms).coefficients()
                self._set_rates()
        times = [q[0].at_s for q in self._payloads if q]
        self._next_payload_s = min(times) if times else math.inf

    def step(self, tau_r: np.ndarray, tau_l: np.ndarray, dt_s: float) -> None:
        """Advance every robot ``dt_s`` s holding its commanded wheel torques (Nm)."""
        if self._next_payload_s <= self.t_s + 1e-12:
            self._apply_due_payloads()
        if self._ring is not None:
            ring, k = self._ring, self._ring_k
            slot = k % ring.shape[0]
            ring[slot, 0], ring[slot, 1] = tau_r, tau_l
            old = ring[(k - self._delays) % ring.shape[0], :, self._robots]  # (N, 2)
            tau_r, tau_l = old[:, 0], old[:, 1]
            self._ring_k = k + 1
        lim = self.torque_limit
        tr, tl = np.clip(tau_r, -lim, lim), np.clip(tau_l, -lim, lim)
        self.applied_torque_nm = (tr, tl)
        fl = ft = 0.0
        if self._p_idx.size:
            t = self.t_s
            act = (self._p_t0 <= t) & (t < self._p_t1)  # EventSpec.active
            if act.any():
                idx, loads = self._p_idx[act], self._p_loads[:, act]
                fl, ft, xr, xl = (np.bincount(idx, weights=w, minlength=self.n) for w in loads)
                tr, tl = tr + xr, tl + xl
        self._rk4(dt_s / self.substeps, self.substeps, tr, tl, fl, ft)
        self.t_s += dt_s

    def _rk4(self, h: float, n: int, tau_r: np.ndarray, tau_l: np.ndarray,
             f_long: np.ndarray | float, f_lat: np.ndarray | float) -> None:
        """``n`` RK4 steps of ``h`` s: :meth:`Dynamics.rk4_steps` over the batch axis.

        Arranged for few numpy calls (the cost at N <= 1000 is per call): (v, w) and their
        slopes are one (2, N) array, with

            (v', w') = Q - F (v, w) + G (w, v) w,   Q = ((tR + tL)/r + F_long, R (tR - tL)/r
            + d F_lat) / (M', J'),  F = (2 K1/r^2, 2 K1 R^2/r^2) / (M', J'),
            G = (M d, -M d) / (M', J')

        (eq. 10 with the offset terms, multiplied out); the stage headings depend on w
        only, so the eight cos and sin of a step are two calls on (4, N). The sums of
        the slopes of x, y, phi_R, phi_L are formed once. Equal to the single plant's
        numbers up to rounding (the terms are grouped differently): ~1e-16 relative.
        """
        r, big_r, inv_m, inv_j, fv, fw, md, d = self._coef
        s = self.state
        x, y, th, pr, pl = s[0], s[1], s[2], s[5], s[6]
        vw = s[3:5]
        inv = self._inv_mj
        q = np.array(((tau_r + tau_l) / r + f_long, big_r * (tau_r - tau_l) / r + d * f_lat))
        q *= inv
        f, g = self._f_mj, self._g_mj
        hh, c6 = 0.5 * h, h / 6.0
        heads = np.empty((4, self.n))
        speeds = np.empty((4, self.n))
        for _ in range(n):
            k1 = q - f * vw + g * vw[::-1] * vw[1]
            s2 = vw + hh * k1
            k2 = q - f * s2 + g * s2[::-1] * s2[1]
            s3 = vw + hh * k2
            k3 = q - f * s3 + g * s3[::-1] * s3[1]
            s4 = vw + h * k3
            k4 = q - f * s4 + g * s4[::-1] * s4[1]
            heads[0], heads[1], heads[2], heads[3] = th, th + hh * vw[1], th + hh * s2[1], \
                th + h * s3[1]
            speeds[0], speeds[1], speeds[2], speeds[3] = vw[0], s2[0], s3[0], s4[0]
            sw = vw + 2.0 * s2 + 2.0 * s3 + s4  # (sum v, sum w), RK4 weights
            x = x + c6 * (_RK4_W @ (speeds * np.cos(heads)))
            y = y + c6 * (_RK4_W @ (speeds * np.sin(heads)))
            th = th + c6 * sw[1]
            rw = big_r * sw[1]
            pr = pr + c6 * (sw[0] + rw) / r
            pl = pl + c6 * (sw[0] - rw) / r
            vw = vw + c6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        self.state = np.array((x, y, th, vw[0], vw[1], pr, pl))

    def _set_rates(self) -> None:
        """The (2, N) factors of :meth:`_rk4` from the coefficients."""
        c = self._coef
        self._inv_mj = np.array((c[2], c[3]))
        self._f_mj = np.array((c[4], c[5])) * self._inv_mj
        self._g_mj = np.array((c[6], -c[6])) * self._inv_mj

    # --- outputs ---------------------------------------------------------------------------
    @property
    def pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x m, y m, theta rad) of every robot's axle centre."""
        return self.state[0], self.state[1], self.state[2]

    def _draw_noise(self) -> None:
        """The next NOISE_BLOCK samples of each noisy encoder, from its own generator."""
        k = NOISE_BLOCK
        block = np.empty((2, self._noisy.size, k))
        for j, ((g_r, g_l), sd) in enumerate(zip(self._noise_rngs, self._noise_sd.tolist())):
            block[0, j] = [g_r.gauss(0.0, sd) for _ in range(k)]
            block[1, j] = [g_l.gauss(0.0, sd) for _ in range(k)]
        self._noise, self._noise_k = block, 0

    def read_encoders(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(positions turns, velocity estimates turns/s), each (2, N): row 0 the right
        wheels, row 1 the left, in each drive's direction (Encoder.sample over the batch)."""
        s = self.state
        r, big_r = self._coef[0], self._coef[1]
        v, w = s[3], s[4]
        omega = np.array(((v + big_r * w) / r, (v - big_r * w) / r))
        turns = self._sign * s[5:7] / TWO_PI
        turns = np.where(self._quantise, np.floor(turns * self._cpr) / self._cpr, turns)
        vel = self._sign * omega / TWO_PI
        if self._first:
            self._vel_f = vel
            self._first = False
        else:
            f = self._vel_f + (vel - self._vel_f) * np.minimum(1.0, dt_s / self._tau)
            self._vel_f = np.where(self._filtered, f, vel)
        out = self._vel_f
        if self._noisy.size:
            if self._noise_k >= self._noise.shape[2]:
                self._draw_noise()
            out = out.copy()
            out[:, self._noisy] += self._noise[:, :, self._noise_k]
            self._noise_k += 1
        return turns, out
