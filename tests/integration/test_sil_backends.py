"""The same scenario in-process, over CAN (cross-process, lockstep) and over a pty serial
link (lockstep): the metrics agree.

What differs between them, and why the tolerance is 5 %: the buses carry float32 (the
in-process backend passes float64), and the CAN/serial runs start after the drives'
arm sequence (no simulated time passes: lockstep time only moves on SYNC / `y`).
"""

from __future__ import annotations

import pytest

from firmware_py.sil.harness import run_sil
from firmware_py.sim.runner import run_scenario
from firmware_py.sim.scenario import load_sim_scenario
from hal.bus_config import load_bus

SCENARIO = "lemniscate_short"
KEYS = ("rms_pos_err_m", "rms_pos_err_after_settle_m", "peak_torque_nm", "rms_torque_nm",
        "rms_vel_err_m_s")


@pytest.fixture(scope="module")
def inprocess():
    return run_scenario(load_sim_scenario(SCENARIO)).summary


@pytest.mark.parametrize("transport, bus_name", [("can", "can_remote"), ("serial", "serial_pty")])
def test_sil_lockstep_matches_inprocess(inprocess, transport, bus_name):
    from firmware_py.core.config import resolve

    bus_path = str(resolve(bus_name, "bus"))
    r = run_sil(load_sim_scenario(SCENARIO), SCENARIO, load_bus(bus_path), bus_path)
    s = r.summary
    assert s["transport"] == transport
    assert s["drive_stats"]["timeouts"] == 0
    assert s["drive_stats"]["malformed"] == 0
    for k in KEYS:
        assert s[k] == pytest.approx(inprocess[k], rel=0.05), k
    assert s["rms_pos_err_after_settle_m"] < 0.02


#: What this module needs (see the markers in pyproject.toml).
pytestmark = [pytest.mark.subprocess, pytest.mark.slow]
