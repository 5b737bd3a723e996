"""The paper's experiments (Section VI) with the bars of the project's issue.

Each experiment runs once per session (module-scoped fixtures); the runs are deterministic,
so the figures here are the ones `rbfbot paper` prints.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.paper import experiments as paper
from firmware_py.persistence import weights_file
from firmware_py.sim.runner import run_scenario
from firmware_py.sim.scenario import load_sim_scenario


@pytest.fixture(scope="module")
def setpoint():
    return paper.exp_setpoint()


@pytest.fixture(scope="module")
def lemniscate():
    return paper.exp_lemniscate()


@pytest.fixture(scope="module")
def disturbance():
    return paper.exp_disturbance()


@pytest.fixture(scope="module")
def payload():
    return paper.exp_payload()


def test_setpoint_from_four_or_more_starts(setpoint):
    summary, runs = setpoint
    assert len(runs) >= 4
    poses = {tuple(r["start_pose"]) for r in summary["runs"]}
    assert len(poses) == len(runs)
    for row, r in zip(summary["runs"], runs, strict=True):
        assert row["time_to_5cm_s"] is not None and row["time_to_5cm_s"] < 30.0, row
        t, err = r.col("t_s"), np.hypot(r.col("ex_m"), r.col("ey_m"))
        assert err[t >= 30.0].max() < 0.05
        # e_s -> 0 (down to the stop radius) and e_theta -> 0 on the approach.
        assert row["final_abs_e_s_m"] <= r.resolved.controller.positioning_pd.stop_radius_m + 1e-3
        assert row["max_abs_e_theta_last_s_before_5cm_rad"] < 0.05


def test_lemniscate_rbf_kanayama_meets_the_bars(lemniscate):
    summary, runs = lemniscate
    s = summary["rbf_kanayama"]
    assert s["rms_pos_err_after_settle_m"] < 0.02
    assert s["rms_vel_err_m_s"] < 0.01
    assert s["rms_angvel_err_rad_s"] < 0.05
    # The bound is earned, not clipped: the limit is at least 2 Nm.
    assert runs["rbf_kanayama"].stack.torque_limit_nm >= 2.0
    assert s["peak_torque_nm"] <= 1.0
    # Truth and odometry agree (the figures are not an artefact of dead reckoning).
    assert s["rms_pos_err_true_after_settle_m"] == pytest.approx(
        s["rms_pos_err_after_settle_m"], rel=0.05, abs=5e-4)


def test_lemniscate_positioning_pd_trails_the_reference(lemniscate):
    summary, _ = lemniscate
    s = summary["rbf_positioning_pd"]
    # No feedforward: it lags by about v_ref/ks; the inner loop still tracks velocity.
    assert 0.2 < s["rms_pos_err_after_settle_m"] < 2.0
    assert s["rms_vel_err_m_s"] < 0.01


def test_disturbance_rbf_beats_stable_pd(disturbance):
    summary, _ = disturbance
    rbf, pd = summary["rbf"], summary["pd"]
    assert rbf["rms_pos_err_m"] <= 0.5 * pd["rms_pos_err_m"]
    assert rbf["peak_torque_nm"] < pd["peak_torque_nm"]
    assert len(rbf["disturbances"]) == 2
    for d in rbf["disturbances"]:
        assert d["recovery_s"] is not None and d["recovery_s"] <= 10.0
    # PD's recovery is reported beside it (None = never back inside the band).
    assert len(pd["disturbances"]) == 2
    assert all("recovery_s" in d for d in pd["disturbances"])


def test_literal_pd_is_unstable(disturbance):
    summary, _ = disturbance
    lit = summary["pd_literal"]
    assert lit["rms_pos_err_m"] > 3 * summary["pd"]["rms_pos_err_m"]
    assert lit["peak_torque_nm"] == pytest.approx(2.0)  # saturated at the limit


def test_payload_no_retuning(payload):
    summary, _ = payload
    rbf, pd = summary["rbf"]["payload"], summary["pd"]["payload"]
    # The bar: after < 2 x before, met with the default leak (1.25; 2.14 without it, see
    # README "Results"), and far better than PD in absolute terms.
    assert rbf["ratio_after_before"] < 2.0
    assert rbf["rms_after_m"] < 0.01
    assert rbf["rms_after_m"] < 0.2 * pd["rms_after_m"]


def test_reboot_warm_start_loads_exact_weights(tmp_path):
    summary, runs = paper.exp_reboot(tmp_path)
    assert summary["weights_loaded_exactly"]
    saved = weights_file.load(tmp_path / "weights.json")
    assert np.array_equal(saved.weights, runs["cold"].stack.rbf.weights)
    assert summary["warm_over_cold_first_10s"] <= 1.2
    assert summary["warm_over_cold_whole"] <= 1.2
    # The warm run really started from the saved weights (one update step away from them),
    # the cold one from zero.
    assert runs["warm"].col("weight_norm")[0] == pytest.approx(saved.frobenius_norm, rel=0.02)
    assert runs["cold"].col("weight_norm")[0] < 0.1


def test_runs_are_deterministic():
    res = load_sim_scenario("lemniscate_short")
    a = run_scenario(res)
    b = run_scenario(res)
    assert np.array_equal(a.data, b.data)
    assert math.isfinite(a.summary["rms_pos_err_m"])


def test_warm_start_shows_its_worth_with_a_payload():
    """On the path from t = 0, carrying a payload: the weights of a previous run of the same
    robot cut the velocity error of the first 10 s (bar: warm <= 0.8 x cold)."""
    from firmware_py.paper.experiments import exp_warm_payload

    s, runs = exp_warm_payload()
    # rho_hat learnt by the cold run is carried with the weights (the robot is heavier)
    rho = s["gain_estimate_carried"]
    assert rho == list(runs["cold"].stack.rbf.gain_estimate) and min(rho) > 1.05
    assert s["warm_over_cold_vel_first_10s"] <= 0.8
    assert s["warm_over_cold_pos_first_10s"] <= 1.0
    assert runs["warm"].summary["warm_start"] is True
