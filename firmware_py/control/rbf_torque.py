"""The RBF-network adaptive torque controller of the paper, eq. (12)-(22), corrected.

State X = [v, w], desired X_d = [v_d, w_d] from the kinematic controller, e = X_d - X.

    phi_i(X) = exp(-sum_j ((X_j - c_ij) / s_j)^2 / 2)        Gaussian units (Sec. V.A)
    U = Bu^-1 (-W^T phi(X) + X_d' + K e)                     eq. (12) with f^ = W^T phi
    W' = -F phi e^T                                          eq. (20), sign corrected
    W <- W - F dt phi e^T                                    eq. (22), with the time step

Bu is built from the *nominal* robot parameters (g(X) of eq. 11); f(X) is learnt.
The printed sign (+F phi e^T) makes V of eq. (16) grow (docs/paper.md, Errata, E1); it stays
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

The step runs in plain floats on one preallocated flat block, :func:`rbf_update`, compiled
with numba when installed (see :class:`RbfTorqueController`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from firmware_py.control.gain_identifier import (
    G_RHO_V,
    G_RHO_W,
    GainIdentifier,
    identifier_applied,
    identifier_step,
)
from firmware_py.control.laws import LawEntry
from firmware_py.control.layout import (
    R_B00,
    R_B01,
    R_B10,
    R_B11,
    R_BOUND,
    R_COUNT,
    R_DECAY,
    R_GAIN,
    R_GAIN_ON,
    R_GATE_V,
    R_GATE_W,
    R_GV,
    R_GW,
    R_HI,
    R_ID,
    R_ID_GATE_V,
    R_ID_GATE_W,
    R_IV,
    R_IW,
    R_K0,
    R_K1,
    R_LO,
    R_N2,
    R_N_UNITS,
    R_RHO_V,
    R_RHO_W,
    U_0,
    Slot,
)
from firmware_py.core import jit
from firmware_py.core.config import ConfigError, choice, rng
from firmware_py.core.jit import compiled, equation, python_of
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


_exp = math.exp  # one global lookup per unit in the interpreter (numba sees math.exp)


@equation
def rbf_exponent(v: float, w: float, cv: float, cw: float, iv: float, iw: float) -> float:
    """ln phi_i(X) of unit i (Sec. V.A): -((v - c_i1)^2 / s_1^2 + (w - c_i2)^2 / s_2^2) / 2
    for X = (v m/s, w rad/s), the centre (c_i1, c_i2) and iv = 1/s_1 s/m, iw = 1/s_2 s/rad."""
    zv = (v - cv) * iv
    zw = (w - cw) * iw
    return (zv * zv + zw * zw) * -0.5


@equation
def rbf_weight_step(w0: float, w1: float, keep: float, p: float, ev: float, ew: float,
                    g: float) -> tuple[float, float]:
    """Row i of eq. (22) with the sigma-modification: W_ij <- keep W_ij + g phi_i e_j for
    e = (e_v m/s, e_w rad/s), with g = -F dt (+F dt with the printed sign) and
    keep = 1 - F sigma dt (1 = off)."""
    return w0 * keep + p * ev * g, w1 * keep + p * ew * g


@equation
def rbf_torques(f0: float, f1: float, dvd: float, dwd: float, ev: float, ew: float,
                rv: float, rw: float, k0: float, k1: float, b00: float, b01: float,
                b10: float, b11: float) -> tuple[float, float, float, float]:
    """Eq. (12) with the learnt input gain: y = X_d' - f^ (f^ = W^T phi = (f0, f1)),
    a = diag(rho_hat) y + K e, U = Bu^-1 a with Bu^-1 = [[b00, b01], [b10, b11]]: returns
    (tau_R Nm, tau_L Nm, y_v m/s^2, y_w rad/s^2)."""
    y0 = dvd - f0
    y1 = dwd - f1
    a0 = rv * y0 + k0 * ev
    a1 = rw * y1 + k1 * ew
    return b00 * a0 + b01 * a1, b10 * a0 + b11 * a1, y0, y1


@equation
def gain_gradient_step(rho: float, gamma_dt: float, e: float, y: float, lo: float,
                       hi: float) -> float:
    """The gradient law of rho_hat, one channel: rho <- clip(rho + gamma dt e y, lo, hi)."""
    r = rho + gamma_dt * e * y
    return lo if r < lo else (hi if r > hi else r)

@compiled
def rbf_update(s: Any, v: float, w: float, vd: float, wd: float, dvd: float, dwd: float,
               dt_s: float, adapt: bool) -> tuple[float, float]:
    """:meth:`RbfTorqueController.update` on the law's blocks of ``s`` (the ``R_``
    positions, the identifier's ``G_`` and the units from ``U_0``,
    :mod:`~firmware_py.control.layout`): returns (tau_R Nm, tau_L Nm).

    U = Bu^-1 (diag(rho_hat) (X_d' - W^T phi(X)) + K e), eq. (12) with e = X_d - X; when
    ``adapt``, W <- W - F dt phi e^T, eq. (22) (W <- (1 - F sigma dt) W - F dt phi e^T
    with the sigma-modification), then the projection onto |W|_F <= bound. One pass over
    the units computes phi_i (Sec. V.A), adds its share to f^ = W^T phi with the weights
    before the update and updates row i (eq. 22 at row i reads only row i). rho_hat: the
    identifier takes X first (inside its gate) and the torque returned; or the gradient
    law rho_hat_j <- clip(rho_hat_j + gamma_j dt e_j y_j), inside its gate, after the
    torque. Compiled with numba when installed; the same function runs as Python on a
    list (:mod:`firmware_py.core.jit`)."""
    ev, ew = vd - v, wd - w
    iv, iw = s[R_IV], s[R_IW]
    u1 = len(s)  # the units run from U_0 to the container's end
    f0 = f1 = 0.0
    if not adapt:
        for j in range(U_0, u1, 4):
            p = _exp(rbf_exponent(v, w, s[j], s[j + 1], iv, iw))
            f0 += p * s[j + 2]
            f1 += p * s[j + 3]
    else:
        g = s[R_GAIN] * dt_s  # -F dt (+F dt with the printed sign)
        decay = s[R_DECAY]
        n2 = 0.0
        # sigma-modification W' = -F (phi e^T + sigma W); without it keep = 1 (x * 1.0 is x,
        # bit for bit)
        keep = 1.0 - decay * dt_s if decay > 0.0 else 1.0
        for j in range(U_0, u1, 4):
            j2, j3 = j + 2, j + 3
            p = _exp(rbf_exponent(v, w, s[j], s[j + 1], iv, iw))
            w0, w1 = s[j2], s[j3]
            f0 += p * w0
            f1 += p * w1
            w0, w1 = rbf_weight_step(w0, w1, keep, p, ev, ew, g)
            s[j2], s[j3] = w0, w1
            n2 += w0 * w0 + w1 * w1
        bound = s[R_BOUND]
        if bound > 0.0 and math.sqrt(n2) > bound:  # projection onto |W|_F <= bound
            k = bound / math.sqrt(n2)
            n2 = 0.0
            for j in range(U_0, u1, 4):
                w0 = s[j + 2] = s[j + 2] * k
                w1 = s[j + 3] = s[j + 3] * k
                n2 += w0 * w0 + w1 * w1
        s[R_N2] = n2
        s[R_COUNT] += 1.0
    k0, k1 = s[R_K0], s[R_K1]
    b00, b01, b10, b11 = s[R_B00], s[R_B01], s[R_B10], s[R_B11]
    if s[R_ID] != 0.0:  # least squares on the filtered plant, inside the gate
        identifier_step(s, v, w, dt_s, adapt and abs(ev) < s[R_ID_GATE_V]
                        and abs(ew) < s[R_ID_GATE_W])
        rv = s[R_RHO_V] = s[G_RHO_V]
        rw = s[R_RHO_W] = s[G_RHO_W]
        tr, tl, _, _ = rbf_torques(f0, f1, dvd, dwd, ev, ew, rv, rw, k0, k1, b00, b01, b10,
                                   b11)
        identifier_applied(s, tr, tl)  # acts over the next period
        return tr, tl
    rv, rw = s[R_RHO_V], s[R_RHO_W]
    tr, tl, y0, y1 = rbf_torques(f0, f1, dvd, dwd, ev, ew, rv, rw, k0, k1, b00, b01, b10,
                                 b11)
    if (adapt and s[R_GAIN_ON] != 0.0 and abs(ev) < s[R_GATE_V]
            and abs(ew) < s[R_GATE_W]):
        lo, hi = s[R_LO], s[R_HI]
        s[R_RHO_V] = gain_gradient_step(rv, s[R_GV] * dt_s, ev, y0, lo, hi)
        s[R_RHO_W] = gain_gradient_step(rw, s[R_GW] * dt_s, ew, y1, lo, hi)
    return tr, tl


class RbfTorqueController:
    """Adaptive torque law; ``weights`` (n_units x 2, W of eq. 12) is the learnt state.

    The step is the lean hot path of the control loop: :func:`rbf_update`, plain floats,
    one pass over the units, no numpy call and no allocation but a few floats per step,
    compiled with numba when installed. The state (constants, W, rho_hat, |W|_F^2 and the
    identifier's) is in the flat container ``_s`` (the ``R_`` and ``G_`` positions and
    the units from ``U_0``, :mod:`~firmware_py.control.layout`): its own
    container or the control stack's (:meth:`bind`), so that the stack's whole step is one
    compiled call. ``weights`` gives W as a numpy array, a fresh read-only copy on each
    access (so it is always in sync, and an in-place write to it fails loudly instead of
    being lost): change W with :meth:`load_weights` or :meth:`reset_weights`. ``phi``
    holds phi(X) of the last :meth:`features` call.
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
        self.phi = np.zeros(n)
        self._n = n
        self._gain_on = bool(cfg.gain_adapt)
        #: The least-squares identifier of rho (``gain_law: identifier``), else None.
        self.identifier: GainIdentifier | None = None
        if self._gain_on and cfg.gain_law == "identifier":
            self.identifier = GainIdentifier(
                cfg.gain_id_tau_s, cfg.gain_id_forget_s,
                (cfg.gain_id_excitation_v_m_s2, cfg.gain_id_excitation_w_rad_s2),
                (cfg.gain_min, cfg.gain_max), (float(bu[0, 0]), float(bu[1, 0])),
                nominal.torque_limit_nm)
        #: The end of the law's state in its container.
        self.size = U_0 + 4 * n
        self._s: Any = jit.buffer_for(rbf_update, self.size)
        s = self._s
        # Constants of the step as floats: the centres (c_i1, c_i2), 1/s_j, K, Bu^-1.
        self._units = tuple((float(c[0]), float(c[1])) for c in self.centres)
        self._iv, self._iw = float(self.inv_widths[0]), float(self.inv_widths[1])
        s[R_IV], s[R_IW] = self._iv, self._iw
        s[R_K0], s[R_K1] = float(self.k[0]), float(self.k[1])
        bi = self.bu_inv
        s[R_B00], s[R_B01] = float(bi[0, 0]), float(bi[0, 1])
        s[R_B10], s[R_B11] = float(bi[1, 0]), float(bi[1, 1])
        s[R_GAIN] = (1.0 if cfg.paper_sign else -1.0) * float(cfg.learning_rate)
        s[R_DECAY] = float(cfg.learning_rate * cfg.sigma)
        s[R_BOUND] = float(cfg.weight_bound)
        s[R_GAIN_ON] = 1.0 if self._gain_on else 0.0
        s[R_GV], s[R_GW] = float(cfg.gain_rate_v), float(cfg.gain_rate_w)
        self._rho_lo, self._rho_hi = float(cfg.gain_min), float(cfg.gain_max)
        s[R_LO], s[R_HI] = self._rho_lo, self._rho_hi
        s[R_GATE_V] = float(cfg.gain_gate_v_m_s) or math.inf
        s[R_GATE_W] = float(cfg.gain_gate_w_rad_s) or math.inf
        s[R_ID_GATE_V] = float(cfg.gain_id_gate_v_m_s) or math.inf
        s[R_ID_GATE_W] = float(cfg.gain_id_gate_w_rad_s) or math.inf
        s[R_N_UNITS] = float(n)
        s[R_ID] = 1.0 if self.identifier is not None else 0.0
        for i, (cv, cw) in enumerate(self._units):
            s[U_0 + 4 * i], s[U_0 + 4 * i + 1] = cv, cw
        if self.identifier is not None:
            self.identifier.bind(s)
        self._fill(float(cfg.initial_weight))
        #: rho_hat = (rho_v, rho_w), the input-gain estimate: effective mass and yaw inertia
        #: over the nominal robot's (1, 1 = the nominal robot; beyond the paper).
        self.rho_v = self.rho_w = 1.0
        self.update_count = 0

    def bind(self, s: Any) -> None:
        """Move the state (the identifier's with it) into ``s``, a container of the same
        kind (at the same positions): the control stack's, for its one-call step. The
        units are the container's last block (:func:`rbf_update` runs them from U_0 to its
        end), so ``s`` must end where they do."""
        if len(s) != self.size:
            raise ValueError(f"the RBF law's units run to the container's end: it must be "
                             f"{self.size} floats long, not {len(s)}")
        s[R_IV:self.size] = self._s[R_IV:self.size]
        self._s = s
        if self.identifier is not None:
            self.identifier.bind(s)

    def _fill(self, w0: float) -> None:
        """Every weight = ``w0``, and |W|_F^2 from them."""
        s, j = self._s, U_0
        for _ in range(self._n):
            s[j + 2] = s[j + 3] = w0
            j += 4
        s[R_N2] = self._norm2()

    def _row(self, i: int) -> tuple[float, float]:
        j = U_0 + 4 * i
        return float(self._s[j + 2]), float(self._s[j + 3])

    rho_v = Slot(R_RHO_V, "rho_hat_v: the effective mass over the nominal robot's "
                          "(1 = nominal).")
    rho_w = Slot(R_RHO_W, "rho_hat_w: the effective yaw inertia over the nominal robot's "
                          "(1 = nominal).")
    update_count = Slot(R_COUNT, "How many updates of W (eq. 22) the weights have had.",
                        cast=int)

    @property
    def weights(self) -> np.ndarray:
        """W (n_units x 2), a read-only copy of the current weights."""
        a = np.array([self._row(i) for i in range(self._n)], dtype=float).reshape(self._n, 2)
        a.setflags(write=False)
        return a

    def reset_weights(self) -> None:
        self._fill(float(self.cfg.initial_weight))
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
        shape = (self._n, self.N_OUT)
        if w.shape != shape:
            raise ValueError(f"weights shape {w.shape} does not fit {shape}")
        s, j = self._s, U_0
        for w0, w1 in np.asarray(w, dtype=float).tolist():
            s[j + 2], s[j + 3] = w0, w1
            j += 4
        s[R_N2] = self._norm2()
        self.update_count = update_count

    def features(self, v: float, w: float) -> np.ndarray:
        """phi(X) of Sec. V.A into ``self.phi`` (and returned): for X = (v m/s, w rad/s),
        phi_i = exp(-((v - c_i1)^2/s_1^2 + (w - c_i2)^2/s_2^2) / 2)."""
        iv, iw, ex, phi = self._iv, self._iw, math.exp, self.phi
        exponent = python_of(rbf_exponent)
        for i, (cv, cw) in enumerate(self._units):
            phi[i] = ex(exponent(v, w, cv, cw, iv, iw))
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
        the gate, after the torque. The kernel :func:`rbf_update`."""
        return rbf_update(self._s, v, w, vd, wd, dvd, dwd, dt_s, adapt)

    @property
    def weight_norm(self) -> float:
        """|W|_F, the Frobenius norm of the weights (kept by every change of W)."""
        return math.sqrt(self._s[R_N2])

    def _norm2(self) -> float:
        """|W|_F^2 from the rows, summed row by row (as the update's pass does)."""
        n2 = 0.0
        for i in range(self._n):
            w0, w1 = self._row(i)
            n2 += w0 * w0 + w1 * w1
        return n2


#: The law's registry entry (:mod:`firmware_py.control.registry`).
LAW = LawEntry("rbf", RbfConfig, lambda s, c: RbfTorqueController(s, c.nominal), lanes=True)
