"""The Lyapunov function of the learnt input gain (docs/paper.md, "Learning the input gain").

Ideal-approximation plant, as in ``test_lyapunov.py``, but HEAVIER than the controller
believes: X' = W*^T phi(X) + diag(1/rho) Bu U, with rho = (1.6, 1.5) the true effective
mass and yaw inertia over the nominal ones (Bu of a robot with more mass and inertia is
the nominal Bu with its rows divided by rho, eq. 10). The law
U = Bu^-1 (diag(rho_hat) y + K e), y = X_d' - W^T phi, W' = -F phi e^T,
rho_hat' = Gamma e y gives, with W~ = W - W* and rho~ = rho_hat - rho,

    rho_j e_j' = -k_j e_j - rho~_j y_j + rho_j (W~^T phi)_j
    V = sum_j [rho_j e_j^2 / 2 + rho_j |W~_:j|^2 / (2 F) + rho~_j^2 / (2 gamma_j)]
    V' = -e^T K e <= 0.

The discrete loop adds O(dt^2) per step (see ``test_lyapunov.py``). The tests use rates
gamma = 5 (the defaults, 2000 and 200, make the rho~ term of V too small to see) with no
gate, no leak and no weight bound: the law of the argument itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from rk4_held import rk4_held

from firmware_py.control.rbf_torque import RbfConfig, RbfTorqueController
from firmware_py.core.robot import RobotParams

NOMINAL = RobotParams()
BU = np.array(NOMINAL.bu)
RHO = np.array([1.6, 1.5])
GAMMA = 5.0
SEED = 7


def _xd(t: float) -> tuple[float, float, float, float]:
    """(v_d, w_d, v_d', w_d'): smooth, inside the span of the RBF centres, and with enough
    acceleration to excite the gain estimate."""
    return (0.15 + 0.1 * math.sin(0.5 * t), 0.6 * math.sin(0.7 * t + 0.4),
            0.05 * math.cos(0.5 * t), 0.42 * math.cos(0.7 * t + 0.4))


class Run:
    """One closed-loop run; arrays indexed by step k (time k dt)."""

    def __init__(self, t_end: float, dt: float, gain_sign: float = 1.0,
                 gain_adapt: bool = True) -> None:
        cfg = RbfConfig(sigma=0.0, weight_bound=0.0, gain_adapt=gain_adapt,
                        gain_rate_v=GAMMA, gain_rate_w=GAMMA, gain_gate_v_m_s=0.0,
                        gain_gate_w_rad_s=0.0, gain_min=0.5, gain_max=3.0)
        ctrl = RbfTorqueController(cfg, NOMINAL)
        ctrl._gv *= gain_sign  # a broken estimator: the update with the wrong sign
        ctrl._gw *= gain_sign
        w_star = np.random.default_rng(SEED).normal(0.0, 0.5, size=(cfg.n_units, 2))
        lr = cfg.learning_rate
        k_gain = np.array(cfg.gain_k)
        bu_true = BU / RHO[:, None]

        def f(v: float, w: float, u: np.ndarray) -> np.ndarray:
            return ctrl.features(v, w) @ w_star + bu_true @ u

        n = int(round(t_end / dt))
        self.V = np.full(n + 1, np.nan)
        self.V_gain = np.full(n + 1, np.nan)
        self.eKe = np.full(n + 1, np.nan)
        self.e_norm = np.full(n + 1, np.nan)
        self.rho_hat = np.full((n + 1, 2), np.nan)
        x = np.zeros(2)
        for k in range(n + 1):
            vd, wd, dvd, dwd = _xd(k * dt)
            e = np.array([vd, wd]) - x
            w_tilde = ctrl.weights - w_star
            rho_t = np.array(ctrl.gain_estimate) - RHO
            v_gain = float(np.sum(rho_t * rho_t)) / (2.0 * GAMMA)
            self.V[k] = (0.5 * float(RHO @ (e * e))
                         + 0.5 * float(RHO @ np.sum(w_tilde * w_tilde, axis=0)) / lr + v_gain)
            self.V_gain[k] = v_gain
            self.eKe[k] = float(e @ (k_gain * e))
            self.e_norm[k] = float(np.hypot(*e))
            self.rho_hat[k] = ctrl.gain_estimate
            if k == n:
                break
            u = np.array(ctrl.update(float(x[0]), float(x[1]), vd, wd, dvd, dwd, dt))
            x = rk4_held(f, x, u, dt)  # the torque held over the control period
        self.dt = dt


@pytest.fixture(scope="module")
def learnt() -> Run:
    return Run(t_end=20.0, dt=1e-3)


def test_the_gain_term_is_a_real_share_of_v(learnt: Run) -> None:
    """rho~(0) = (-0.6, -0.5): the estimator's term is a tenth of V0 or more, so a law whose
    rho_hat update did not cancel the cross term would show in V."""
    assert learnt.V_gain[0] == pytest.approx((0.36 + 0.25) / (2 * GAMMA))
    assert learnt.V_gain[0] > 0.1 * learnt.V[0]


def test_v_with_the_gain_term_does_not_grow(learnt: Run) -> None:
    r = learnt
    d_v = np.diff(r.V)
    # each step: -dt e^T K e plus second-order terms (at most 2.8e-5 V0 here), never more;
    # without the estimator or with its sign flipped the excess is 70-200 times larger
    assert float(np.max(d_v + r.dt * r.eKe[:-1])) < 1e-4 * r.V[0]
    assert float(np.max(d_v)) < 1e-4 * r.V[0]
    assert float(np.max(r.V)) <= r.V[0] * (1.0 + 1e-9)
    assert r.V[-1] < r.V[10000] < r.V[0]
    # V falls by what e^T K e dissipates, less the second-order terms (6 % here)
    dissipated = float(np.sum(r.eKe[:-1])) * r.dt
    assert 0.9 * dissipated < r.V[0] - r.V[-1] <= dissipated


def test_the_error_converges_and_the_estimate_moves_towards_the_truth(learnt: Run) -> None:
    r = learnt
    assert float(np.max(r.e_norm[-5000:])) < 0.01
    err0 = float(np.abs(r.rho_hat[0] - RHO).sum())
    err_end = float(np.abs(r.rho_hat[-1] - RHO).sum())
    assert err_end < 0.9 * err0  # 1.10 -> 0.90 in 20 s at gamma = 5


def test_the_wrong_sign_makes_v_grow(learnt: Run) -> None:
    """rho_hat' = -Gamma e y: V' = -e^T K e - 2 e^T (rho~ y) is not sign-definite; V
    rises above V0 and rho_hat runs to the projection bound, away from rho."""
    r = Run(t_end=20.0, dt=1e-3, gain_sign=-1.0)
    assert float(np.max(r.V)) > 1.5 * learnt.V[0]
    assert float(np.abs(r.rho_hat[-1] - RHO).sum()) > float(np.abs(r.rho_hat[0] - RHO).sum())


def test_without_the_estimator_v_is_not_a_lyapunov_function(learnt: Run) -> None:
    """gain_adapt false (rho_hat = 1 on a heavier plant): the cross term stays and V, even
    with its constant gain term, rises somewhere by more than the discretisation."""
    r = Run(t_end=20.0, dt=1e-3, gain_adapt=False)
    assert np.all(r.rho_hat == 1.0)
    assert float(np.max(np.diff(r.V) + r.dt * r.eKe[:-1])) > 1e-4 * r.V[0]
