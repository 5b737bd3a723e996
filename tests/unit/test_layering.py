"""The layering holds at run time, not only in import-linter's static graph."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from firmware_py.core.scenario_base import ScenarioBase
from firmware_py.scenario.spec import PLANT_KEYS, ScenarioConfig, load_scenario
from sim_target.physics.spec import CONTROLLER_KEYS, PlantScenarioConfig, load_plant_scenario

PROBE = """
import importlib, json, sys
importlib.import_module(sys.argv[1])
print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'sim_target'
                        or m.split('.')[:2] in (['firmware_py', 'sim'], ['firmware_py', 'sil'],
                                                ['firmware_py', 'paper']))))
"""


@pytest.mark.parametrize("module", ["firmware_py.daemon.loop", "firmware_py.control.stack",
                                    "firmware_py.control.cycle", "firmware_py.scenario.spec",
                                    "firmware_py.daemon.safety", "hal.factory"])
def test_production_modules_load_no_simulator(module: str) -> None:
    out = subprocess.run([sys.executable, "-c", PROBE, module], capture_output=True,
                         text=True, timeout=60, check=True).stdout
    assert json.loads(out) == []


def test_the_probe_sees_the_simulator_where_it_is_loaded() -> None:
    out = subprocess.run([sys.executable, "-c", PROBE, "firmware_py.sim.runner"],
                         capture_output=True, text=True, timeout=60, check=True).stdout
    assert "sim_target.physics.plant" in json.loads(out)


def _own(cls: type) -> set[str]:
    return set(cls.__dataclass_fields__) - set(ScenarioBase.__dataclass_fields__)


def test_the_two_scenario_views_split_the_keys_exactly() -> None:
    assert PLANT_KEYS == _own(PlantScenarioConfig)
    assert CONTROLLER_KEYS == _own(ScenarioConfig)
    assert not PLANT_KEYS & CONTROLLER_KEYS


def test_a_key_neither_side_knows_is_an_error_on_both(tmp_path) -> None:
    from firmware_py.core.config import ConfigError

    p = tmp_path / "s.yaml"
    base = ("name: s\nduration_s: 1\nreference: {kind: setpoint}\n"
            "metrics: {settle_s: 0, vel_settle_s: 0}\n")
    p.write_text(base + "encodr: {}\n")
    for load in (load_scenario, load_plant_scenario):
        with pytest.raises(ConfigError, match="encodr"):
            load(str(p))
    p.write_text(base + "encoder: {}\n")
    assert load_scenario(str(p)).scenario.name == load_plant_scenario(str(p)).config.name
