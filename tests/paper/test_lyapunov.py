"""Experiment 6: the Lyapunov function of eq. (16) on an ideal-approximation plant.

The plant is exactly the paper's assumption (Section V.B): X' = W*^T phi(X) + Bu U, with a
fixed, seeded ideal weight W* (6 x 2), the controller's own features phi and the nominal
Bu. The desired velocity X_d(t) is a smooth sinusoid whose exact derivative is given to the
controller. With e = X_d - X, W~ = W* - W_hat and F = learning_rate I,

    V = e^T e / 2 + tr(W~^T W~) / (2 learning_rate)

and, in continuous time with the corrected law W_hat' = -F phi e^T, V' = -e^T K e <= 0.

What the discrete loop (torque held for dt, W updated once per step, plant by RK4) adds.
Expanding one step: V_{k+1} - V_k = -dt e_k^T K e_k + |De_k|^2/2 + F dt^2 |phi_k|^2|e_k|^2/2
+ O(dt^2 |e_k|): the sampled error moves by De_k = O(dt) within a step while the update
uses e_k. So V may rise, by O(dt^2) per step, where e_k is near zero. The tests
check (1) each step against an a priori second-order bound, (2) that the measured terms
|De|^2/2 + ... account for the residual V_{k+1} - V_k + dt e_k^T K e_k and so for the whole
decrease of V, (3) that the residual is second order (halving dt quarters it), (4) that V
falls overall and e converges, and (5) that the paper's printed sign makes V blow up.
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
SEED = 7


def _xd(t: float) -> tuple[float, float, float, float]:
    """(v_d, w_d, v_d', w_d'): smooth, inside the span of the RBF centres."""
    return (0.15 + 0.1 * math.sin(0.5 * t), 0.6 * math.sin(0.3 * t + 0.4),
            0.05 * math.cos(0.5 * t), 0.18 * math.cos(0.3 * t + 0.4))


class Run:
    """One closed-loop run; arrays indexed by step k (time k dt)."""

    def __init__(self, paper_sign: bool, t_end: float, dt: float, stop_above: float = math.inf
                 ) -> None:
        # eq. (20) as is: no leak, no bound, the nominal Bu (the paper's law)
        cfg = RbfConfig(paper_sign=paper_sign, sigma=0.0, weight_bound=0.0, gain_adapt=False)
        ctrl = RbfTorqueController(cfg, NOMINAL)
        w_star = np.random.default_rng(SEED).normal(0.0, 0.5, size=(cfg.n_units, 2))
        self.w_star = w_star
        lr = cfg.learning_rate
        k_gain = np.array(cfg.gain_k)

        def f(v: float, w: float, u: np.ndarray) -> np.ndarray:
            return ctrl.features(v, w) @ w_star + BU @ u  # W*^T phi(X) + Bu U

        n = int(round(t_end / dt))
        self.V = np.full(n + 1, np.nan)
        self.eKe = np.full(n + 1, np.nan)
        self.e_norm = np.full(n + 1, np.nan)
        self.phi2 = np.full(n + 1, np.nan)
        self.e = np.full((n + 1, 2), np.nan)
        x = np.zeros(2)
        self.steps = 0
        for k in range(n + 1):
            vd, wd, dvd, dwd = _xd(k * dt)
            e = np.array([vd, wd]) - x
            w_tilde = w_star - ctrl.weights
            self.V[k] = 0.5 * float(e @ e) + 0.5 * float(np.sum(w_tilde * w_tilde)) / lr
            self.eKe[k] = float(e @ (k_gain * e))
            self.e_norm[k] = float(np.hypot(*e))
            self.e[k] = e
            self.phi2[k] = float(np.sum(ctrl.features(x[0], x[1]) ** 2))
            self.steps = k
            if k == n or not math.isfinite(self.V[k]) or self.V[k] > stop_above:
                break
            u = np.array(ctrl.update(float(x[0]), float(x[1]), vd, wd, dvd, dwd, dt))
            x = rk4_held(f, x, u, dt)  # the torque held over the control period
        self.dt = dt
        self.lr = lr
        self.final_weights = ctrl.weights.copy()


@pytest.fixture(scope="module")
def corrected() -> Run:
    return Run(paper_sign=False, t_end=20.0, dt=1e-3)


def test_ideal_plant_is_nontrivial(corrected: Run) -> None:
    """The unknown f = W*^T phi is large against the control authority used: the learning
    has something to do (|W*^T phi| of order 1 m/s^2 vs. |X_d'| <= 0.19)."""
    ctrl = RbfTorqueController(RbfConfig(sigma=0.0, weight_bound=0.0, gain_adapt=False),
                               NOMINAL)
    f0 = ctrl.features(0.0, 0.0) @ corrected.w_star
    assert float(np.hypot(*f0)) > 0.3
    assert corrected.V[0] > 0.04
    # the weights' share of V0 is comparable to the error's share
    e0 = corrected.e_norm[0]
    assert 0.5 * e0 * e0 < corrected.V[0] < 4 * 0.5 * e0 * e0


def _second_order_terms(r: Run) -> np.ndarray:
    """|De_k|^2/2 + F dt^2 |phi_k|^2 |e_k|^2/2 per step (see the module doc)."""
    de = np.diff(r.e, axis=0)
    return (0.5 * np.sum(de * de, axis=1)
            + 0.5 * r.lr * r.dt**2 * r.phi2[:-1] * r.e_norm[:-1] ** 2)


def test_v_never_rises_beyond_the_discretisation_bound(corrected: Run) -> None:
    r = corrected
    dt = r.dt
    d_v = np.diff(r.V)
    # A priori size of the second-order terms: e' = -W~^T phi - K e with |W~|_F <= sqrt(2 F V0)
    # as long as V <= V0 (checked below), |phi| and |e| at most their largest sampled values.
    w_tilde_max = math.sqrt(2.0 * r.lr * r.V[0])
    phi_max = math.sqrt(float(np.max(r.phi2)))
    e_max = float(np.max(r.e_norm))
    edot_max = w_tilde_max * phi_max + 1.5 * e_max
    bound = dt * dt * (0.5 * edot_max**2 + 0.5 * r.lr * phi_max**2 * e_max**2)
    # per step: the continuous decrease plus the second-order terms, never more
    assert np.all(d_v <= -dt * r.eKe[:-1] + bound)
    # so V never rises by more than the bound in a step (about 2e-4 V0 here) ...
    assert float(np.max(d_v)) < bound
    assert bound < 1e-3 * r.V[0]
    # ... and the rises do not accumulate: V never exceeds V0, and all rises over 20 s
    # together stay below the summed second-order terms (an O(dt) total, dt int |e'|^2/2)
    assert float(np.max(r.V)) == r.V[0]
    rises = float(np.sum(np.clip(d_v, 0.0, None)))
    assert rises < float(np.sum(_second_order_terms(r)))
    assert rises < 5e-3 * r.V[0]


def test_discrete_energy_balance(corrected: Run) -> None:
    """Each step, V_{k+1} - V_k = -dt e^T K e + |De|^2/2 + F dt^2 |phi|^2|e|^2/2 up to the
    O(dt^2 |e|) remainder; summed over 20 s this accounts for the whole decrease of V."""
    r = corrected
    res = np.diff(r.V) + r.dt * r.eKe[:-1]
    pred = _second_order_terms(r)
    assert float(np.max(np.abs(res - pred))) < 0.1 * float(np.max(np.abs(res)))
    drop = r.V[0] - r.V[-1]
    dissipated = float(np.sum(r.eKe[:-1])) * r.dt
    assert drop == pytest.approx(dissipated - float(np.sum(pred)), rel=1e-3)
    # without the second-order terms it would be off by ~4 %: the check can tell
    assert abs(drop - dissipated) > 0.02 * drop


def test_v_decreases_overall_and_the_error_converges(corrected: Run) -> None:
    r = corrected
    assert r.steps == 20000
    assert np.all(np.isfinite(r.V))
    assert r.V[-1] < 0.6 * r.V[0]  # 0.48 V0 here: W~ keeps its unexcited part
    assert r.V[-1] < r.V[5000] < r.V[0]
    # the tracking error itself is driven to ~1e-3 (from 0.28)
    assert r.e_norm[0] > 0.25
    assert float(np.max(r.e_norm[-5000:])) < 0.01


def test_the_residual_is_second_order_in_dt() -> None:
    """V_{k+1} - V_k + dt e_k^T K e_k is the discretisation error of V' = -e^T K e: its
    largest value over the first 3 s drops fourfold when dt is halved (first order would be
    twofold: an update law that did not cancel the cross term would show that)."""
    res = []
    for dt in (2e-3, 1e-3):
        r = Run(paper_sign=False, t_end=3.0, dt=dt)
        res.append(float(np.max(np.abs(np.diff(r.V) + dt * r.eKe[:-1]))))
    assert res[0] / res[1] == pytest.approx(4.0, rel=0.1)
    assert res[1] < 5.0 * 1e-3**2  # ~2.5 dt^2


def test_paper_sign_makes_v_grow() -> None:
    """The printed eq. (20)/(22), W <- W + F phi e^T dt: V' = -e^T K e + 2 e^T W~^T phi is
    no longer sign-definite and V grows by orders of magnitude (here past 100 V0 within
    the 20 s, where the corrected law halves it)."""
    v0 = Run(paper_sign=False, t_end=0.0, dt=1e-3).V[0]  # the same start, the same V0
    r = Run(paper_sign=True, t_end=20.0, dt=1e-3, stop_above=100.0 * v0)
    v = r.V[: r.steps + 1]
    assert v[0] == pytest.approx(v0, rel=1e-15)
    assert not np.isfinite(v[-1]) or v[-1] > 100.0 * v0
    assert r.steps < 20000  # stopped early: it got there before the end of the run
    first_10x = int(np.argmax(v > 10.0 * v0))
    assert 0 < first_10x * r.dt < 2.0  # within 0.2 s here
    # the states are driven away, not towards X_d: the error grows well past its start
    assert float(np.nanmax(r.e_norm)) > 3.0 * r.e_norm[0]
    # and the weights run away from W*
    assert float(np.linalg.norm(r.final_weights)) > 5.0 * float(np.linalg.norm(r.w_star))
