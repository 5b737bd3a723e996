"""The learnt input gain (issue 9, item 2; docs/paper.md "Learning the input gain").

Bars, with the default gains and no retuning: payload +60 % and +100 % (mass and yaw
inertia) at 60 s on the lemniscate, 120 s run, RMS after / before < 1.3 each, with
``rbf.gain_adapt: true`` (the least-squares identifier, ``gain_law: identifier``; not the
default, see docs/paper.md); and the estimate within 10 % of the true (rho_v, rho_w) at
120 s, reported. These tests fail when the estimator is off (the nominal Bu: +100 % gives
1.44) or when its update has the wrong sign.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest
from python_kernels import use_python_kernels

from firmware_py.control import gain_identifier as gi
from firmware_py.paper import experiments as paper
from firmware_py.sim.runner import run_scenario
from firmware_py.sim.scenario import load_sim_scenario

pytestmark = pytest.mark.slow
BAR = 1.3


@pytest.fixture(scope="module")
def gain() -> dict[str, Any]:
    return paper.exp_payload_gain()[0]


@pytest.mark.timeout(300)
def test_payload_plus_60_and_plus_100_meet_the_bar(gain: dict[str, Any]) -> None:
    for k in ("plus60", "plus100"):
        assert gain[k]["ratio_after_before"] < BAR, k  # 0.77 and 0.69 measured
        assert gain[k]["peak_torque_nm"] <= 1.0, k


def test_with_the_nominal_bu_plus_100_misses_the_bar(gain: dict[str, Any]) -> None:
    assert gain["plus100_nominal_bu"]["ratio_after_before"] > BAR  # 1.44 measured
    assert gain["plus100_nominal_bu"]["gain_estimate"]["rho_v"] == 1.0
    # the learnt gain is what closes the gap
    assert gain["plus100"]["ratio_after_before"] < 0.85 * gain["plus100_nominal_bu"][
        "ratio_after_before"]


def test_the_estimate_is_reported_against_the_truth(gain: dict[str, Any]) -> None:
    for k, true_v, true_w in (("plus60", 1.582, 1.565), ("plus100", 1.970, 1.941)):
        g = gain[k]["gain_estimate"]
        assert g["true_rho_v"] == pytest.approx(true_v, abs=1e-3)
        assert g["true_rho_w"] == pytest.approx(true_w, abs=1e-3)
        assert g["rel_err_v"] == pytest.approx((g["rho_v"] - true_v) / true_v, abs=1e-3)
        assert g["rel_err_w"] == pytest.approx((g["rho_w"] - true_w) / true_w, abs=1e-3)


def test_the_estimate_converges_to_within_10_percent(gain: dict[str, Any]) -> None:
    """At 120 s, 60 s after the payload: within 1e-4 measured (noise-free encoders)."""
    for k in ("plus60", "plus100"):
        g = gain[k]["gain_estimate"]
        assert abs(g["rel_err_v"]) < 0.1 and abs(g["rel_err_w"]) < 0.1, k
        assert abs(g["rel_err_v"]) < 0.01 and abs(g["rel_err_w"]) < 0.01, k  # the margin


def test_on_the_nominal_robot_the_estimate_stays_1(gain: dict[str, Any]) -> None:
    g = gain["nominal"]["gain_estimate"]
    assert g["true_rho_v"] == 1.0 and g["true_rho_w"] == 1.0
    assert abs(g["rel_err_v"]) < 0.01 and abs(g["rel_err_w"]) < 0.01
    assert gain["nominal"]["peak_torque_nm"] <= 1.0


@pytest.mark.timeout(180)
def test_the_wrong_sign_misses_the_estimate(monkeypatch: pytest.MonkeyPatch) -> None:
    """theta_hat <- theta_hat - R^-1 g (the least squares' correction flipped): the estimate
    ends far from the truth."""
    use_python_kernels(monkeypatch)  # so that the wrapped channel_tick is what runs
    orig = gi.channel_tick

    def flipped(s: Any, r0: int, th: int, info: int, *args: float) -> None:
        before = s[th:th + gi.N_PARAMS]  # theta_hat of this channel, at th in s
        orig(s, r0, th, info, *args)
        for i in range(gi.N_PARAMS):
            s[th + i] = before[i] - (s[th + i] - before[i])

    monkeypatch.setattr(gi, "channel_tick", flipped)
    res = load_sim_scenario("payload100")
    c = res.controller
    res = dataclasses.replace(res, controller=dataclasses.replace(
        c, rbf=dataclasses.replace(c.rbf, gain_adapt=True)))
    g = run_scenario(res).summary["gain_estimate"]
    assert max(abs(g["rel_err_v"]), abs(g["rel_err_w"])) > 0.3
