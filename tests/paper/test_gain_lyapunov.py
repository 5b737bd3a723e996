"""The convergence argument of the learnt input gain (docs/paper.md, "Learning the input
gain"): the least-squares identifier's Lyapunov function, and the tracking loop it feeds.

Ideal plants HEAVIER than the controller believes (rho = (1.6, 1.5), the true effective
mass and yaw inertia over the nominal ones), integrated exactly (RK4, torque held):

- identifier plant: X_j' = beta_j (Bu U)_j + theta*_j^T psi_j(X) with beta = 1/rho and
  psi_v = (v, w^2, 1, tanh(v/.)), psi_w = (w, v w, 1, tanh(w/.)): the identifier's own
  model, so its prediction error is the parameter error alone. The plant is the nominal
  robot (beta = 1) for the first T_CHANGE s, then the heavier one: the payload. With
  theta~ = theta_hat - theta*, R the information matrix, z = theta0 - theta* and
  S = R theta~ - RIDGE z (the part of the error the data, not the prior, hold):

      R_k theta~_k = lambda R_{k-1} theta~_{k-1} + (1 - lambda) RIDGE z   (each block)
      V_id = S^T R^-1 S,   V_id[k] <= lambda V_id[k-1]                  (R_k >= lambda R_{k-1})

  so after the change V_id falls at least as exp(-t/T), and faster by the squared
  prediction errors; the estimate's remaining error is the prior's, RIDGE R^-1 z.
  A flipped update or a held estimate breaks it: V_id grows with the information.
- tracking plant: X' = diag(1/rho) Bu U (f = 0, so W* = 0 and the identifier's model is
  exact): with V = sum_j rho_j (e_j^2/2 + |W_:j|^2/(2F)), along the law
  V' = -e^T K e - sum_j e_j rho~_j y_j, y = X_d' - W^T phi: the cascade. Once rho_hat = rho
  the cross term is gone and V' = -e^T K e.

The law of the argument itself: no gate, no leak, no weight bound.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from python_kernels import use_python_kernels
from rk4_held import rk4_held

from firmware_py.control import gain_identifier as gi
from firmware_py.control import layout
from firmware_py.control.rbf_torque import RbfConfig, RbfTorqueController
from firmware_py.core.robot import RobotParams

pytestmark = pytest.mark.timeout(120)

NOMINAL = RobotParams()
BU = np.array(NOMINAL.bu)
RHO = np.array([1.6, 1.5])
#: theta* per channel: (friction, offset, constant, Coulomb, beta = 1/rho)
THETA_V = np.array([-0.25, 0.06, 0.01, -0.02, 1.0 / RHO[0]])
THETA_W = np.array([-0.5, -3.0, 0.02, -0.05, 1.0 / RHO[1]])
THETA0 = np.array([0.0, 0.0, 0.0, 0.0, 1.0])


def _xd(t: float) -> tuple[float, float, float, float]:
    """(v_d, w_d, v_d', w_d'): smooth, inside the span of the RBF centres, w_d changing
    sign, with enough acceleration to excite the gain."""
    return (0.15 + 0.1 * math.sin(0.5 * t), 0.6 * math.sin(0.7 * t + 0.4),
            0.05 * math.cos(0.5 * t), 0.42 * math.cos(0.7 * t + 0.4))


def _unpack(packed: list[float]) -> np.ndarray:
    n = gi.N_PARAMS
    return np.array([[packed[gi._TRI[i][j]] for j in range(n)] for i in range(n)])


def _cfg(gain_adapt: bool = True) -> RbfConfig:
    return RbfConfig(sigma=0.0, weight_bound=0.0, gain_adapt=gain_adapt,
                     gain_law="identifier", gain_id_gate_v_m_s=0.0, gain_id_gate_w_rad_s=0.0)


T_CHANGE = 5.0
#: The filters (tau = 0.5 s) hold data of the old plant for a few tau after the change:
#: V_id is checked from here on.
T_CHECK = T_CHANGE + 2.0


class IdRun:
    """The identifier plant; per block after the change: (V_id, lambda) of each channel."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, t_end: float = 30.0,
                 dt: float = 1e-3, mode: str = "ls") -> None:
        use_python_kernels(monkeypatch)  # so that the wrapped channel_tick is what runs
        ctrl = RbfTorqueController(_cfg(), NOMINAL)
        ident = ctrl.identifier
        assert ident is not None
        self.blocks: dict[str, list[tuple[float, float]]] = {"v": [], "w": []}
        orig = gi.channel_tick
        truth = {layout.G_R_V: ("v", THETA_V), layout.G_R_W: ("w", THETA_W)}
        clock = [0.0]
        npar = gi.N_PARAMS

        def tick(s: Any, r0: int, th: int, info: int, *args: float) -> None:
            before = s[th:th + npar]  # R at r0 and theta_hat at th of this channel, in s
            orig(s, r0, th, info, *args)
            if mode == "flipped":  # the correction with the wrong sign
                for i in range(npar):
                    s[th + i] = before[i] - (s[th + i] - before[i])
            elif mode == "held":  # no update of the estimate at all
                for i in range(npar):
                    s[th + i] = before[i]
            if clock[0] < T_CHECK:  # the filtered data may still mix both plants
                return
            name, star = truth[r0]
            r = _unpack(s[r0:r0 + npar * (npar + 1) // 2])
            s_data = r @ (np.array(s[th:th + npar]) - star) - gi.RIDGE * (THETA0 - star)
            self.blocks[name].append((float(s_data @ np.linalg.solve(r, s_data)), args[-1]))

        monkeypatch.setattr(gi, "channel_tick", tick)
        before_v, before_w = THETA_V.copy(), THETA_W.copy()
        before_v[4] = before_w[4] = 1.0  # the nominal robot

        def plant(th_v: np.ndarray, th_w: np.ndarray) -> Any:
            def f(v: float, w: float, u: np.ndarray) -> np.ndarray:
                bu = BU @ u
                psi_v = np.array([v, w * w, 1.0, math.tanh(v / gi.COULOMB_V_M_S)])
                psi_w = np.array([w, v * w, 1.0, math.tanh(w / gi.COULOMB_W_RAD_S)])
                return np.array([th_v[4] * bu[0] + th_v[:4] @ psi_v,
                                 th_w[4] * bu[1] + th_w[:4] @ psi_w])
            return f

        f0, f1 = plant(before_v, before_w), plant(THETA_V, THETA_W)
        n = int(round(t_end / dt))
        x = np.zeros(2)
        self.rho_hat = np.empty((n, 2))
        for k in range(n):
            clock[0] = k * dt
            vd, wd, dvd, dwd = _xd(k * dt)
            u = np.array(ctrl.update(float(x[0]), float(x[1]), vd, wd, dvd, dwd, dt))
            self.rho_hat[k] = ctrl.gain_estimate
            x = rk4_held(f0 if k * dt < T_CHANGE else f1, x, u, dt)
        self.dt = dt
        monkeypatch.undo()

    def v_id(self, ch: str) -> np.ndarray:
        return np.array([b[0] for b in self.blocks[ch]])

    def lam(self, ch: str) -> np.ndarray:
        return np.array([b[1] for b in self.blocks[ch]])


@pytest.fixture(scope="module")
def learnt() -> IdRun:
    mp = pytest.MonkeyPatch()
    try:
        return IdRun(mp)
    finally:
        mp.undo()


def test_v_id_falls_at_least_by_the_forgetting_factor(learnt: IdRun) -> None:
    for ch in ("v", "w"):
        v, lam = learnt.v_id(ch), learnt.lam(ch)
        assert len(v) > 1000, ch  # a block every 20 ms for 23 s
        # V_id[k] <= lambda V_id[k-1], up to the trapezoid of psi and round-off
        assert float(np.max((v[1:] - lam[1:] * v[:-1]) / v[:-1])) <= 1e-6, ch
        # at least exp(-23 s / T) = 0.01 (T = 5 s), in fact 3e-5 to 1e-3
        assert v[-1] < 1e-2 * v[0], ch


def test_the_estimate_follows_the_change_to_the_truth(learnt: IdRun) -> None:
    """Exact before the change; after it, the old data's share of R fades as exp(-t/T)
    (the start's transient, the most informative data, fades last): within 5 % from 10 s
    after the change (4.1 % measured), 1.2 % at 25 s."""
    k0 = int(T_CHANGE / learnt.dt)
    assert np.allclose(learnt.rho_hat[k0 - 1], 1.0, rtol=1e-6)  # the nominal robot
    err = np.abs(learnt.rho_hat - RHO) / RHO
    assert float(np.max(err[int((T_CHANGE + 10.0) / learnt.dt):])) < 0.05
    assert float(np.max(err[-1])) < 0.015


def test_the_wrong_sign_makes_v_id_grow(monkeypatch: pytest.MonkeyPatch,
                                        learnt: IdRun) -> None:
    """theta_hat <- theta_hat - R^-1 g: R theta~ no longer shrinks by lambda per block;
    V_id rises far above its value after the change and rho_hat ends away from rho."""
    r = IdRun(monkeypatch, t_end=12.0, mode="flipped")
    for ch in ("v", "w"):
        v = r.v_id(ch)
        assert float(np.max(v)) > 1e3 * v[0], ch
    assert float(np.max(np.abs(r.rho_hat[-1] - RHO) / RHO)) > 0.1


def test_a_held_estimate_makes_v_id_grow(monkeypatch: pytest.MonkeyPatch) -> None:
    """No update: theta~ stays theta0 - theta*, so V_id grows with the information while
    rho_hat stays 1."""
    r = IdRun(monkeypatch, t_end=12.0, mode="held")
    for ch in ("v", "w"):
        v = r.v_id(ch)
        assert float(np.max(v[1:] - r.lam(ch)[1:] * v[:-1])) > 1e-3 * v[0], ch
    assert np.all(r.rho_hat == 1.0)


class TrackRun:
    """The tracking plant X' = diag(1/rho) Bu U; per step V, e^T K e and the cross term
    sum_j e_j rho~_j y_j."""

    def __init__(self, t_end: float = 10.0, dt: float = 1e-3, gain_adapt: bool = True
                 ) -> None:
        cfg = _cfg(gain_adapt)
        ctrl = RbfTorqueController(cfg, NOMINAL)
        lr, k_gain = cfg.learning_rate, np.array(cfg.gain_k)
        bu_true = BU / RHO[:, None]

        def f(v: float, w: float, u: np.ndarray) -> np.ndarray:
            return bu_true @ u

        n = int(round(t_end / dt))
        self.V = np.empty(n + 1)
        self.eKe = np.empty(n + 1)
        self.cross = np.zeros(n + 1)
        x = np.zeros(2)
        for k in range(n + 1):
            vd, wd, dvd, dwd = _xd(k * dt)
            e = np.array([vd, wd]) - x
            w_now = ctrl.weights
            self.V[k] = 0.5 * float(RHO @ (e * e)) + 0.5 * float(
                RHO @ np.sum(w_now * w_now, axis=0)) / lr
            self.eKe[k] = float(e @ (k_gain * e))
            if k == n:
                break
            y = np.array([dvd, dwd]) - ctrl.features(float(x[0]), float(x[1])) @ w_now
            u = np.array(ctrl.update(float(x[0]), float(x[1]), vd, wd, dvd, dwd, dt))
            rho_t = np.array(ctrl.gain_estimate) - RHO  # the rho_hat this step used
            self.cross[k] = float(np.sum(e * rho_t * y))
            x = rk4_held(f, x, u, dt)
        self.dt = dt


def test_the_tracking_v_obeys_the_cascade() -> None:
    """V[k+1] - V[k] = -dt (e^T K e + sum e rho~ y) up to O(dt^2) at every step, and once
    the identifier has converged the cross term is gone: V falls by e^T K e."""
    r = TrackRun()
    d_v = np.diff(r.V)
    excess = d_v + r.dt * r.eKe[:-1]
    # the identity up to the second-order terms of the discrete loop (F dt^2 |phi e|^2 ...)
    residual = float(np.max(np.abs(excess + r.dt * r.cross[:-1])))
    assert residual < 1e-4 * r.V[0]
    assert r.dt * float(np.max(np.abs(r.cross))) > 20.0 * residual  # the term is seen
    late = slice(int(2.0 / r.dt), None)  # rho_hat = rho to 1e-3 from here
    assert float(np.max(np.abs(r.cross[late]))) < 1e-3 * float(np.max(np.abs(r.cross)))
    assert float(np.max(excess[late])) < 1e-6 * r.V[0]  # 3e-7 measured
    held = TrackRun(gain_adapt=False)  # rho_hat = 1 on the heavier plant: V rises
    assert float(np.max(np.diff(held.V)[late] + held.dt * held.eKe[:-1][late])) > 3e-5 * r.V[0]
