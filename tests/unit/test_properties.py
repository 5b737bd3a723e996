"""Property tests (hypothesis): whatever bytes arrive, only the documented typed errors
come out of the config loader, the command parser and the weights loader."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_py.core.config import ConfigError, build, read_yaml
from firmware_py.daemon.command_socket import RequestError, parse_request
from firmware_py.daemon.daemon_config import DaemonConfig
from firmware_py.persistence import weights_file
from firmware_py.scenario.spec import ScenarioConfig

pytestmark = pytest.mark.timeout(300)

SETTINGS = settings(max_examples=300, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=20),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=12), kids,
                                                              max_size=4),
    max_leaves=20)

YAML_PIECES = st.sampled_from(["name: x\n", "duration_s: 1\n", "reference: {kind: setpoint}\n",
                               "a: &a [1, 2]\n", "b: *a\n", "- 1\n", "{", "}", "[", "]",
                               "50:00", "1e400", "!!python/object:os.system\n", "\t", ": ",
                               "0x1F", "~", "'", '"', "\x00", "rate_hz: 10**400\n",
                               "start: {velocity: [1e308, 1e308]}\n", "duration_s: 2\n"])


@SETTINGS
@given(st.lists(YAML_PIECES, max_size=12).map("".join) | st.text(max_size=200))
def test_yaml_files_give_config_errors_only(tmp_path: Path, text: str) -> None:
    p = tmp_path / "f.yaml"
    p.write_bytes(text.encode("utf-8", "replace"))
    for cls in (ScenarioConfig, DaemonConfig):
        try:
            build(cls, read_yaml(p), str(p))
        except ConfigError as exc:
            assert len(str(exc)) < 2000


@SETTINGS
@given(json_values)
def test_config_build_gives_config_errors_only(data: object) -> None:
    for cls in (ScenarioConfig, DaemonConfig):
        try:
            build(cls, data if isinstance(data, dict) else {"x": data}, "<fuzz>")
        except ConfigError:
            pass


@SETTINGS
@given(st.binary(max_size=300) | json_values.map(lambda v: json.dumps(v).encode())
       | st.dictionaries(st.sampled_from(["cmd", "x", "y", "scenario", "reference", "pose"]),
                         json_values | st.sampled_from(["goto", "follow", "rearm", "status"]),
                         max_size=4).map(lambda d: json.dumps(d).encode()))
def test_command_lines_give_request_errors_only(line: bytes) -> None:
    try:
        parse_request(line)
    except RequestError:
        pass


@SETTINGS
@given(st.binary(max_size=400) | json_values.map(lambda v: json.dumps(v).encode()))
def test_weights_bytes_give_weights_errors_only(data: bytes) -> None:
    try:
        weights_file.loads(data, source="<fuzz>")
    except weights_file.WeightsError:
        pass


@SETTINGS
@given(st.data())
def test_weights_with_a_flipped_byte_are_refused(data: st.DataObject) -> None:
    w = weights_file.RbfWeights.create([[0.5, -0.25]] * 3, [[0.0, 1.0]] * 3, [0.3, 1.0],
                                       "fp", update_count=7, now=1.7e9)
    blob = bytearray(weights_file.dumps(w))
    i = data.draw(st.integers(0, len(blob) - 1))
    bit = data.draw(st.integers(0, 7))
    blob[i] ^= 1 << bit
    try:
        back = weights_file.loads(bytes(blob), source="<flip>")
    except weights_file.WeightsError:
        return
    assert back.identical(w)  # only a flip that changed nothing that counts may pass
