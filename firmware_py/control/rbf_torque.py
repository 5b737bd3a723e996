"""The RBF-network adaptive torque controller of the paper, eq. (12)-(22), corrected.

State X = [v, w], desired X_d = [v_d, w_d] from the kinematic controller, e = X_d - X.

    phi_i(X) = exp(-sum_j ((X_j - c_ij) / s_j)^2 / 2)        Gaussian units (Sec. V.A)
    U = Bu^-1 (-W^T phi(X) + X_d' + K e)                     eq. (12) with f^ = W^T phi
    W' = -F phi e^T                                          eq. (20), sign corrected
    W <- W - F dt phi e^T                                    eq. (22), with the time step

Only Bu, from the *nominal* robot parameters, is known (g(X) of eq. 11); f(X) is learnt.
The printed sign (+F phi e^T) makes V of eq. (16) grow (PAPER_NOTES.md); it stays
selectable as ``paper_sign`` for the Lyapunov test. Options beyond the paper:
sigma-modification W' = -F (phi e^T + sigma W), and projection of W onto |W|_F <= bound.

The step is allocation-light: all arrays are preallocated and updated in place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_py.core.config import ConfigError, rng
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
    sigma: float = field(default=0.0, metadata=rng(0.0, 1e3))
    #: Projection bound on the Frobenius norm of W; 0 turns projection off.
    weight_bound: float = field(default=0.0, metadata=rng(0.0, 1e6))
    #: Use the paper's printed update sign (+F phi e^T): unstable, for demonstrations.
    paper_sign: bool = False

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
    """Adaptive torque law; ``weights`` (n_units x 2) is the learnt state."""

    N_IN = 2
    N_OUT = 2

    def __init__(self, cfg: RbfConfig, nominal: RobotParams) -> None:
        self.cfg = cfg
        self.centres = np.array(cfg.centres, dtype=float)
        self.inv_widths = 1.0 / np.array(cfg.widths, dtype=float)
        bu = np.array(nominal.bu, dtype=float)
        self.bu_inv = np.linalg.inv(bu)
        self.k = np.array(cfg.gain_k, dtype=float)
        self.weights = np.full((cfg.n_units, self.N_OUT), cfg.initial_weight, dtype=float)
        self.update_count = 0
        self._sign = 1.0 if cfg.paper_sign else -1.0
        # Preallocated work arrays.
        self.phi = np.zeros(cfg.n_units)
        self._z = np.zeros((cfg.n_units, self.N_IN))
        self._x = np.zeros(self.N_IN)
        self._e = np.zeros(self.N_OUT)
        self._a = np.zeros(self.N_OUT)
        self._dw = np.zeros_like(self.weights)
        self.f_hat = np.zeros(self.N_OUT)

    def reset_weights(self) -> None:
        self.weights.fill(self.cfg.initial_weight)
        self.update_count = 0

    def load_weights(self, w: np.ndarray, update_count: int = 0) -> None:
        if w.shape != self.weights.shape:
            raise ValueError(f"weights shape {w.shape} does not fit {self.weights.shape}")
        self.weights[...] = w
        self.update_count = update_count

    def features(self, v: float, w: float) -> np.ndarray:
        """phi(X) into the preallocated ``self.phi``."""
        x, z, phi = self._x, self._z, self.phi
        x[0], x[1] = v, w
        np.subtract(x, self.centres, out=z)
        z *= self.inv_widths
        np.square(z, out=z)
        np.sum(z, axis=1, out=phi)
        phi *= -0.5
        np.exp(phi, out=phi)
        return phi

    def update(self, v: float, w: float, vd: float, wd: float, dvd: float, dwd: float,
               dt_s: float, adapt: bool = True) -> tuple[float, float]:
        """(tau_R, tau_L) in Nm for measured (v, w), desired (v_d, w_d) and X_d'."""
        phi = self.features(v, w)
        e, a, W = self._e, self._a, self.weights
        e[0], e[1] = vd - v, wd - w
        np.dot(phi, W, out=self.f_hat)  # f^ = W^T phi
        # a = -f^ + X_d' + K e
        a[0] = -self.f_hat[0] + dvd + self.k[0] * e[0]
        a[1] = -self.f_hat[1] + dwd + self.k[1] * e[1]
        bi = self.bu_inv
        tau_r = bi[0, 0] * a[0] + bi[0, 1] * a[1]
        tau_l = bi[1, 0] * a[0] + bi[1, 1] * a[1]
        if adapt:
            self._adapt(phi, e, dt_s)
        return tau_r, tau_l

    def _adapt(self, phi: np.ndarray, e: np.ndarray, dt_s: float) -> None:
        """W <- W + sign F dt (phi e^T) - F dt sigma W, then the optional projection."""
        cfg, W, dw = self.cfg, self.weights, self._dw
        np.outer(phi, e, out=dw)
        dw *= self._sign * cfg.learning_rate * dt_s
        if cfg.sigma > 0.0:
            W *= 1.0 - cfg.learning_rate * cfg.sigma * dt_s
        W += dw
        if cfg.weight_bound > 0.0:
            n = math.sqrt(float(np.vdot(W, W)))
            if n > cfg.weight_bound:
                W *= cfg.weight_bound / n
        self.update_count += 1

    @property
    def weight_norm(self) -> float:
        return math.sqrt(float(np.vdot(self.weights, self.weights)))
