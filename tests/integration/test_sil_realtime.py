"""Real time over CAN and serial: the 20 s lemniscate on the wall clock meets issue 2's bars.

The plant integrates on the target's wall clock and the controller runs on absolute
deadlines (``run_loop(realtime=True)``), each in its own process, over the cross-process
virtual CAN bus or a pty. The bars are the lemniscate bars of the control core (RMS position
error after the settle time < 2 cm, v error < 0.01 m/s, w error < 0.05 rad/s, peak torque
<= 1 Nm with a 2 Nm limit), not loosened: on this machine the measured period stays within
a few percent of 1 ms and the figures are within 10 % of the lockstep run's (README, "SIL").
What the loop's timing may cost is bounded separately: at most 5 % of the cycles lost to
overruns.

The socketcan test runs the same lockstep scenario over vcan0 where the kernel has it; it
skips with the reason on machines without AF_CAN or without a vcan0 interface.
"""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from firmware_py.core.config import resolve
from firmware_py.sil.harness import run_sil
from firmware_py.sim.scenario import load_sim_scenario
from hal.bus_config import load_bus

SCENARIO = "lemniscate_short"


def _bars(s: dict) -> None:
    assert s["rms_pos_err_after_settle_m"] < 0.02, s
    assert s["rms_vel_err_m_s"] < 0.01, s
    assert s["rms_angvel_err_rad_s"] < 0.05, s
    assert s["peak_torque_nm"] <= 1.0, s


@pytest.mark.parametrize("bus_name", ["can_remote", "serial_pty"])
def test_realtime_lemniscate_meets_the_bars(bus_name: str) -> None:
    bus_path = str(resolve(bus_name, "bus"))
    res = load_sim_scenario(SCENARIO)
    r = run_sil(res, SCENARIO, load_bus(bus_path), bus_path, realtime=True)
    s = r.summary
    cycles = round(res.scenario.duration_s / res.period_s)
    assert s["realtime"] is True
    assert s["overruns"] <= 0.05 * cycles, s["period_ms"]
    # every cycle is either run or counted as skipped (how many are skipped depends on the
    # machine's load, so that is a figure, not a bar: the bench measures it)
    assert abs(r.data.shape[0] + s["missed_cycles"] - cycles) <= 1, (r.data.shape, s)
    # absolute deadlines, phase kept: the periods of the cycles that ran add up to the run's
    # duration, however many were skipped
    total_ms = s["period_ms"]["mean"] * (r.data.shape[0] - 1)
    assert total_ms == pytest.approx(res.scenario.duration_s * 1e3, rel=0.01), s["period_ms"]
    stats = s["drive_stats"]
    assert stats["malformed"] == 0 and stats["bus_errors"] == 0
    assert stats["received"] >= 2 * 0.9 * cycles  # two encoder estimates per period
    _bars(s)


def _vcan0_missing() -> str | None:
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return f"the kernel has no CAN sockets (AF_CAN: {exc})"
    if not Path("/sys/class/net/vcan0").exists():
        return ("no vcan0 interface (sudo modprobe vcan && sudo ip link add dev vcan0 "
                "type vcan && sudo ip link set up vcan0)")
    return None


@pytest.mark.skipif(_vcan0_missing() is not None, reason=str(_vcan0_missing()))
def test_lockstep_over_socketcan_vcan0(tmp_path: Path) -> None:
    text = resolve("socketcan", "bus").read_text()
    text = text.replace("channel: can0", "channel: vcan0").replace("lockstep: false",
                                                                     "lockstep: true")
    bus_path = tmp_path / "vcan0.yaml"
    bus_path.write_text(text)
    r = run_sil(load_sim_scenario(SCENARIO), SCENARIO, load_bus(str(bus_path)), str(bus_path))
    assert r.summary["transport"] == "can"
    assert r.summary["drive_stats"]["timeouts"] == 0
    _bars(r.summary)


#: What this module needs (see the markers in pyproject.toml).
pytestmark = [pytest.mark.subprocess, pytest.mark.realtime, pytest.mark.slow]
