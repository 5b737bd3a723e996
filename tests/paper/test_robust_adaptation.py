"""Robust adaptation by default: under repeated pushes the weights stay bounded, and the
error and torque per push do not creep up (issue: parameter drift with sigma = 0 and no
bound). Each mechanism is checked by breaking it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from firmware_py.experiments.runner import RunResult, run_scenario
from firmware_py.experiments.scenario import load_sim_scenario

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


def between_pushes_rms(r: RunResult) -> list[float]:
    """RMS position error from 5 s after each push to the next push."""
    t = r.col("t_s")
    e2 = r.col("ex_m") ** 2 + r.col("ey_m") ** 2
    at = [d["at_s"] for d in r.summary["disturbances"]]
    out = []
    for a, b in zip(at, [*at[1:], t[-1]]):
        sel = (t >= a + 5.0) & (t < b)
        out.append(float(np.sqrt(e2[sel].mean())))
    return out


@pytest.mark.slow
def test_one_hour_of_pushes_stays_bounded(tmp_path: Path) -> None:
    r = run(push_scenario(tmp_path, 3600.0))
    peaks = [d["peak_torque_after_nm"] for d in r.summary["disturbances"]]
    rms = between_pushes_rms(r)
    # The norm rises at each push and decays between them: compare 10-minute means. The
    # one from 10 min on against each of the last 30 min: no growth beyond 10 %.
    t, wn = r.col("t_s"), r.col("weight_norm")
    means = [float(wn[(t >= a) & (t < a + 600.0)].mean()) for a in range(600, 3600, 600)]
    assert max(means[2:]) <= 1.1 * means[0], means
    assert norm_at(r, 3599.0) < 10.0  # and far inside the projection bound
    assert np.mean(peaks[-5:]) <= 1.1 * np.mean(peaks[:5])
    assert np.mean(rms[-5:]) <= 1.1 * np.mean(rms[:5]) + 2e-4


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
    """Starting 0.5 m behind and 0.3 m beside the path, heading 60 deg off either way: the
    error after settling is within 1.3 x that of an on-path start, the torque within 1 Nm."""
    import math

    from firmware_py.control.references import Reference
    from firmware_py.core.scenario_base import StartSpec

    base = load_sim_scenario("lemniscate").with_rate(500.0)
    s = Reference(base.scenario.reference).sample(0.0)
    th = math.degrees(s.heading)
    h = s.heading
    x = s.x - 0.5 * math.cos(h) - 0.3 * math.sin(h)
    y = s.y - 0.5 * math.sin(h) + 0.3 * math.cos(h)
    on = run_scenario(base.with_start(StartSpec(pose=(s.x, s.y, th), velocity=(s.speed, 0.0))))
    ref = on.summary["rms_pos_err_after_settle_m"]
    for off in (60.0, -60.0):
        r = run_scenario(base.with_start(StartSpec(pose=(x, y, th + off), velocity=(0.0, 0.0))))
        assert r.summary["rms_pos_err_after_settle_m"] <= 1.3 * ref
        assert r.summary["peak_torque_nm"] <= 1.0
