"""Robust adaptation by default: under repeated pushes the weights stay bounded, and the
error and torque per push do not creep up (issue: parameter drift with sigma = 0 and no
bound). Each mechanism is checked by breaking it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from firmware_py.paper import experiments as paper
from firmware_py.sim.runner import RunResult, run_scenario
from firmware_py.sim.scenario import load_sim_scenario

pytestmark = pytest.mark.timeout(300)


def push_scenario(tmp: Path, duration_s: float, rate_hz: float = 250.0) -> Path:
    """A sinusoid with a push every 40 s, alternating 20 N to the left and 30 N at -135 deg
    (50 ms each): the drift scenario of the issue."""
    events, t, k = [], 20.0, 0
    while t < duration_s - 20.0:
        mag, ang = (20.0, 90.0) if k % 2 == 0 else (30.0, -135.0)
        events.append(f"  - {{at_s: {t}, kind: force, magnitude_n: {mag}, "
                      f"direction_deg: {ang}, duration_s: 0.05}}")
        t, k = t + 40.0, k + 1
    p = tmp / "pushes.yaml"
    p.write_text(f"name: pushes\nduration_s: {duration_s}\ncontrol_rate_hz: {rate_hz}\n"
                 "reference: {kind: sinusoid, centre: [0, 0], amplitude_m: 1.0, period_s: 30,"
                 " speed_m_s: 0.2}\nstart: {pose: [0.0, 0.0, 46.3], velocity: [0.29, 0.0]}\n"
                 "output_decimation: 100\nmetrics: {settle_s: 10, vel_settle_s: 10}\n"
                 "events:\n" + "\n".join(events) + "\n")
    return p


def run(path: Path, **rbf: float) -> RunResult:
    res = load_sim_scenario(str(path))
    cfg = dataclasses.replace(res.controller.rbf, **rbf)
    return run_scenario(dataclasses.replace(
        res, controller=dataclasses.replace(res.controller, rbf=cfg)))


def norm_at(r: RunResult, t_s: float) -> float:
    return float(r.col("weight_norm")[int(t_s / r.resolved.period_s)])


@pytest.mark.slow
def test_one_hour_of_pushes_stays_bounded() -> None:
    """Row 8 of `rbfbot paper` (the shipped ``push_hour`` scenario), with its bars: the
    weight norm's 10-minute means of the last 30 min within 10 % of the one at 10 min, and
    the peak torque and RMS error per push, last five against first five, within 10 %."""
    f = paper.exp_push_hour()
    assert f["pushes"] == 89
    means = f["weight_norm_10min_means"]
    assert len(means) == 5 and f["norm_last_30min_over_10min"] <= 1.1, means
    assert f["final_weight_norm"] < 10.0  # and far inside the projection bound
    assert f["peak_torque_last5_nm"] <= 1.1 * f["peak_torque_first5_nm"]
    assert f["rms_between_last5_m"] <= 1.1 * f["rms_between_first5_m"] + 2e-4


def test_without_the_leak_the_weights_drift(tmp_path: Path) -> None:
    """The same pushes with sigma = 0 and no bound: the classic drift (this test fails if
    the leak stops mattering, i.e. if the scenario no longer shows drift)."""
    path = push_scenario(tmp_path, 400.0)
    broken = run(path, sigma=0.0, weight_bound=0.0)
    fine = run(path)
    assert norm_at(broken, 399.0) > 2.0 * norm_at(broken, 100.0)
    assert norm_at(fine, 399.0) < 1.5 * norm_at(fine, 100.0) + 0.05
    assert norm_at(fine, 399.0) < 0.5 * norm_at(broken, 399.0)


def test_projection_bounds_the_weights_on_its_own(tmp_path: Path) -> None:
    path = push_scenario(tmp_path, 400.0)
    r = run(path, sigma=0.0, weight_bound=2.0)
    assert r.col("weight_norm").max() <= 2.0 + 1e-9
    assert run(path, sigma=0.0, weight_bound=0.0).col("weight_norm").max() > 2.0


def test_a_start_transient_leaves_no_lasting_cost() -> None:
    """Row 9 of `rbfbot paper`: starting 0.5 m behind and 0.3 m beside the path, heading
    60 deg off either way, the error after settling is within 1.3 x that of an on-path
    start, the torque within 1 Nm."""
    out, _ = paper.exp_offset_start()
    assert set(out) == {"on_path", "offset_+60deg", "offset_-60deg"}
    for k in ("offset_+60deg", "offset_-60deg"):
        assert out[k]["over_on_path"] <= 1.3, out
        assert out[k]["peak_torque_nm"] <= 1.0, out


def test_the_shipped_hour_is_the_drift_scenario(tmp_path: Path) -> None:
    """config/scenario/push_hour.yaml holds the pushes this file generates, at 250 Hz."""
    shipped = load_sim_scenario("push_hour")
    made = load_sim_scenario(str(push_scenario(tmp_path, 3600.0)))
    assert shipped.plant.config.events == made.plant.config.events
    assert shipped.scenario.reference == made.scenario.reference
    assert shipped.scenario.control_rate_hz == 250.0
