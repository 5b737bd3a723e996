"""The RBF-network adaptive torque controller of the paper, eq. (12)-(22), corrected.

State X = [v, w], desired X_d = [v_d, w_d] from the kinematic controller, e = X_d - X.

    phi_i(X) = exp(-sum_j ((X_j - c_ij) / s_j)^2 / 2)        Gaussian units (Sec. V.A)
    U = Bu^-1 (-W^T phi(X) + X_d' + K e)                     eq. (12) with f^ = W^T phi
    W' = -F phi e^T                                          eq. (20), sign corrected
    W <- W - F dt phi e^T                                    eq. (22), with the time step

Bu is built from the *nominal* robot parameters (g(X) of eq. 11); f(X) is learnt.
The printed sign (+F phi e^T) makes V of eq. (16) grow (PAPER_NOTES.md); it stays
selectable as ``paper_sign`` for the Lyapunov test. Options beyond the paper:
sigma-modification W' = -F (phi e^T + sigma W), and projection of W onto |W|_F <= bound.

Beyond the paper, the input gain is learnt too (``gain_adapt``, on by default; false is
the paper's law with the nominal Bu).
Bu has the structure [[b_v, b_v], [b_w, -b_w]], so a robot whose mass or yaw inertia
differs from the nominal one has Bu_true = diag(1/rho_v, 1/rho_w) Bu, with rho the
effective mass and yaw inertia over the nominal ones. With the estimate rho_hat (1 = the
nominal robot) the law is

    y = X_d' - W^T phi(X)
    U = Bu^-1 (diag(rho_hat) y + K e)                       eq. (12) with the gain learnt

and rho_hat comes from (``gain_law``):

- ``identifier`` (the default): least squares on the filtered plant, rho_j X_j' =
  (Bu U)_j + f_j(X) with a small model of f, identified from the applied torque and the
  measured X (:mod:`~firmware_py.control.gain_identifier`); its data are evidence only
  while |e_v| < gain_id_gate_v_m_s and |e_w| < gain_id_gate_w_rad_s;
- ``gradient``: rho_hat_j' = gamma_j e_j y_j, projected onto [gain_min, gain_max], only
  while |e_v| < gain_gate_v_m_s and |e_w| < gain_gate_w_rad_s (it keeps e -> 0 but
  does not identify rho on the lemniscate).

docs/paper.md, "Learning the input gain", gives both arguments and the measurements.
With ``gain_adapt: false`` rho_hat stays 1 and U = Bu^-1 (-W^T phi + X_d' + K e) is
eq. (12) exactly.

The step runs in plain floats on preallocated buffers (see :class:`RbfTorqueController`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_py.control.gain_identifier import GainIdentifier
from firmware_py.core.config import ConfigError, choice, rng
from firmware_py.core.robot import RobotParams


@dataclass(frozen=True, slots=True)
class RbfConfig:
    gain_k: tuple[float, float] = (1.5, 1.5)
    #: Unit centres in (v m/s, w rad/s); the paper uses six units.
    centres: tuple[tuple[float, float], ...] = (
        (-0.3, -1.0), (0.0, -1.0), (0.3, -1.0), (-0.3, 1.0), (0.0, 1.0), (0.3, 1.0))
    #: Gaussian widths per input dimension, (m/s, rad/s).
    widths: tuple[float, float] = (0.3, 1.0)
    #: F = learning_rate * I.
    learning_rate: float = field(default=50.0, metadata=rng(0.0, 1e6))
    initial_weight: float = field(default=0.0, metadata=rng(-1e3, 1e3))
    sigma: float = field(default=0.002, metadata=rng(0.0, 1e3))
    #: Projection bound on the Frobenius norm of W; 0 turns projection off.
    weight_bound: float = field(default=10.0, metadata=rng(0.0, 1e6))
    #: Use the paper's printed update sign (+F phi e^T): unstable, for demonstrations.
    paper_sign: bool = False
    #: Learn the input gain (beyond the paper; docs/paper.md, "Learning the input gain"):
    #: rho_hat, the effective mass and yaw inertia over the nominal robot's; false = Bu of
    #: the nominal robot, as in the paper.
    gain_adapt: bool = True
    #: Gradient law (``gain_law: gradient``): gamma_v of rho_v' = gamma_v e_v y_v, s^2/m^2.
    gain_rate_v: float = field(default=2000.0, metadata=rng(0.0, 1e9))
    #: gamma_w of rho_w' = gamma_w e_w y_w, s^2/rad^2.
    gain_rate_w: float = field(default=200.0, metadata=rng(0.0, 1e9))
    #: Projection of rho_hat onto [gain_min, gain_max] (ratios to the nominal robot).
    gain_min: float = field(default=0.5, metadata=rng(0.0, 1.0, lo_open=True))
    gain_max: float = field(default=3.0, metadata=rng(1.0, 100.0))
    #: Gradient law: rho_hat adapts only while |e_v| < this, m/s (0 = always).
    gain_gate_v_m_s: float = field(default=0.01, metadata=rng(0.0, 10.0))
    #: Gradient law: rho_hat adapts only while |e_w| < this, rad/s (0 = always).
    gain_gate_w_rad_s: float = field(default=0.03, metadata=rng(0.0, 100.0))
    #: How rho_hat is learnt: ``identifier`` (least squares on the filtered plant,
    #: :mod:`~firmware_py.control.gain_identifier`) or ``gradient`` (rho' = gamma e y).
    gain_law: str = field(default="identifier", metadata=choice("identifier", "gradient"))
    #: Identifier: time constant tau of the filter F = 1/(tau s + 1), s.
    gain_id_tau_s: float = field(default=0.5, metadata=rng(0.0, 100.0, lo_open=True))
    #: Identifier: forgetting time constant T of the least squares, s.
    gain_id_forget_s: float = field(default=5.0, metadata=rng(0.0, 1e6, lo_open=True))
    #: Identifier: rho_v is taken only while the data of a forgetting window carry this
    #: RMS of F[u_v] not explained by friction, offset and constant, m/s^2.
    gain_id_excitation_v_m_s2: float = field(default=0.004, metadata=rng(0.0, 100.0))
    #: Identifier: the same for rho_w, rad/s^2.
    gain_id_excitation_w_rad_s2: float = field(default=0.004, metadata=rng(0.0, 1000.0))
    #: Identifier: its data are evidence only while |e_v| < this, m/s (0 = always):
    #: outside, its filters restart (a push is not in the model).
    gain_id_gate_v_m_s: float = field(default=0.05, metadata=rng(0.0, 10.0))
    #: Identifier: the same for |e_w|, rad/s (0 = always).
    gain_id_gate_w_rad_s: float = field(default=0.2, metadata=rng(0.0, 100.0))

    def validate(self, source: str, prefix: str) -> None:
        if not self.centres:
            raise ConfigError(source, f"{prefix}.centres", "needs at least one unit")
        for i, s in enumerate(self.widths):
            if s <= 0.0:
                raise ConfigError(source, f"{prefix}.widths[{i}]", "must be > 0")
        for i, k in enumerate(self.gain_k):
            if k <= 0.0:
                raise ConfigError(source, f"{prefix}.gain_k[{i}]", "must be > 0")

    @property
    def n_units(self) -> int:
        return len(self.centres)


class RbfTorqueController:
    """Adaptive torque law; ``weights`` (n_units x 2, W of eq. 12) is the learnt state.

    The step is the lean hot path of the control loop: plain floats, one pass over the
    units, no numpy call and no allocation but a few floats per step. W lives in one
    two-float list per unit (``_rows``); ``weights`` gives it as a numpy array, a fresh
    read-only copy on each access (so it is always in sync, and an in-place write to it
    fails loudly instead of being lost): change W with :meth:`load_weights` or
    :meth:`reset_weights`. ``phi`` holds phi(X) of the last :meth:`features` call.
    """

    N_IN = 2
    N_OUT = 2

    def __init__(self, cfg: RbfConfig, nominal: RobotParams) -> None:
        self.cfg = cfg
        n = cfg.n_units
        self.centres = np.array(cfg.centres, dtype=float)
        self.inv_widths = 1.0 / np.array(cfg.widths, dtype=float)
        bu = np.array(nominal.bu, dtype=float)
        self.bu_inv = np.linalg.inv(bu)
        self.k = np.array(cfg.gain_k, dtype=float)
        #: Row i of W as [W_i1, W_i2], one list per unit, updated in place.
        self._rows = [[float(cfg.initial_weight)] * self.N_OUT for _ in range(n)]
        #: |W|_F^2, kept with the rows (summed row by row in the update's own pass).
        self._n2 = self._norm2()
        self.phi = np.zeros(n)
        self.update_count = 0
        self._sign = 1.0 if cfg.paper_sign else -1.0
        # Constants of the step as floats: the centres (c_i1, c_i2), 1/s_j, K, Bu^-1.
        self._units = tuple((float(c[0]), float(c[1])) for c in self.centres)
        self._iv, self._iw = float(self.inv_widths[0]), float(self.inv_widths[1])
        self._k0, self._k1 = float(self.k[0]), float(self.k[1])
        bi = self.bu_inv
        self._bi = (float(bi[0, 0]), float(bi[0, 1]), float(bi[1, 0]), float(bi[1, 1]))
        self._rate = float(cfg.learning_rate)
        self._decay_rate = float(cfg.learning_rate * cfg.sigma)
        self._bound = float(cfg.weight_bound)
        #: rho_hat = (rho_v, rho_w), the input-gain estimate: effective mass and yaw inertia
        #: over the nominal robot's (1, 1 = the nominal robot; beyond the paper).
        self.rho_v = self.rho_w = 1.0
        self._gain_on = bool(cfg.gain_adapt)
        self._gv, self._gw = float(cfg.gain_rate_v), float(cfg.gain_rate_w)
        self._rho_lo, self._rho_hi = float(cfg.gain_min), float(cfg.gain_max)
        self._gate_v = float(cfg.gain_gate_v_m_s) or math.inf
        self._gate_w = float(cfg.gain_gate_w_rad_s) or math.inf
        #: The least-squares identifier of rho (``gain_law: identifier``), else None.
        self.identifier: GainIdentifier | None = None
        if self._gain_on and cfg.gain_law == "identifier":
            self.identifier = GainIdentifier(
                cfg.gain_id_tau_s, cfg.gain_id_forget_s,
                (cfg.gain_id_excitation_v_m_s2, cfg.gain_id_excitation_w_rad_s2),
                (cfg.gain_min, cfg.gain_max), (float(bu[0, 0]), float(bu[1, 0])),
                nominal.torque_limit_nm)
        self._id_gate_v = float(cfg.gain_id_gate_v_m_s) or math.inf
        self._id_gate_w = float(cfg.gain_id_gate_w_rad_s) or math.inf

    @property
    def weights(self) -> np.ndarray:
        """W (n_units x 2), a read-only copy of the current weights."""
        a = np.array(self._rows, dtype=float)
        a.setflags(write=False)
        return a

    def reset_weights(self) -> None:
        w0 = float(self.cfg.initial_weight)
        for row in self._rows:
            row[0] = row[1] = w0
        self._n2 = self._norm2()
        self.rho_v = self.rho_w = 1.0
        if self.identifier is not None:
            self.identifier.reset()
        self.update_count = 0

    def interrupt(self) -> None:
        """The torque of the last update was not the one applied (the loop skipped the law,
        zeroed or changed the torque): the identifier's filters restart at the next update
        (its estimate and least squares are kept; the block in flight is dropped)."""
        if self.identifier is not None:
            self.identifier.interrupt()

    @property
    def gain_estimate(self) -> tuple[float, float]:
        """rho_hat = (rho_v, rho_w): the effective mass and yaw inertia over the nominal
        robot's, as the law believes them (1, 1 with ``gain_adapt: false``)."""
        return self.rho_v, self.rho_w

    @property
    def learns_gain(self) -> bool:
        """True when rho_hat is learnt (``gain_adapt``) and so worth saving."""
        return self._gain_on

    def load_gain_estimate(self, rho_v: float, rho_w: float) -> bool:
        """Start from a stored rho_hat (a warm start), projected onto [gain_min, gain_max].
        The identifier keeps no data of the run that found it: it re-identifies rho_hat
        from the next informative motion and until then the law uses this one. False (and
        nothing changes) when the law does not learn the gain or a value is not finite."""
        if not (self._gain_on and math.isfinite(rho_v) and math.isfinite(rho_w)):
            return False
        lo, hi = self._rho_lo, self._rho_hi
        self.rho_v = min(hi, max(lo, float(rho_v)))
        self.rho_w = min(hi, max(lo, float(rho_w)))
        if self.identifier is not None:
            self.identifier.rho_v, self.identifier.rho_w = self.rho_v, self.rho_w
        return True

    def load_weights(self, w: np.ndarray, update_count: int = 0) -> None:
        shape = (len(self._rows), self.N_OUT)
        if w.shape != shape:
            raise ValueError(f"weights shape {w.shape} does not fit {shape}")
        for row, src in zip(self._rows, np.asarray(w, dtype=float).tolist()):
            row[0], row[1] = src
        self._n2 = self._norm2()
        self.update_count = update_count

    def features(self, v: float, w: float) -> np.ndarray:
        """phi(X) of Sec. V.A into ``self.phi`` (and returned): for X = (v m/s, w rad/s),
        phi_i = exp(-((v - c_i1)^2/s_1^2 + (w - c_i2)^2/s_2^2) / 2)."""
        iv, iw, ex, phi = self._iv, self._iw, math.exp, self.phi
        for i, (cv, cw) in enumerate(self._units):
            zv = (v - cv) * iv
            zw = (w - cw) * iw
            phi[i] = ex((zv * zv + zw * zw) * -0.5)
        return phi

    def update(self, v: float, w: float, vd: float, wd: float, dvd: float, dwd: float,
               dt_s: float, adapt: bool = True) -> tuple[float, float]:
        """(tau_R, tau_L) in Nm for measured X = (v m/s, w rad/s), desired X_d = (v_d, w_d)
        and X_d' (m/s^2, rad/s^2): U = Bu^-1 (diag(rho_hat) (X_d' - W^T phi(X)) + K e),
        eq. (12) with e = X_d - X and the learnt input gain rho_hat (beyond the paper; 1
        with ``gain_adapt: false``); then, when ``adapt``, W <- W - F dt phi e^T, eq. (22)
        (the options: sigma-modification, projection, the printed sign). rho_hat: with
        ``gain_law: identifier`` the identifier takes this X first (inside its gate) and
        the torque returned, for the next period; with ``gradient``
        rho_hat_j <- clip(rho_hat_j + gamma_j dt e_j y_j) with y = X_d' - W^T phi, inside
        the gate, after the torque.

        One pass over the units computes phi_i, adds its share to f^ = W^T phi with the
        weights before the update, and updates row i (eq. 22 at row i reads only row i).
        """
        ev, ew = vd - v, wd - w
        iv, iw, ex = self._iv, self._iw, math.exp
        f0 = f1 = 0.0
        if not adapt:
            for (cv, cw), row in zip(self._units, self._rows):
                zv = (v - cv) * iv
                zw = (w - cw) * iw
                p = ex((zv * zv + zw * zw) * -0.5)
                f0 += p * row[0]
                f1 += p * row[1]
        elif self._decay_rate > 0.0:  # sigma-modification: W' = -F (phi e^T + sigma W)
            g = self._sign * self._rate * dt_s  # -F dt (+F dt with the printed sign)
            keep = 1.0 - self._decay_rate * dt_s
            n2 = 0.0
            for (cv, cw), row in zip(self._units, self._rows):
                zv = (v - cv) * iv
                zw = (w - cw) * iw
                p = ex((zv * zv + zw * zw) * -0.5)
                w0, w1 = row
                f0 += p * w0
                f1 += p * w1
                w0 = row[0] = w0 * keep + p * ev * g
                w1 = row[1] = w1 * keep + p * ew * g
                n2 += w0 * w0 + w1 * w1
            self._n2 = n2
        else:
            g = self._sign * self._rate * dt_s
            n2 = 0.0
            for (cv, cw), row in zip(self._units, self._rows):
                zv = (v - cv) * iv
                zw = (w - cw) * iw
                p = ex((zv * zv + zw * zw) * -0.5)
                w0, w1 = row
                f0 += p * w0
                f1 += p * w1
                w0 = row[0] = w0 + p * ev * g
                w1 = row[1] = w1 + p * ew * g
                n2 += w0 * w0 + w1 * w1
            self._n2 = n2
        if adapt:
            if self._bound > 0.0 and math.sqrt(self._n2) > self._bound:
                self._project()
            self.update_count += 1
        # y = X_d' - f^, a = diag(rho_hat) y + K e, then U = Bu^-1 a
        y0 = dvd - f0
        y1 = dwd - f1
        ident = self.identifier
        if ident is not None:  # least squares on the filtered plant, inside the gate
            ident.step(v, w, dt_s,
                       adapt and abs(ev) < self._id_gate_v and abs(ew) < self._id_gate_w)
            self.rho_v, self.rho_w = ident.rho_v, ident.rho_w
            a0 = ident.rho_v * y0 + self._k0 * ev
            a1 = ident.rho_w * y1 + self._k1 * ew
            b00, b01, b10, b11 = self._bi
            tr, tl = b00 * a0 + b01 * a1, b10 * a0 + b11 * a1
            ident.applied(tr, tl)  # acts over the next period
            return tr, tl
        rv, rw = self.rho_v, self.rho_w
        a0 = rv * y0 + self._k0 * ev
        a1 = rw * y1 + self._k1 * ew
        if adapt and self._gain_on and abs(ev) < self._gate_v and abs(ew) < self._gate_w:
            lo, hi = self._rho_lo, self._rho_hi
            rv += self._gv * dt_s * ev * y0  # rho_hat' = Gamma e y, then the projection
            rw += self._gw * dt_s * ew * y1
            self.rho_v = lo if rv < lo else (hi if rv > hi else rv)
            self.rho_w = lo if rw < lo else (hi if rw > hi else rw)
        b00, b01, b10, b11 = self._bi
        return b00 * a0 + b01 * a1, b10 * a0 + b11 * a1

    def _project(self) -> None:
        """Projection of W onto |W|_F <= weight_bound (an option beyond the paper)."""
        n = self.weight_norm
        if n > self._bound:
            k = self._bound / n
            for row in self._rows:
                row[0] *= k
                row[1] *= k
            self._n2 = self._norm2()

    @property
    def weight_norm(self) -> float:
        """|W|_F, the Frobenius norm of the weights (kept by every change of W)."""
        return math.sqrt(self._n2)

    def _norm2(self) -> float:
        """|W|_F^2 from the rows, summed row by row (as the update's pass does)."""
        n2 = 0.0
        for w0, w1 in self._rows:
            n2 += w0 * w0 + w1 * w1
        return n2
