"""The learnt input gain (issue 9, item 2; docs/paper.md "Learning the input gain").

Bars, with the default gains and no retuning: payload +60 % and +100 % (mass and yaw
inertia) at 60 s on the lemniscate, 120 s run, RMS after / before < 1.3 each, with
``rbf.gain_adapt: true`` (not the default: the one-hour push bar fails with it). These tests
fail when the estimator is off (the nominal Bu: +100 % gives 1.44) or has the wrong sign
(1.99). The estimate converging to within 10 % of the true value is NOT met (see the
strict xfail below: the law adapts a gain, it does not identify the mass on this path).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from firmware_py.control import rbf_torque
from firmware_py.experiments import paper
from firmware_py.experiments.runner import run_scenario
from firmware_py.experiments.scenario import load_sim_scenario

pytestmark = pytest.mark.slow
BAR = 1.3


@pytest.fixture(scope="module")
def gain() -> dict[str, Any]:
    return paper.exp_payload_gain()[0]


@pytest.mark.timeout(240)
def test_payload_plus_60_and_plus_100_meet_the_bar(gain: dict[str, Any]) -> None:
    for k in ("plus60", "plus100"):
        assert gain[k]["ratio_after_before"] < BAR, k  # 0.99 and 1.09 measured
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
        # the estimate has left the nominal 1 towards the heavier robot, inside the bounds
        assert 1.2 < g["rho_v"] < 3.0 and 1.2 < g["rho_w"] < 3.0


@pytest.mark.xfail(strict=True, reason="not met: rho_w ends 38-66 % above the true value")
def test_the_estimate_converges_to_within_10_percent(gain: dict[str, Any]) -> None:
    for k in ("plus60", "plus100"):
        g = gain[k]["gain_estimate"]
        assert abs(g["rel_err_v"]) < 0.1 and abs(g["rel_err_w"]) < 0.1, k


@pytest.mark.timeout(180)
def test_the_wrong_sign_misses_the_bar(monkeypatch: pytest.MonkeyPatch) -> None:
    """rho_hat' = -Gamma e y: the estimate runs the wrong way and +100 % doubles the error."""
    orig = rbf_torque.RbfTorqueController.__init__

    def flipped(self: rbf_torque.RbfTorqueController, *a: Any, **k: Any) -> None:
        orig(self, *a, **k)
        self._gv, self._gw = -self._gv, -self._gw

    monkeypatch.setattr(rbf_torque.RbfTorqueController, "__init__", flipped)
    res = load_sim_scenario("payload100")
    c = res.controller
    res = dataclasses.replace(res, controller=dataclasses.replace(
        c, rbf=dataclasses.replace(c.rbf, gain_adapt=True)))
    r = run_scenario(res)
    p = r.summary["payload"]
    assert p["rms_after_m"] / p["rms_before_m"] > BAR  # 1.99 measured
    assert r.summary["gain_estimate"]["rho_w"] < 1.5  # 1.23: far below the true 1.94
