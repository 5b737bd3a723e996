"""The HAL finds out which ODrive firmware line the drives run, and says so.

The drives are the SIL target (:class:`CanTarget`, real time, in a thread of this process)
on a python-can ``virtual`` bus, emulating one line; the HAL (:class:`OdriveCanDrives`) is
configured with one line or the other and connects with ``can.detect_firmware``. A 0.6 drive
answers Get_Version; a 0.5 one does not, and its heartbeat carries trajectory_done in byte 7
bit 7. The thread is stopped and joined whatever the outcome.
"""

from __future__ import annotations

import logging
import threading
import uuid
from collections.abc import Iterator

import can
import pytest
from rig_common import no_leftovers  # noqa: F401 (autouse fixture)

from hal.bus_config import BusConfig, CanSpec
from hal.odrive.can_backend import OdriveCanDrives
from sim_target.frontends.can_target import CanTarget
from sim_target.odrive.target_spec import TargetSpec
from sim_target.physics.spec import load_plant_scenario
from sim_target.target_core import TargetCore

pytestmark = [pytest.mark.realtime]


@pytest.fixture
def drive_line() -> Iterator[object]:
    started: list[tuple[CanTarget, threading.Thread]] = []

    def start(fw: str) -> str:
        channel = f"fw-detect-{uuid.uuid4().hex}"
        core = TargetCore(load_plant_scenario("setpoint"), TargetSpec(), (0, 1), (1, -1), fw)
        target = CanTarget(core, can.Bus(interface="virtual", channel=channel), 0.001,
                           lockstep=False)
        thread = threading.Thread(target=target.run, name=f"sil-{fw}", daemon=True)
        thread.start()
        started.append((target, thread))
        return channel

    yield start
    for target, thread in started:
        target.request_stop()
        thread.join(10.0)
        target.close()


def _hal(channel: str, fw: str) -> OdriveCanDrives:
    cfg = BusConfig(transport="can", node_ids=(0, 1), directions=(1, -1), lockstep=False,
                    odrive_fw=fw, can=CanSpec(interface="virtual", channel=channel,
                                              detect_firmware=True))
    return OdriveCanDrives(cfg, 0.002)


@pytest.mark.parametrize(("drive_fw", "configured"),
                         [("0.6", "0.6"), ("0.6", "0.5"), ("0.5", "0.5"), ("0.5", "0.6")])
def test_detects_the_line_and_warns_on_a_mismatch(
        drive_line: object, drive_fw: str, configured: str,
        caplog: pytest.LogCaptureFixture) -> None:
    channel = drive_line(drive_fw)  # type: ignore[operator]
    drives = _hal(channel, configured)
    try:
        with caplog.at_level(logging.INFO, logger="hal.odrive.can_backend"):
            drives.connect(3.0)
        assert drives.detected_fw == drive_fw
        text = caplog.text
        if drive_fw == configured:
            assert f"ODrive firmware line: {drive_fw}, as configured" in text
        else:
            assert f"the drives run {drive_fw} but the bus file says" in text
        if drive_fw == "0.6":
            assert set(drives.versions) == {0, 1}
            assert "fw 0.6.10" in text or drive_fw != configured
        else:
            assert drives.versions == {}
        if drive_fw == configured:
            assert drives.state.stats.malformed == 0
    finally:
        drives.close()


def test_detection_is_off_by_default(drive_line: object) -> None:
    channel = drive_line("0.6")  # type: ignore[operator]
    drives = OdriveCanDrives(BusConfig(transport="can", node_ids=(0, 1), lockstep=False,
                                       can=CanSpec(interface="virtual", channel=channel)),
                             0.002)
    try:
        drives.connect(3.0)
        assert drives.detected_fw is None and drives.versions == {}
    finally:
        drives.close()
