"""The plant's transport delay (``plant.delay_steps``): torques act d steps late, in the
single plant, a batch (each robot its own d) and the sweep's ``delay_periods``."""

from __future__ import annotations

import dataclasses
import random

import pytest

from firmware_py.core.config import ConfigError, build
from firmware_py.core.robot import load_robot
from firmware_py.sim.batch import run_batch, variant
from firmware_py.sim.runner import run_scenario
from firmware_py.sim.scenario import load_sim_scenario
from firmware_py.sim.sweep import SweepSpec, make_variant
from sim_target.physics.plant import Plant, PlantOptions

DT = 1e-3


def _torques(n: int, seed: int) -> list[tuple[float, float]]:
    g = random.Random(seed)
    return [(g.uniform(-1.5, 1.5), g.uniform(-1.5, 1.5)) for _ in range(n)]


@pytest.mark.parametrize("d", [1, 2, 3, 7])
def test_a_delayed_plant_is_the_plain_plant_fed_d_steps_late(d: int) -> None:
    robot = load_robot("paper")
    delayed = Plant(robot, PlantOptions(delay_steps=d), velocity=(0.1, 0.2))
    plain = Plant(robot, PlantOptions(), velocity=(0.1, 0.2))
    u = _torques(200, seed=d)
    late = [(0.0, 0.0)] * d + u
    for k in range(200):
        delayed.step(*u[k], DT)
        plain.step(*late[k], DT)
        assert delayed.state == plain.state  # bit for bit, every step
        assert delayed.applied_torque_nm == plain.applied_torque_nm
    # and the delay is really there: the undelayed response differs
    direct = Plant(robot, PlantOptions(), velocity=(0.1, 0.2))
    for k in range(200):
        direct.step(*u[k], DT)
    assert direct.state != delayed.state


@pytest.mark.parametrize("law", ["pd", "rbf"])
def test_a_delayed_closed_loop_runs_the_same_single_and_batched(law: str) -> None:
    res = load_sim_scenario("lemniscate_short")
    res = dataclasses.replace(res, scenario=dataclasses.replace(res.scenario, duration_s=3.0))
    scs = [variant(res, plant_options=dataclasses.replace(res.plant.config.plant,
                                                          delay_steps=d)) for d in (0, 3)]
    single = [run_scenario(s, torque=law).summary for s in scs]
    batch = run_batch(scs, torque=law).summaries
    for a, b in zip(single, batch):
        assert a["max_pos_err_m"] == pytest.approx(b["max_pos_err_m"], rel=1e-9)
        assert a["peak_torque_nm"] == pytest.approx(b["peak_torque_nm"], rel=1e-9)
    assert single[0]["peak_torque_nm"] != single[1]["peak_torque_nm"]


def test_the_sweep_parameter_sets_the_plants_delay() -> None:
    base = load_sim_scenario("lemniscate_short")
    v = make_variant(base, {"run": 0, "law": "rbf", "delay_periods": 2})
    assert v.plant.config.plant.delay_steps == 2
    assert v.plant.make_plant().options.delay_steps == 2
    assert make_variant(base, {"run": 1, "law": "rbf"}).plant.config.plant.delay_steps == 0


def test_a_negative_delay_in_a_sweep_file_is_a_config_error() -> None:
    with pytest.raises(ConfigError) as e:
        build(SweepSpec, {"name": "x", "params": [{"name": "delay_periods",
                                                   "values": [0, -1]}]}, "sweep.yaml")
    msg = str(e.value)
    assert "sweep.yaml" in msg and "params[0].values" in msg and "[0.0, 100.0]" in msg
