"""The computed-torque oracle knows the plant at every moment, payload events included."""

from __future__ import annotations

from firmware_py.sim.runner import run_scenario
from firmware_py.sim.scenario import load_sim_scenario


def test_the_oracle_follows_a_payload_change() -> None:
    res = load_sim_scenario("payload").with_rate(500.0)
    p = run_scenario(res, torque="ct").summary["payload"]
    # it was built from the robot at t = 0 and went from 0.19 to 41 mm after the change
    assert p["rms_after_m"] < 1e-3
    assert p["rms_after_m"] < 2.0 * p["rms_before_m"]
