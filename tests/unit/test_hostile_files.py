"""Config and weights files that try to hurt: clean errors, no traceback, no hang, no huge
allocation, short messages."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from firmware_py.cli.main import main
from firmware_py.core.config import ConfigError, read_yaml
from firmware_py.daemon.daemon_config import load_daemon_config
from firmware_py.sim.scenario import load_sim_scenario

BASE = ("name: s\nduration_s: 1\nreference: {kind: setpoint}\n"
        "metrics: {settle_s: 0, vel_settle_s: 0}\n")


def _scenario(tmp_path: Path, extra: str) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(BASE + extra)
    return p


def _error(fn) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        fn()
    assert len(str(info.value)) < 400, str(info.value)
    return info.value


@pytest.mark.parametrize("extra, key, fragment", [
    ("control_rate_hz: " + "9" * 400 + "\n", "control_rate_hz", "out of range"),
    ("output_decimation: " + "9" * 400 + "\n", "output_decimation", "out of range"),
    ("start: {velocity: [1e308, 1e308]}\n", "start.velocity[0]", "out of range"),
    ("control_rate_hz: 50:00\n", "control_rate_hz", "must be a number"),
    ("torque: " + "x" * 10000 + "\n", "torque", "not allowed"),
])
def test_bad_values_are_clean_short_errors(tmp_path: Path, extra: str, key: str,
                                           fragment: str) -> None:
    err = _error(lambda: load_sim_scenario(str(_scenario(tmp_path, extra))))
    assert err.key == key and fragment in err.message


@pytest.mark.parametrize("text, fragment", [
    (BASE + "duration_s: 2\n", "duplicate key 'duration_s'"),
    ("a: " + "[" * 1000 + "]" * 1000 + "\n", "nested deeper than"),
    ("a: &a [x,x,x,x,x,x,x,x,x]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [" + ",".join(["*" + chr(97 + i)] * 9) + "]\n"
        for i in range(9)), "aliases"),
])
def test_yaml_bombs_and_duplicates_are_refused(tmp_path: Path, text: str,
                                               fragment: str) -> None:
    p = tmp_path / "f.yaml"
    p.write_text(text)
    err = _error(lambda: read_yaml(p))
    assert fragment in err.message and "line" in err.message


def test_paths_that_are_not_plain_files(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    assert "not a regular file" in _error(lambda: read_yaml(fifo)).message
    zero = tmp_path / "zero.yaml"
    zero.symlink_to("/dev/zero")
    assert "not a regular file" in _error(lambda: read_yaml(zero)).message
    big = tmp_path / "big.yaml"
    big.write_bytes(b"#" * (2 << 20))
    assert "at most" in _error(lambda: read_yaml(big)).message
    assert "NUL" in _error(lambda: load_sim_scenario("bad\x00name")).message


def test_an_empty_daemon_file_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "d.yaml"
    p.write_text("")
    err = _error(lambda: load_daemon_config(p))
    assert err.key == "bus" and "required" in err.message


@pytest.mark.parametrize("kind", ["fifo", "zero", "huge", "missing"])
def test_weights_files_that_are_not_weights(tmp_path: Path, kind: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "w.json"
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "zero":
        p.symlink_to("/dev/zero")
    elif kind == "huge":
        with open(p, "wb") as f:
            f.truncate(100 << 20)  # sparse: 100 MB, nothing allocated to read it
    scen = _scenario(tmp_path, "")
    assert main(["scenario", str(scen), "--load-weights", str(p), "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rbfbot scenario: --load-weights"), err
    if kind != "missing":
        assert main(["weights", "verify", "--dir", str(p)]) == 1
        assert "BAD" in capsys.readouterr().out
