"""The HAL sets the bus file's ``drive_limits`` on the drives when it arms them.

Why it matters: in torque control an ODrive still limits the torque near its velocity
limit, |tau| <= (vel_limit - |vel|) vel_gain. A factory drive (vel_limit 2 turns/s,
vel_gain 1/6 Nm/(turn/s)) delivers at most 1/3 Nm from standstill, whatever is commanded,
and the input gain identifier would take the shortfall for a heavier robot.

Each test runs the real HAL backend (CAN on a python-can ``virtual`` bus, serial on a real
pty) against the real SIL target front-end with factory drives, in a thread, in lockstep.
"""

from __future__ import annotations

import dataclasses
import threading
import uuid
from collections.abc import Iterator
from contextlib import ExitStack

import can
import pytest
from rig_common import no_leftovers  # noqa: F401 (autouse fixture)

from firmware_py.core.config import ConfigError, build
from hal.bus_config import BusConfig, DriveLimits, load_bus
from hal.factory import open_drives
from hal.interface import WheelDrives
from sim_target.frontends.can_target import CanTarget
from sim_target.frontends.serial_target import SerialTarget
from sim_target.odrive.target_spec import TargetSpec
from sim_target.physics.spec import load_plant_scenario
from sim_target.target_core import TargetCore

pytestmark = pytest.mark.timeout(60)

TORQUE_NM = 0.8  # above the factory limiter's 1/3 Nm at standstill, below the 2 Nm limit
FACTORY_AT_REST_NM = 2.0 / 6.0  # vel_limit 2 turns/s x vel_gain 1/6 Nm/(turn/s)


@pytest.fixture
def stack() -> Iterator[ExitStack]:
    with ExitStack() as s:
        yield s


def factory_target_and_drives(stack: ExitStack, bus_name: str, limits: DriveLimits | None,
                              fw: str = "0.6") -> tuple[TargetCore, WheelDrives]:
    """A SIL target with factory drives of firmware line ``fw`` serving in a thread, and the
    HAL on the shipped bus file ``bus_name`` (its ``drive_limits`` replaced by ``limits``
    when given)."""
    scenario = load_plant_scenario("setpoint")  # starts at rest
    cfg = dataclasses.replace(load_bus(bus_name), odrive_fw=fw)
    if limits is not None:
        cfg = dataclasses.replace(cfg, drive_limits=limits)
    core = TargetCore(scenario, TargetSpec(), cfg.node_ids, cfg.directions, fw=fw)
    target: CanTarget | SerialTarget
    if cfg.transport == "can":
        channel = f"limits-{uuid.uuid4().hex}"
        target_bus = can.Bus(interface="virtual", channel=channel)
        stack.callback(target_bus.shutdown)
        target = CanTarget(core, target_bus, scenario.period_s, lockstep=True)
        cfg = dataclasses.replace(cfg, can=dataclasses.replace(
            cfg.can, interface="virtual", channel=channel))
    else:
        target = SerialTarget(core, None, scenario.period_s, lockstep=True)
        cfg = dataclasses.replace(cfg, serial=dataclasses.replace(
            cfg.serial, port=target.slave_path))
    stack.callback(target.close)
    thread = threading.Thread(target=target.run, name="factory-target", daemon=True)
    thread.start()

    def stop() -> None:
        target.request_stop()
        thread.join(10.0)
        assert not thread.is_alive()

    stack.callback(stop)
    drives = open_drives(cfg, scenario.period_s)
    stack.callback(drives.close)
    return core, drives


def drive_at(drives: WheelDrives, torque_nm: float, cycles: int) -> None:
    for seq in range(cycles):
        drives.send_torques(torque_nm, torque_nm)
        drives.sync(seq)
        assert drives.wait_feedback(0.0, seq, 5.0)


@pytest.mark.parametrize("fw", ["0.6", "0.5"])
@pytest.mark.parametrize("bus_name", ["can_remote", "serial_pty"])
def test_arming_sets_the_limits_and_the_factory_drive_delivers_the_torque(
        stack: ExitStack, bus_name: str, fw: str) -> None:
    """Each firmware line by its own names (serial: the current limit is
    ``motor.config.current_lim`` on 0.5, ``config.motor.current_soft_max`` on 0.6)."""
    core, drives = factory_target_and_drives(stack, bus_name, None, fw)
    assert core.axes[0].config.vel_limit_turns_s == 2.0  # factory
    drives.connect(5.0)
    drives.arm(5.0)
    for ax in core.axes:
        assert ax.config.vel_limit_turns_s == pytest.approx(10.0)
        assert ax.config.current_limit_a == pytest.approx(66.0)
    drive_at(drives, TORQUE_NM, 3)
    for ax in core.axes:
        assert abs(ax.torque_output_nm) == pytest.approx(TORQUE_NM, rel=1e-6)


@pytest.mark.parametrize("bus_name", ["can_remote", "serial_pty"])
def test_without_limits_the_factory_drive_cuts_the_torque(
        stack: ExitStack, bus_name: str) -> None:
    """The same run with ``drive_limits`` 0 and 0: the drive keeps vel_limit 2 turns/s and
    its limiter cuts 0.8 Nm to about 1/3 Nm (what the limits above are for)."""
    core, drives = factory_target_and_drives(stack, bus_name, DriveLimits())
    drives.connect(5.0)
    drives.arm(5.0)
    drive_at(drives, TORQUE_NM, 3)
    for ax in core.axes:
        assert ax.config.vel_limit_turns_s == 2.0
        assert abs(ax.torque_output_nm) < FACTORY_AT_REST_NM + 0.01


@pytest.mark.parametrize(("data", "key"), [
    ({"vel_limit_turns_s": 10.0}, "drive_limits.current_limit_a"),
    ({"current_limit_a": 20.0}, "drive_limits.vel_limit_turns_s"),
    ({"vel_limit_turns_s": -1.0, "current_limit_a": 20.0}, "drive_limits.vel_limit_turns_s"),
])
def test_half_a_limit_pair_is_a_config_error_naming_the_key(data: dict[str, float],
                                                             key: str) -> None:
    with pytest.raises(ConfigError) as info:
        build(BusConfig, {"drive_limits": data}, "bus.yaml")
    assert info.value.key == key
    assert "bus.yaml" in str(info.value)
