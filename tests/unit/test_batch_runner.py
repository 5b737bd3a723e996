"""The batch runner (firmware_py.sim.batch) against N single runs (issue 12, item 2).

Each robot of a batch has its own true robot, events (push, wheel torque pulse, payload),
encoder (resolution, filter, noise seed), start, RBF settings; robot i of the batch must
give the numbers of ``run_scenario`` on robot i's scenario: every column of the full-rate
record within 1e-9, and the same summary figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from batch_checks import assert_matches_single_runs, assert_same_record, settle_at

from firmware_py.cli.batch import add_batch_subparser
from firmware_py.control.references import ReferenceSpec
from firmware_py.core.scenario_base import StartSpec
from firmware_py.sim.batch import run_batch, spread, variant
from firmware_py.sim.runner import COLUMNS, run_scenario
from firmware_py.sim.scenario import SimScenario, load_sim_scenario
from sim_target.physics.encoder import EncoderSpec
from sim_target.physics.events import EventSpec
from tools.bench.bench_sim import shortened


def _robots(res: SimScenario) -> list[SimScenario]:
    tr = res.plant.true_robot
    c = res.controller
    return [
        res,
        variant(res, true_robot=dataclasses.replace(tr, mass_kg=6.0, com_offset_m=0.05),
                events=(EventSpec(at_s=1.0, kind="force", magnitude_n=10.0, duration_s=0.05),
                        EventSpec(at_s=2.0, kind="payload", mass_kg=2.0, inertia_kgm2=0.02))),
        variant(res, encoder=EncoderSpec(vel_noise_turns_s=0.01, vel_filter_tau_s=0.003,
                                         seed=7),
                start=StartSpec(pose=(0.8, 2.9, 10.0), velocity=(0.0, 0.0)),
                controller=dataclasses.replace(c, rbf=dataclasses.replace(
                    c.rbf, learning_rate=80.0, sigma=0.01, weight_bound=3.0,
                    gain_adapt=True),
                    kanayama=dataclasses.replace(c.kanayama, ky=5.0))),
        variant(res, events=(EventSpec(at_s=0.5, kind="wheel_torque", right_nm=0.5,
                                       duration_s=0.2),),
                encoder=EncoderSpec(counts_per_rev=2048, seed=3),
                nominal=dataclasses.replace(res.nominal, mass_kg=4.5),
                controller=dataclasses.replace(c, rbf=dataclasses.replace(
                    c.rbf, gain_adapt=False))),
    ]


@pytest.mark.timeout(120)
def test_batch_equals_single_runs_rbf() -> None:
    res = settle_at(shortened(load_sim_scenario("lemniscate_short"), 4.0), 2.0)
    robots = _robots(res)
    batch = run_batch(robots, record=True)
    assert batch.data is not None and batch.data.shape == (4000, 4, len(COLUMNS))
    assert_matches_single_runs(batch, robots)
    # the learnt input gain moved (robot 2) and stayed 1 where it is off (robot 3)
    rho = batch.gain_estimate
    assert np.all(np.abs(rho[2] - 1.0) > 1e-4) and np.all(rho[3] == 1.0)
    # the robots really differ (each its own parameters, events, seed)
    finals = batch.data[-1, :, COLUMNS.index("x_true_m")]
    assert len({round(float(x), 6) for x in finals}) == 4


@pytest.mark.timeout(120)
def test_batch_equals_single_runs_pd_on_a_sinusoid_with_pushes() -> None:
    base = load_sim_scenario("sinusoid_push").with_laws("pd")
    events = (EventSpec(at_s=1.0, kind="force", magnitude_n=10.0, direction_deg=45.0,
                        duration_s=0.05),)
    res = variant(shortened(base, 3.0), events=events)
    robots = [res, variant(res, true_robot=dataclasses.replace(res.true_robot, mass_kg=5.5),
                           encoder=EncoderSpec(vel_noise_turns_s=0.02, seed=11))]
    batch = run_batch(robots, record=True)
    assert batch.data is not None
    for i, sc in enumerate(robots):
        assert_same_record(batch.data[:, i, :], run_scenario(sc).data, i)


def test_streamed_summary_equals_the_recorded_one() -> None:
    res = settle_at(shortened(load_sim_scenario("lemniscate_short"), 1.5), 0.5)
    robots = spread(res, 3, seed=2)
    full, lean = run_batch(robots, record=True), run_batch(robots)
    assert lean.data is None
    for a, b in zip(full.summaries, lean.summaries):
        for key in ("rms_pos_err_after_settle_m", "max_pos_err_m", "peak_torque_nm",
                    "final_weight_norm"):
            assert b[key] == pytest.approx(a[key], rel=1e-12), key
    assert math.isfinite(lean.robot_seconds_per_s) and lean.robot_seconds_per_s > 0.0


@pytest.mark.timeout(120)
def test_the_serial_engine_runs_a_law_without_lanes_robot_by_robot() -> None:
    """The positioning PD (eq. 4-6) with RBF to a set point, robot by robot: each robot's
    record is its own single run's (robots stop inside the 1 cm radius at different
    times; one is pushed out of it and resumes)."""
    res = settle_at(shortened(load_sim_scenario("setpoint"), 25.0), 5.0)
    starts = [StartSpec(pose=p, velocity=(0.0, 0.0)) for p in
              ((2.0, 2.0, 0.0), (-1.0, -2.0, 90.0), (0.05, 0.0, 45.0))]
    push = (EventSpec(at_s=15.0, kind="force", magnitude_n=20.0, direction_deg=0.0,
                      duration_s=0.1),)  # pushes the stopped robot 2 out of the radius
    robots = [variant(res, start=st, events=push) for st in starts]
    assert {r.controller.kinematic for r in robots} == {"positioning_pd"}
    batch = run_batch(robots, record=True, engine="serial")
    assert batch.data is not None and batch.engine == "serial"
    for i, sc in enumerate(robots):
        np.testing.assert_array_equal(batch.data[:, i, :], run_scenario(sc).data)
    stopped = batch.col("vd_m_s")[:, 2] == 0.0
    assert np.count_nonzero(np.diff(stopped.astype(int))) >= 2  # stopped, pushed, resumed
    lean = run_batch(robots, engine="serial")
    assert lean.data is None
    for a, b in zip(batch.summaries, lean.summaries):
        assert b["max_pos_err_m"] == a["max_pos_err_m"]
        assert b["final_weight_norm"] == a["final_weight_norm"] > 0.0


def test_batch_refuses_what_it_cannot_batch() -> None:
    res = shortened(load_sim_scenario("lemniscate_short"), 0.1)
    with pytest.raises(ValueError, match="torque"):
        run_batch([res, res.with_laws("pd")])
    with pytest.raises(ValueError, match="kinematic"):
        run_batch([res, res.with_laws(kinematic="positioning_pd")])
    with pytest.raises(ValueError, match="duration_s"):
        run_batch([res, shortened(res, 0.2)])
    with pytest.raises(ValueError, match="one kind"):
        run_batch([res, dataclasses.replace(res, scenario=dataclasses.replace(
            res.scenario, reference=ReferenceSpec(kind="circle")))])
    c = res.controller
    smaller = dataclasses.replace(c, rbf=dataclasses.replace(c.rbf, centres=c.rbf.centres[:4]))
    for engine in ("auto", "serial"):
        with pytest.raises(ValueError, match="RBF size 4 differs"):
            run_batch([res, variant(res, controller=smaller)], engine=engine)
    with pytest.raises(ValueError, match="at least one"):
        run_batch([])


def test_batch_command_prints_throughput_and_writes_json(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``rbfbot batch`` (add_batch_subparser, for the CLI to wire)."""
    p = argparse.ArgumentParser(prog="rbfbot")
    add_batch_subparser(p.add_subparsers(dest="command"))
    out = tmp_path / "batch.json"
    args = p.parse_args(["batch", "lemniscate_short", "-n", "3", "--duration", "0.2",
                         "--json", str(out)])
    assert args.func(args) == 0
    assert "3 robots x 0.2 s" in capsys.readouterr().out
    assert len(json.loads(out.read_text())) == 3
