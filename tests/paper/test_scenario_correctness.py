"""Scenario files that would give meaningless figures are refused; figures over no samples
are null; several payloads are each summarised; the Bernoulli lemniscate is exact."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from firmware_py.control.references import Reference, ReferenceSpec
from firmware_py.core.config import ConfigError
from firmware_py.core.robot import RobotParams
from firmware_py.scenario.spec import check_followable, load_controller
from firmware_py.sim.runner import run_scenario
from firmware_py.sim.scenario import load_sim_scenario

BASE = "name: s\nduration_s: 4\nreference: {kind: lemniscate, amplitude_m: 1.0, period_s: 30}\n"


@pytest.mark.parametrize("extra, key", [
    ("metrics: {settle_s: 4}\n", "metrics.settle_s"),
    ("metrics: {settle_s: 1, vel_settle_s: 9}\n", "metrics.vel_settle_s"),
    ("metrics: {settle_s: 1, vel_settle_s: 1, windows_s: [[2, 5]]}\n", "metrics.windows_s[0]"),
    ("metrics: {settle_s: 1, vel_settle_s: 1, windows_s: [[3, 2]]}\n", "metrics.windows_s[0]"),
])
def test_settle_and_windows_past_the_end_are_errors(tmp_path: Path, extra: str,
                                                    key: str) -> None:
    p = tmp_path / "s.yaml"
    p.write_text(BASE + extra)
    with pytest.raises(ConfigError) as info:
        load_sim_scenario(str(p))
    assert info.value.key == key and info.value.source == str(p)


def test_several_payloads_and_null_metrics(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text(BASE + "control_rate_hz: 250\nmetrics: {settle_s: 1, vel_settle_s: 1}\n"
                 "events:\n  - {kind: payload, at_s: 2, mass_kg: 1.0}\n"
                 "  - {kind: payload, at_s: 3, mass_kg: 0.5}\n")
    r = run_scenario(load_sim_scenario(str(p)))
    loads = r.summary["payloads"]
    assert [x["at_s"] for x in loads] == [2.0, 3.0]
    assert all(math.isfinite(x["rms_before_m"]) and math.isfinite(x["rms_after_m"])
               for x in loads)
    r.summary["windows"] = [{"t0_s": 0.0, "t1_s": 0.0, "rms_pos_err_m": math.nan}]
    r.write(tmp_path / "out")
    text = (tmp_path / "out" / "summary.json").read_text()
    assert "NaN" not in text
    assert json.loads(text)["windows"][0]["rms_pos_err_m"] is None


def test_bernoulli_lemniscate_derivatives_are_exact() -> None:
    ref = Reference(ReferenceSpec(kind="lemniscate_bernoulli", centre=(0.5, -1.0),
                                  amplitude_m=1.5, period_s=20.0))
    h = 1e-5
    for t in (0.0, 1.3, 4.9, 7.7, 13.1):
        s, a, b = ref.sample(t), ref.sample(t - h), ref.sample(t + h)
        assert s.dx == pytest.approx((b.x - a.x) / (2 * h), abs=1e-6)
        assert s.dy == pytest.approx((b.y - a.y) / (2 * h), abs=1e-6)
        assert s.ddx == pytest.approx((b.dx - a.dx) / (2 * h), abs=1e-5)
        assert s.ddy == pytest.approx((b.dy - a.dy) / (2 * h), abs=1e-5)
    s0 = ref.sample(0.0)
    assert (s0.x, s0.y) == pytest.approx((2.0, -1.0)) and s0.dx == pytest.approx(0.0)
    # it is the curve (x^2 + y^2)^2 = a^2 (x^2 - y^2) about its centre
    for t in (0.7, 3.3, 9.1):
        s = ref.sample(t)
        x, y = s.x - 0.5, s.y + 1.0
        assert (x * x + y * y) ** 2 == pytest.approx(1.5**2 * (x * x - y * y), abs=1e-12)


def test_relative_files_are_taken_from_the_scenario_folder(tmp_path: Path) -> None:
    from firmware_py.core.config import CONFIG_DIR

    sub = tmp_path / "robots"
    sub.mkdir()
    heavy = (CONFIG_DIR / "robot" / "paper.yaml").read_text().replace("mass_kg: 5.0",
                                                                       "mass_kg: 9.0")
    (sub / "heavy.yaml").write_text(heavy)
    p = tmp_path / "s.yaml"
    p.write_text(BASE + "true_robot: robots/heavy.yaml\nmetrics: {settle_s: 1, "
                 "vel_settle_s: 1}\n")
    assert load_sim_scenario(str(p)).true_robot.mass_kg == 9.0
    p.write_text(BASE + "true_robot: robots/none.yaml\ncontroller: ./nope.yaml\n"
                 "metrics: {settle_s: 1, vel_settle_s: 1}\n")
    with pytest.raises(ConfigError) as info:
        load_sim_scenario(str(p))
    assert info.value.source == str(p) and info.value.key in ("controller", "true_robot")
    assert "this file's folder" in info.value.message


def test_a_reference_the_robot_cannot_follow_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text("name: s\nduration_s: 4\nreference: {kind: circle, amplitude_m: 1.0, "
                 "period_s: 0.001}\nmetrics: {settle_s: 1, vel_settle_s: 1}\n")
    with pytest.raises(ConfigError) as info:
        load_sim_scenario(str(p))
    err = info.value
    assert err.key == "reference" and "rad/s" in err.message and "allows 15" in err.message


def test_a_reference_too_fast_for_the_torque_limit_is_refused(tmp_path: Path) -> None:
    """Wheel speeds inside the limit (0.6 m/s, a 50 um weave) but a wheel acceleration the
    2 Nm torque limit cannot give: refused with the figure and the limit."""
    p = tmp_path / "s.yaml"
    p.write_text("name: s\nduration_s: 4\nreference: {kind: sinusoid, amplitude_m: 5.0e-5, "
                 "period_s: 0.05, speed_m_s: 0.6}\nmetrics: {settle_s: 1, vel_settle_s: 1}\n")
    with pytest.raises(ConfigError) as info:
        load_sim_scenario(str(p))
    err = info.value
    assert err.key == "reference" and "rad/s^2" in err.message
    assert "3.514 Nm" in err.message and "limit is 2 Nm" in err.message


def test_a_reference_above_the_acceleration_limit_is_refused() -> None:
    ctrl = load_controller("default")
    lem = ReferenceSpec(kind="lemniscate", amplitude_m=1.5, period_s=60.0)
    check_followable(lem, RobotParams(), ctrl, "x.yaml")  # no limit set: followable
    limited = dataclasses.replace(ctrl, limits=dataclasses.replace(ctrl.limits,
                                                                   accel_m_s2=0.005))
    with pytest.raises(ConfigError) as info:
        check_followable(lem, RobotParams(), limited, "x.yaml")
    assert "allows 0.005 m/s^2" in info.value.message and "m/s^2" in info.value.message
    relaxed = dataclasses.replace(ctrl, limits=dataclasses.replace(ctrl.limits,
                                                                   accel_m_s2=0.05))
    check_followable(lem, RobotParams(), relaxed, "x.yaml")
