"""Configuration errors (firmware_py.core.config, firmware_py.scenario.spec): every bad file raises
ConfigError naming the file, the dotted key and what is allowed; every shipped file loads.

The bad files are the shipped ones, loaded, changed in one place and written to tmp_path.
A scenario refers to its controller and robot files by name or path, so a changed
controller or robot file is reached through a scenario that points at it.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from firmware_py.control.stack import ControllerConfig
from firmware_py.core.config import CONFIG_DIR, ConfigError, load, read_yaml
from firmware_py.core.robot import RobotParams
from firmware_py.scenario.spec import load_controller, load_robot
from firmware_py.sim.scenario import load_sim_scenario

SCENARIO = CONFIG_DIR / "scenario" / "lemniscate.yaml"
CONTROLLER = CONFIG_DIR / "controller" / "default.yaml"
ROBOT = CONFIG_DIR / "robot" / "paper.yaml"


def _base(path: Path) -> dict[str, Any]:
    with open(path, encoding="utf-8") as fh:
        return yaml.safe_load(fh)


def _write(tmp_path: Path, name: str, data: Any) -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


def _expect(fn: Callable[[], object], path: Path, key: str, *fragments: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        fn()
    err = info.value
    text = str(err)
    assert str(path) in text, text
    assert err.source == str(path)
    assert err.key == key, text
    assert (f": {key}: " in text) if key else (text == f"{path}: {err.message}"), text
    assert "<top>" not in text
    for frag in fragments:
        assert frag in text, (frag, text)
    return err


def _scenario_with(tmp_path: Path, change: Callable[[dict[str, Any]], None]) -> Path:
    data = copy.deepcopy(_base(SCENARIO))
    change(data)
    return _write(tmp_path, "scenario.yaml", data)


def _controller_scenario(tmp_path: Path, change: Callable[[dict[str, Any]], None]) -> Path:
    """A scenario pointing at a changed copy of the default controller; returns that copy."""
    data = copy.deepcopy(_base(CONTROLLER))
    change(data)
    ctrl = _write(tmp_path, "controller.yaml", data)
    _scenario_with(tmp_path, lambda d: d.__setitem__("controller", str(ctrl)))
    return ctrl


# --- the unchanged copies load: the failures below come from the one change ---------------


def test_unchanged_copies_load(tmp_path: Path) -> None:
    ctrl = _controller_scenario(tmp_path, lambda d: None)
    res = load_sim_scenario(str(tmp_path / "scenario.yaml"))
    assert res.controller.rbf.learning_rate == load(ControllerConfig, ctrl).rbf.learning_rate
    assert res.scenario.reference.kind == "lemniscate"
    assert res.source == str(tmp_path / "scenario.yaml")


# --- unknown keys -----------------------------------------------------------------------------


def test_unknown_top_level_key(tmp_path: Path) -> None:
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("duraton_s", 5))
    _expect(lambda: load_sim_scenario(str(p)), p, "duraton_s", "unknown key", "'duration_s'",
            "'reference'")


def test_unknown_nested_key(tmp_path: Path) -> None:
    p = _scenario_with(tmp_path, lambda d: d["reference"].__setitem__("amplitude", 2.0))
    _expect(lambda: load_sim_scenario(str(p)), p, "reference.amplitude", "unknown key",
            "'amplitude_m'", "'period_s'")


def test_unknown_key_in_the_controller_file(tmp_path: Path) -> None:
    ctrl = _controller_scenario(tmp_path, lambda d: d["rbf"].__setitem__("learning_rat", 1.0))
    _expect(lambda: load_sim_scenario(str(tmp_path / "scenario.yaml")), ctrl, "rbf.learning_rat",
            "unknown key", "'learning_rate'")


def test_unknown_key_in_an_event(tmp_path: Path) -> None:
    def change(d: dict[str, Any]) -> None:
        d["events"] = [{"at_s": 10.0, "kind": "force", "magnitude_n": 5.0, "colour": "red"}]

    p = _scenario_with(tmp_path, change)
    _expect(lambda: load_sim_scenario(str(p)), p, "events[0].colour", "unknown key", "'kind'")


# --- wrong types ------------------------------------------------------------------------------


@pytest.mark.parametrize(("key", "value", "fragment"), [
    ("learning_rate", "fast", "must be a number"),
    ("learning_rate", True, "must be a number"),
    ("paper_sign", "yes", "must be true or false"),
    ("gain_k", 1.5, "must be a list"),
    ("gain_k", [1.5], "must be a list of 2 items"),
    ("centres", [[0.0, 0.0], ["a", 1.0]], "must be a number"),
])
def test_wrong_type_in_the_controller_file(tmp_path: Path, key: str, value: Any,
                                           fragment: str) -> None:
    ctrl = _controller_scenario(tmp_path, lambda d: d["rbf"].__setitem__(key, value))
    dotted = "rbf.centres[1][0]" if key == "centres" else f"rbf.{key}"
    _expect(lambda: load_sim_scenario(str(tmp_path / "scenario.yaml")), ctrl, dotted, fragment)


def test_wrong_type_in_the_scenario(tmp_path: Path) -> None:
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("duration_s", "long"))
    _expect(lambda: load_sim_scenario(str(p)), p, "duration_s", "must be a number", "'long'")
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("output_decimation", 2.5))
    _expect(lambda: load_sim_scenario(str(p)), p, "output_decimation", "must be an integer")
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("reference", "lemniscate"))
    _expect(lambda: load_sim_scenario(str(p)), p, "reference", "must be a mapping")
    p = _scenario_with(tmp_path, lambda d: d["start"].__setitem__("pose", [1.0, 3.0]))
    _expect(lambda: load_sim_scenario(str(p)), p, "start.pose", "list of 3 items")
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("events", {"at_s": 1.0}))
    _expect(lambda: load_sim_scenario(str(p)), p, "events", "must be a list")


# --- out of range -----------------------------------------------------------------------------


def test_out_of_range_in_the_controller_file(tmp_path: Path) -> None:
    ctrl = _controller_scenario(tmp_path, lambda d: d["rbf"].__setitem__("learning_rate", -1.0))
    _expect(lambda: load_sim_scenario(str(tmp_path / "scenario.yaml")), ctrl, "rbf.learning_rate",
            "-1.0", "out of range", "allowed [0.0, 1000000.0]")
    ctrl = _controller_scenario(tmp_path, lambda d: d["rbf"].__setitem__("sigma", 1e4))
    _expect(lambda: load_sim_scenario(str(tmp_path / "scenario.yaml")), ctrl, "rbf.sigma",
            "out of range", "allowed [0.0, 1000.0]")
    ctrl = _controller_scenario(tmp_path, lambda d: d["rbf"].__setitem__("widths", [0.3, 0.0]))
    _expect(lambda: load_sim_scenario(str(tmp_path / "scenario.yaml")), ctrl, "rbf.widths[1]",
            "must be > 0")
    ctrl = _controller_scenario(tmp_path,
                                lambda d: d["positioning_pd"].__setitem__("ks", 1000.0))
    _expect(lambda: load_sim_scenario(str(tmp_path / "scenario.yaml")), ctrl, "positioning_pd.ks",
            "allowed [0.0, 100.0]")


def test_out_of_range_in_the_scenario(tmp_path: Path) -> None:
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("duration_s", 0))
    # an open bound is shown as open
    _expect(lambda: load_sim_scenario(str(p)), p, "duration_s", "out of range",
            "allowed (0.0, 100000.0]")
    p = _scenario_with(tmp_path, lambda d: d["reference"].__setitem__("period_s", -5.0))
    _expect(lambda: load_sim_scenario(str(p)), p, "reference.period_s", "allowed (0.0, 100000.0]")
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("control_rate_hz", 50000.0))
    _expect(lambda: load_sim_scenario(str(p)), p, "control_rate_hz", "allowed [1.0, 20000.0]")
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("plant", {"substeps": 0}))
    _expect(lambda: load_sim_scenario(str(p)), p, "plant.substeps", "allowed [1, 1000]")


def test_non_finite_number(tmp_path: Path) -> None:
    p = tmp_path / "scenario.yaml"
    text = SCENARIO.read_text(encoding="utf-8").replace("duration_s: 120", "duration_s: .nan")
    assert ".nan" in text
    p.write_text(text, encoding="utf-8")
    _expect(lambda: load_sim_scenario(str(p)), p, "duration_s", "finite")


def test_event_after_the_end_of_the_run(tmp_path: Path) -> None:
    def change(d: dict[str, Any]) -> None:
        d["events"] = [{"at_s": 10.0, "kind": "force", "magnitude_n": 5.0},
                       {"at_s": 500.0, "kind": "force", "magnitude_n": 5.0}]

    p = _scenario_with(tmp_path, change)
    _expect(lambda: load_sim_scenario(str(p)), p, "events[1].at_s", "after the end",
            "allowed [0, 120.0]")


def test_out_of_range_in_the_robot_file(tmp_path: Path) -> None:
    robot = _base(ROBOT)
    robot["mass_kg"] = -5.0
    rp = _write(tmp_path, "robot.yaml", robot)
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("true_robot", str(rp)))
    _expect(lambda: load_sim_scenario(str(p)), rp, "mass_kg", "out of range",
            "allowed (0.0, 1000.0]")
    _expect(lambda: load_robot(str(rp)), rp, "mass_kg", "allowed (0.0, 1000.0]")


def test_zero_yaw_inertia_is_rejected(tmp_path: Path) -> None:
    robot = _base(ROBOT)
    # the lower bound is open: A - B = (I_A + M d^2) r^2/(2 R^2) + I0 must stay > 0
    robot["yaw_inertia_kgm2"] = 0.0
    rp = _write(tmp_path, "robot.yaml", robot)
    _expect(lambda: load_robot(str(rp)), rp, "yaw_inertia_kgm2", "(0.0, 100.0]")


# --- bad choices ------------------------------------------------------------------------------


def test_bad_event_kind(tmp_path: Path) -> None:
    def change(d: dict[str, Any]) -> None:
        d["events"] = [{"at_s": 10.0, "kind": "shove", "magnitude_n": 5.0}]

    p = _scenario_with(tmp_path, change)
    _expect(lambda: load_sim_scenario(str(p)), p, "events[0].kind", "'shove'", "not allowed",
            "['force', 'wheel_torque', 'payload']")


def test_bad_reference_kind(tmp_path: Path) -> None:
    p = _scenario_with(tmp_path, lambda d: d["reference"].__setitem__("kind", "spiral"))
    _expect(lambda: load_sim_scenario(str(p)), p, "reference.kind", "'spiral'",
            "['setpoint', 'lemniscate', 'lemniscate_bernoulli', 'sinusoid', 'circle']")


def test_bad_law_choices(tmp_path: Path) -> None:
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("torque", "lqr"))
    _expect(lambda: load_sim_scenario(str(p)), p, "torque", "'lqr'", "['', 'rbf', 'pd', 'ct']")
    ctrl = _controller_scenario(tmp_path, lambda d: d["pd"].__setitem__("form", "printed"))
    _expect(lambda: load_sim_scenario(str(tmp_path / "scenario.yaml")), ctrl, "pd.form",
            "['stable', 'literal']")
    ctrl = _controller_scenario(tmp_path, lambda d: d.__setitem__("kinematic", "pure_pursuit"))
    _expect(lambda: load_sim_scenario(str(tmp_path / "scenario.yaml")), ctrl, "kinematic",
            "['kanayama', 'positioning_pd']")


def test_event_validation(tmp_path: Path) -> None:
    def empty_payload(d: dict[str, Any]) -> None:
        d["events"] = [{"at_s": 10.0, "kind": "payload"}]

    p = _scenario_with(tmp_path, empty_payload)
    _expect(lambda: load_sim_scenario(str(p)), p, "events[0]", "mass_kg or inertia_kgm2")

    def zero_pulse(d: dict[str, Any]) -> None:
        d["events"] = [{"at_s": 10.0, "kind": "force", "magnitude_n": 5.0, "duration_s": 0.0}]

    p = _scenario_with(tmp_path, zero_pulse)
    _expect(lambda: load_sim_scenario(str(p)), p, "events[0].duration_s", "> 0")


# --- missing keys -----------------------------------------------------------------------------


def test_missing_required_key(tmp_path: Path) -> None:
    p = _scenario_with(tmp_path, lambda d: d.pop("name"))
    _expect(lambda: load_sim_scenario(str(p)), p, "name", "required key is missing")
    p = _scenario_with(tmp_path, lambda d: d["reference"].pop("kind"))
    _expect(lambda: load_sim_scenario(str(p)), p, "reference.kind", "required key is missing")

    def no_at(d: dict[str, Any]) -> None:
        d["events"] = [{"at_s": 1.0, "kind": "force", "magnitude_n": 1.0},
                       {"kind": "force", "magnitude_n": 1.0}]

    p = _scenario_with(tmp_path, no_at)
    _expect(lambda: load_sim_scenario(str(p)), p, "events[1].at_s", "required key is missing")


# --- unreadable files -------------------------------------------------------------------------


def test_bad_yaml_syntax(tmp_path: Path) -> None:
    p = tmp_path / "scenario.yaml"
    p.write_text("name: broken\nreference: {kind: lemniscate, period_s: [60\n", encoding="utf-8")
    err = _expect(lambda: load_sim_scenario(str(p)), p, "", "invalid YAML")
    assert str(err).startswith(f"{p}: invalid YAML")
    assert "line" in str(err)  # the parser's position is passed on


def test_top_level_not_a_mapping(tmp_path: Path) -> None:
    p = tmp_path / "scenario.yaml"
    p.write_text("- just\n- a list\n", encoding="utf-8")
    _expect(lambda: load_sim_scenario(str(p)), p, "", "top level must be a mapping", "list")


def test_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "nope.yaml"
    _expect(lambda: load_sim_scenario(str(p)), p, "", "cannot read file")
    _expect(lambda: read_yaml(p), p, "", "cannot read file")


def test_unknown_scenario_name_lists_the_known_ones() -> None:
    missing = CONFIG_DIR / "scenario" / "no_such_scenario.yaml"
    _expect(lambda: load_sim_scenario("no_such_scenario"), missing, "", "no such scenario",
            "'lemniscate'")


def test_missing_referenced_controller_file(tmp_path: Path) -> None:
    gone = tmp_path / "gone.yaml"
    p = _scenario_with(tmp_path, lambda d: d.__setitem__("controller", str(gone)))
    _expect(lambda: load_sim_scenario(str(p)), gone, "", "cannot read file")


def test_unknown_non_string_key(tmp_path: Path) -> None:
    p = tmp_path / "scenario.yaml"
    p.write_text(SCENARIO.read_text(encoding="utf-8") + "1: x\nbogus: y\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_sim_scenario(str(p))
    assert info.value.source == str(p)
    assert info.value.key in ("1", "bogus")
    assert "unknown key" in str(info.value)


def test_file_not_utf8(tmp_path: Path) -> None:
    p = tmp_path / "scenario.yaml"
    p.write_bytes(b"name: caf\xe9\n")
    _expect(lambda: load_sim_scenario(str(p)), p, "")


# --- every shipped file loads -----------------------------------------------------------------


def _shipped(kind: str) -> list[Path]:
    return sorted((CONFIG_DIR / kind).glob("*.yaml"))


def test_there_are_shipped_files() -> None:
    assert ROBOT in _shipped("robot")
    assert CONTROLLER in _shipped("controller")
    assert SCENARIO in _shipped("scenario")


@pytest.mark.parametrize("path", _shipped("robot"), ids=lambda p: p.name)
def test_shipped_robot_loads(path: Path) -> None:
    robot = load(RobotParams, path)
    assert robot == load_robot(path.stem)
    assert robot.coeff_a - robot.coeff_b > 0.0


@pytest.mark.parametrize("path", _shipped("controller"), ids=lambda p: p.name)
def test_shipped_controller_loads(path: Path) -> None:
    ctrl = load(ControllerConfig, path)
    assert ctrl == load_controller(path.stem)


@pytest.mark.parametrize("path", _shipped("scenario"), ids=lambda p: p.name)
def test_shipped_scenario_loads(path: Path) -> None:
    res = load_sim_scenario(path.stem)
    assert res.scenario.duration_s > 0.0
    assert res.source == str(path)
    assert load_sim_scenario(str(path)).scenario == res.scenario
