"""The least-squares identifier of the input gain (firmware_py.control.gain_identifier):
its pieces on synthetic data, the batch form against the single one, no allocation on the
hot path, and the config errors of its keys."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from alloc_probe import assert_no_per_cycle_allocation

from firmware_py.control import gain_identifier as gi
from firmware_py.control.rbf_torque import RbfConfig, RbfTorqueController
from firmware_py.core.config import CONFIG_DIR, ConfigError
from firmware_py.core.robot import RobotParams
from firmware_py.sim.scenario import load_sim_scenario

pytestmark = pytest.mark.timeout(60)

P = RobotParams()
BV, BW = P.bu[0][0], P.bu[1][0]
RHO = (1.8, 1.4)
#: the synthetic plant's f per channel: friction, offset, constant, Coulomb (per rho)
K_V = (-0.2, 0.05, 0.01, -0.02)
K_W = (-0.4, -2.5, -0.01, 0.03)


def _ident(**kw: Any) -> gi.GainIdentifier:
    args: dict[str, Any] = {"tau_s": 0.5, "forget_s": 5.0, "excitation": (0.004, 0.004),
                            "rho_bounds": (0.5, 3.0), "bu_nominal": (BV, BW),
                            "torque_limit_nm": 2.0}
    args.update(kw)
    return gi.GainIdentifier(**args)


def _accel(v: float, w: float, tr: float, tl: float, push: float = 0.0
           ) -> tuple[float, float]:
    uv, uw = BV * (tr + tl), BW * (tr - tl)
    av = (uv + K_V[0] * v + K_V[1] * w * w + K_V[2]
          + K_V[3] * math.tanh(v / gi.COULOMB_V_M_S) + push) / RHO[0]
    aw = (uw + K_W[0] * w + K_W[1] * v * w + K_W[2]
          + K_W[3] * math.tanh(w / gi.COULOMB_W_RAD_S)) / RHO[1]
    return av, aw


def _torques(t: float) -> tuple[float, float]:
    """Rich, smooth torques (Nm) that make v and w sweep both signs."""
    tv = 0.12 * math.sin(0.9 * t) + 0.05 * math.sin(2.3 * t + 1.0)
    tw = 0.03 * math.sin(1.3 * t + 0.3) + 0.015 * math.sin(3.1 * t)
    return tv + tw, tv - tw


def _drive(ident: gi.GainIdentifier, t_end: float = 20.0, dt: float = 1e-3,
           push_s: tuple[float, float] | None = None, gate_late_s: float = 0.005,
           gate_hold_s: float = 0.5) -> None:
    """The synthetic plant (RK4, torque held) through ``ident``; a push is a force pulse
    on v over ``push_s``, and the gate closes ``gate_late_s`` after it starts."""
    v, w = 0.05, 0.0
    for k in range(int(round(t_end / dt))):
        t = k * dt
        push = 0.0
        evidence = True
        if push_s is not None:
            if push_s[0] <= t < push_s[1]:
                push = 3.0
            evidence = not (push_s[0] + gate_late_s <= t < push_s[1] + gate_hold_s)
        ident.step(v, w, dt, evidence)
        tr, tl = _torques(t)
        ident.applied(tr, tl)
        h = dt / 2.0
        k1 = _accel(v, w, tr, tl, push)
        k2 = _accel(v + h * k1[0], w + h * k1[1], tr, tl, push)
        k3 = _accel(v + h * k2[0], w + h * k2[1], tr, tl, push)
        k4 = _accel(v + dt * k3[0], w + dt * k3[1], tr, tl, push)
        v += dt / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        w += dt / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])


def test_exact_data_give_the_true_gain_and_f() -> None:
    ident = _ident()
    _drive(ident)
    assert ident.rho_v == pytest.approx(RHO[0], rel=1e-6)
    assert ident.rho_w == pytest.approx(RHO[1], rel=1e-6)
    # the nuisance terms too, as k / rho (the model divides by rho)
    np.testing.assert_allclose(ident.ch_v.theta[:4], np.array(K_V) / RHO[0], atol=1e-5)
    np.testing.assert_allclose(ident.ch_w.theta[:4], np.array(K_W) / RHO[1], atol=1e-5)


def test_a_push_seen_late_by_the_gate_leaves_no_trace() -> None:
    """The gate closes 5 ms into the push: the filters restart and the pending block,
    which holds the push's onset, is dropped."""
    clean, pushed = _ident(), _ident()
    _drive(clean, push_s=(8.0, 8.05), gate_late_s=0.0)
    _drive(pushed, push_s=(8.0, 8.05), gate_late_s=0.005)
    assert pushed.rho_v == pytest.approx(RHO[0], rel=1e-5)
    assert pushed.rho_v == pytest.approx(clean.rho_v, rel=1e-6)
    # the same push let in (the gate never closes) biases the estimate
    open_gate = _ident()
    _drive(open_gate, push_s=(8.0, 8.05), gate_late_s=1e9)
    assert abs(open_gate.rho_v - RHO[0]) > 100 * abs(pushed.rho_v - RHO[0])


def test_without_excitation_the_estimate_holds() -> None:
    """Constant speeds and torques: beta cannot be told from the constant term; the
    information I_beta stays below excitation^2 T and rho_hat stays 1."""
    ident = _ident()
    rng = np.random.default_rng(3)
    for _ in range(20000):
        ident.step(0.2 + 1e-4 * rng.standard_normal(), 0.1, 1e-3, True)
        ident.applied(0.05, 0.04)
    assert ident.information[0] < 0.004 ** 2 * 5.0
    assert (ident.rho_v, ident.rho_w) == (1.0, 1.0)


def test_applied_saturates_as_the_guard() -> None:
    ident = _ident(torque_limit_nm=1.5)
    ident.applied(3.0, -0.5)
    assert ident._uv == pytest.approx(BV * 1.0) and ident._uw == pytest.approx(BW * 2.0)
    ident.applied(math.nan, 0.5)
    assert ident._uv == 0.0 and ident._uw == 0.0


def test_reset_forgets_everything() -> None:
    ident = _ident()
    _drive(ident, t_end=3.0)
    assert ident.rho_v != 1.0
    ident.reset()
    fresh = _ident()
    assert (ident.rho_v, ident.rho_w) == (1.0, 1.0)
    assert ident.ch_v.r == fresh.ch_v.r and ident.ch_v.theta == fresh.ch_v.theta


def test_the_gradient_law_stays_selectable() -> None:
    """``gain_law: gradient`` is rho' = gamma e y (docs/paper.md), one step."""
    cfg = RbfConfig(gain_adapt=True, gain_law="gradient", gain_gate_v_m_s=0.0,
                    gain_gate_w_rad_s=0.0)
    ctrl = RbfTorqueController(cfg, P)
    assert ctrl.identifier is None
    ctrl.update(0.2, 0.1, 0.21, 0.12, 0.3, -0.2, 1e-3)
    assert ctrl.rho_v == pytest.approx(1.0 + 2000.0 * 1e-3 * 0.01 * 0.3)
    assert ctrl.rho_w == pytest.approx(1.0 + 200.0 * 1e-3 * 0.02 * -0.2)
    assert RbfTorqueController(RbfConfig(gain_adapt=False), P).identifier is None
    assert RbfTorqueController(RbfConfig(), P).identifier is not None  # the default


# --- no allocation per step (as tests/unit/test_hot_path_allocations.py) ------------------

def test_the_law_with_the_identifier_allocates_nothing() -> None:
    ctrl = RbfTorqueController(RbfConfig(gain_adapt=True), P)
    state = [0.0]

    def step() -> None:
        state[0] += 1e-3
        s = math.sin(5.0 * state[0])
        ctrl.update(0.2 + 0.01 * s, 0.1 + 0.05 * s, 0.21, 0.12, 0.01 * s, 0.05, 1e-3)

    for _ in range(5000):  # until rho_hat is taken (its floats then change every block)
        step()
    assert ctrl.gain_estimate != (1.0, 1.0)
    # 100 blocks in 2000 steps: the solve runs too. Nothing held grows with the steps: a
    # few floats of jitter (the float free list) at most, where one float per step would
    # be 430 kB
    assert_no_per_cycle_allocation(step, jitter_b=3 * 24)


# --- config errors of the new keys ---------------------------------------------------------

CONTROLLER = CONFIG_DIR / "controller" / "default.yaml"
SCENARIO = CONFIG_DIR / "scenario" / "lemniscate.yaml"


@pytest.mark.parametrize(("key", "value", "fragment"), [
    ("gain_law", "kalman", "'kalman'"),
    ("gain_id_tau_s", 0.0, "allowed (0.0, 100.0]"),
    ("gain_id_tau_s", "slow", "must be a number"),
    ("gain_id_forget_s", 0.0, "allowed (0.0, 1000000.0]"),
    ("gain_id_excitation_v_m_s2", -0.1, "allowed [0.0, 100.0]"),
    ("gain_id_excitation_w_rad_s2", 2000.0, "allowed [0.0, 1000.0]"),
    ("gain_id_gate_v_m_s", 11.0, "allowed [0.0, 10.0]"),
    ("gain_id_gate_w_rad_s", -1.0, "allowed [0.0, 100.0]"),
])
def test_config_errors_of_the_identifier_keys(tmp_path: Path, key: str, value: Any,
                                              fragment: str) -> None:
    ctrl = yaml.safe_load(CONTROLLER.read_text(encoding="utf-8"))
    assert key in ctrl["rbf"]  # the shipped file lists the key
    ctrl = copy.deepcopy(ctrl)
    ctrl["rbf"][key] = value
    ctrl_path = tmp_path / "controller.yaml"
    ctrl_path.write_text(yaml.safe_dump(ctrl, sort_keys=False), encoding="utf-8")
    sc = yaml.safe_load(SCENARIO.read_text(encoding="utf-8"))
    sc["controller"] = str(ctrl_path)
    sc_path = tmp_path / "scenario.yaml"
    sc_path.write_text(yaml.safe_dump(sc, sort_keys=False), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_sim_scenario(str(sc_path))
    err = info.value
    assert err.source == str(ctrl_path) and err.key == f"rbf.{key}", str(err)
    assert fragment in str(err), str(err)


def test_interrupt_restarts_the_filters_as_the_gate_does() -> None:
    """``interrupt`` (the daemon did not send the law's torque) is a restart: the next step
    primes the filters and drops the block in flight, exactly as a step with learning
    frozen does; the estimate and the least squares are kept."""
    def run(at_1500: str) -> RbfTorqueController:
        c = RbfTorqueController(RbfConfig(gain_adapt=True), P)
        g = np.random.default_rng(3)
        for k in range(4000):
            v, w = 0.2 + 0.05 * math.sin(k * 2e-3), 0.3 * math.cos(k * 3e-3)
            vd, wd = v + g.normal(0, 1e-3), w + g.normal(0, 1e-3)
            dvd = 0.1 * math.cos(k * 2e-3)
            if k == 1500 and at_1500 == "interrupt":
                c.interrupt()
            elif k == 1500 and at_1500 == "frozen":  # the gate's restart, W untouched
                c.update(v, w, vd, wd, dvd, 0.0, 1e-3, adapt=False)
            c.update(v, w, vd, wd, dvd, 0.0, 1e-3)
        return c

    a, b, d = run("interrupt"), run("frozen"), run("nothing")
    ia, ib, id_ = a.identifier, b.identifier, d.identifier
    assert ia is not None and ib is not None and id_ is not None
    assert ia.ch_v.r == ib.ch_v.r and ia.ch_w.theta == ib.ch_w.theta
    assert a.gain_estimate == b.gain_estimate
    np.testing.assert_array_equal(a.weights, b.weights)
    # the control case: without the restart the least squares took other data
    assert ia.ch_v.r != id_.ch_v.r


def test_a_stored_estimate_is_loaded_projected_and_only_where_the_gain_is_learnt() -> None:
    c = RbfTorqueController(RbfConfig(), P)  # the default learns it
    assert c.learns_gain and c.load_gain_estimate(1.58, 1.3)
    assert c.gain_estimate == (1.58, 1.3)
    ident = c.identifier
    assert ident is not None and (ident.rho_v, ident.rho_w) == (1.58, 1.3)
    assert c.load_gain_estimate(9.0, 0.01)  # projected onto [gain_min, gain_max]
    assert c.gain_estimate == (3.0, 0.5)
    assert not c.load_gain_estimate(math.nan, 1.0) and c.gain_estimate == (3.0, 0.5)
    off = RbfTorqueController(RbfConfig(gain_adapt=False), P)
    assert not off.learns_gain and not off.load_gain_estimate(1.58, 1.3)
    assert off.gain_estimate == (1.0, 1.0)
    # the law uses it from the first step: the feedforward is scaled by rho_hat
    a, b = RbfTorqueController(RbfConfig(), P), RbfTorqueController(RbfConfig(), P)
    b.load_gain_estimate(2.0, 2.0)
    ta, tb = a.update(0.2, 0.0, 0.2, 0.0, 0.1, 0.0, 1e-3), b.update(0.2, 0.0, 0.2, 0.0, 0.1,
                                                                   0.0, 1e-3)
    assert tb[0] == pytest.approx(2.0 * ta[0])
