"""Tests of the ODrive ASCII backend against a scripted fake drive on a real pty pair.

The backend opens the slave side of ``os.openpty()`` by its device path; the fake drive reads
and writes the master fd from a thread, splitting lines with the codec's LineReader and
answering like an ODrive: no reply to ``c``/``w``/``sc``/``y``, one line per ``f``/``r``, with
a checksum iff the request carried one.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty
from collections.abc import Iterator
from contextlib import closing

import pytest
from rig_common import no_leftovers, stop_thread  # noqa: F401 (autouse fixture)

from hal.bus_config import BusConfig, SerialSpec
from hal.errors import BusError, DriveArmError, DriveConnectError
from hal.factory import open_drives
from hal.odrive import ascii_codec as a
from hal.odrive.serial_backend import OdriveSerialDrives

DT = 0.01
IDLE, CLOSED_LOOP = 1, 8
WATCHDOG = 0x0100_0000


def script_pos(seq: int, axis: int) -> float:
    """Position [turns] the fake reports for ``axis`` after ``y seq`` (-1: before any)."""
    return round(0.25 * (seq + 1) * (axis + 1) + 0.5, 6)


def script_vel(seq: int, axis: int) -> float:
    return round(-0.125 * (seq + 1) + axis, 6)


STATUS = ["r axis0.current_state", "r axis0.active_errors", "r axis1.current_state",
          "r axis1.active_errors"]


def arm_lines(axis: int) -> list[str]:
    return [f"w axis{axis}.config.watchdog_timeout 0.1", f"w axis{axis}.config.enable_watchdog 1",
            f"w axis{axis}.controller.config.control_mode 1",
            f"w axis{axis}.controller.config.input_mode 1", "sc",
            f"w axis{axis}.requested_state 8"]


class FakeSerialDrive:
    """A two-axis ODrive on the master side of a pty, answering from a thread."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.reader = a.LineReader(parse=a.parse_command)
        self.state = [IDLE, IDLE]
        self.errors = [0, 0]
        self.sticky_errors = [0, 0]
        self.seq = -1
        self.raw = bytearray()
        self.lines: list[a.Line] = []
        self.mute = False
        self.noise_before_feedback = False
        self.corrupt_feedback_axis: int | None = None
        self.unchecked_feedback = False
        self.vbus = 24.0
        #: Answer the Iq property as a board without it does.
        self.no_iq = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-serial-drive", daemon=True)

    def start(self) -> FakeSerialDrive:
        self._thread.start()
        return self

    def stop(self) -> None:
        stop_thread(self._stop, self._thread)

    def texts(self) -> list[str]:
        with self._lock:
            return [line.text for line in self.lines]

    def wait_lines(self, n: int, timeout_s: float = 5.0) -> list[str]:
        deadline = time.monotonic() + timeout_s
        while len(self.texts()) < n:
            assert time.monotonic() < deadline, f"fake got {self.texts()!r}, wanted {n} lines"
            time.sleep(0.001)
        return self.texts()

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.fd], [], [], 0.005)
            if not r:
                continue
            try:
                data = os.read(self.fd, 4096)
            except OSError:  # EIO once the slave side is closed
                time.sleep(0.001)
                continue
            with self._lock:
                self.raw += data
            for line in self.reader.feed(data):
                with self._lock:
                    self.lines.append(line)
                self._answer(line)

    def _reply(self, text: str, checksummed: bool) -> None:
        os.write(self.fd, a.frame_reply(text, checksummed))

    def _answer(self, line: a.Line) -> None:
        cmd = line.value
        if self.mute or cmd is None:
            return
        if isinstance(cmd, a.WriteProperty):
            axis = int(cmd.name[4])
            if cmd.name.endswith("requested_state"):
                want = int(cmd.value)
                self.state[axis] = IDLE if want == CLOSED_LOOP and self.errors[axis] else want
        elif isinstance(cmd, a.ClearErrors):
            self.errors = list(self.sticky_errors)
        elif isinstance(cmd, a.Sync):
            self.seq = cmd.seq
        elif isinstance(cmd, a.ReadProperty) and cmd.name in ("vbus_voltage", "ibus"):
            self._reply(a.format_property_reply(self.vbus if cmd.name == "vbus_voltage"
                                                else 1.25), line.checksummed)
        elif isinstance(cmd, a.ReadProperty) and cmd.name.endswith("Iq_measured"):
            self._reply(a.REPLY_INVALID_PROPERTY if self.no_iq
                        else a.format_property_reply(3.5 + int(cmd.name[4])), line.checksummed)
        elif isinstance(cmd, a.ReadProperty):
            axis, prop = int(cmd.name[4]), cmd.name[6:]
            value = {"current_state": self.state[axis], "active_errors": self.errors[axis]}
            text = str(value[prop]) if prop in value else a.REPLY_INVALID_PROPERTY
            self._reply(text, line.checksummed)
        elif isinstance(cmd, a.FeedbackRequest):
            ax = cmd.axis
            text = a.format_feedback_reply(script_pos(self.seq, ax), script_vel(self.seq, ax))
            if self.noise_before_feedback:
                os.write(self.fd, b"\x00\xfe\xffjunk\r\n")  # garbage
                os.write(self.fd, b"%s*%d\r\n" % (b"9.0 9.0", a.checksum(b"9.0 9.0") ^ 1))
            if self.corrupt_feedback_axis == ax:
                good = a.checksum(text.encode())
                os.write(self.fd, b"%s*%d\r\n" % (text.encode(), (good + 1) % 256))
            elif self.unchecked_feedback:
                self._reply(text, False)
            else:
                self._reply(text, line.checksummed)


class PtyRig:
    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.fake = FakeSerialDrive(self.master)
        self.drives: list[OdriveSerialDrives] = []

    def open(self, *, lockstep: bool = True, checksums: bool = True, reply_timeout_s: float = 0.5,
             status_poll_every: int = 50) -> OdriveSerialDrives:
        cfg = BusConfig(transport="serial", node_ids=(0, 1), directions=(1, -1),
                        lockstep=lockstep,
                        serial=SerialSpec(port=self.path, baudrate=921_600, checksums=checksums,
                                          reply_timeout_s=reply_timeout_s))
        d = OdriveSerialDrives(cfg, DT, status_poll_every=status_poll_every)
        self.drives.append(d)
        return d

    def close(self) -> None:
        try:
            for d in self.drives:
                d.close()
        finally:
            try:
                self.fake.stop()
            finally:
                os.close(self.master)
                os.close(self.slave)


@pytest.fixture
def rig() -> Iterator[PtyRig]:
    with closing(PtyRig()) as r:
        yield r


def armed(rig: PtyRig, **kw: object) -> OdriveSerialDrives:
    d = rig.open(**kw)  # type: ignore[arg-type]
    rig.fake.start()
    d.connect(2.0)
    d.arm(2.0)
    return d


# --------------------------------------------------------------------------- connect / arm


def test_arm_sequence_checksummed_lines(rig: PtyRig) -> None:
    d = armed(rig)
    expected = STATUS + arm_lines(0) + arm_lines(1) + STATUS
    assert rig.fake.wait_lines(len(expected)) == expected
    assert bytes(rig.fake.raw) == b"".join(a.frame_line(t, True) for t in expected)
    assert all(line.checksummed for line in rig.fake.lines)
    assert d.armed
    assert [s.axis_state for s in d.state.status] == [CLOSED_LOOP, CLOSED_LOOP]
    st = d.state.stats
    assert (st.sent, st.received, st.malformed, st.timeouts) == (len(expected), 8, 0, 0)


def test_lines_without_checksums(rig: PtyRig) -> None:
    d = armed(rig, checksums=False)
    d.send_torques(0.5, 0.5)
    rig.fake.wait_lines(2 * len(STATUS) + len(arm_lines(0)) + len(arm_lines(1)) + 2)
    assert not any(line.checksummed for line in rig.fake.lines)
    assert bytes(rig.fake.raw).endswith(b"c 0 0.5\nc 1 -0.5\n")


def test_connect_timeout_when_silent(rig: PtyRig) -> None:
    d = rig.open(reply_timeout_s=0.05)
    rig.fake.mute = True
    rig.fake.start()
    with pytest.raises(DriveConnectError, match="right drive .* and left drive"):
        d.connect(0.3)
    assert d.state.stats.timeouts >= 2


def test_arm_failure_reports_drive_and_error_bits(rig: PtyRig) -> None:
    rig.fake.sticky_errors = [0, WATCHDOG]
    rig.fake.errors = [0, WATCHDOG]
    d = rig.open()
    rig.fake.start()
    d.connect(2.0)
    with pytest.raises(DriveArmError) as ei:
        d.arm(0.1)
    text = str(ei.value)
    assert "left drive (node 1)" in text and "0x01000000" in text
    assert "WATCHDOG_TIMER_EXPIRED" in text and "right drive" not in text
    assert not d.armed


# --------------------------------------------------------------------------- cycles


def test_lockstep_torque_sync_feedback(rig: PtyRig) -> None:
    d = armed(rig, status_poll_every=3)
    n0 = len(rig.fake.wait_lines(16))
    fb = d.state.feedback
    for k in range(4):
        assert d.wait_feedback(k * DT, k, 2.0)
        seq = k - 1
        assert (fb[0].pos_turns, fb[0].vel_turns_s) == (script_pos(seq, 0), script_vel(seq, 0))
        assert (fb[1].pos_turns, fb[1].vel_turns_s) == (-script_pos(seq, 1),
                                                        -script_vel(seq, 1))
        assert fb[0].stamp_s == fb[1].stamp_s == k * DT
        d.send_torques(0.5 * k, 0.25)
        d.sync(k)
    assert d.wait_feedback(4 * DT, 4, 2.0)
    expected = ["f 0", "f 1"]  # k = 0: no sync yet, so wait_feedback asks itself
    for k in range(4):
        expected += [f"c 0 {a.format_torque(0, 0.5 * k).split()[2]}", "c 1 -0.25", f"y {k}",
                     "f 0", "f 1"]
        if k + 2 == 3:  # every 3rd query batch also reads the status
            expected += STATUS
    got = rig.fake.wait_lines(n0 + len(expected))[n0:]
    assert got == expected
    assert fb[1].pos_turns == -script_pos(3, 1)
    st = d.state.stats
    assert (st.malformed, st.dropped, st.timeouts) == (0, 0, 0)
    assert [s.axis_state for s in d.state.status] == [CLOSED_LOOP, CLOSED_LOOP]


def test_realtime_mode_asks_for_feedback(rig: PtyRig) -> None:
    d = armed(rig, lockstep=False)
    n0 = len(rig.fake.wait_lines(16))
    assert d.wait_feedback(0.0, 0, 2.0)
    d.send_torques(0.1, 0.1)
    d.sync(0)  # real time: no y line
    assert d.wait_feedback(DT, 1, 2.0)
    d.poll(2 * DT)  # sends the next queries without waiting
    got = rig.fake.wait_lines(n0 + 8)[n0:]
    assert got == ["f 0", "f 1", "c 0 0.1", "c 1 -0.1", "f 0", "f 1", "f 0", "f 1"]
    assert d.state.feedback[0].pos_turns == script_pos(-1, 0)


def test_disarm_lines(rig: PtyRig) -> None:
    d = armed(rig)
    n0 = len(rig.fake.wait_lines(16))
    d.send_torques(0.2, 0.2)
    d.disarm()
    d.estop()
    got = rig.fake.wait_lines(n0 + 8)[n0:]
    assert got == ["c 0 0.2", "c 1 -0.2", "c 0 0", "c 1 0", "w axis0.requested_state 1",
                   "w axis1.requested_state 1", "w axis0.requested_state 1",
                   "w axis1.requested_state 1"]
    assert not d.armed


# --------------------------------------------------------------------------- bad replies


def test_garbage_and_bad_checksum_counted_and_dropped(rig: PtyRig) -> None:
    d = armed(rig)
    rig.fake.noise_before_feedback = True
    assert d.wait_feedback(0.0, 0, 2.0)  # unsolicited noise takes no reply slot
    assert d.state.feedback[1].pos_turns == -script_pos(-1, 1)
    assert d.state.stats.malformed == 4
    ls = d.line_stats()
    assert (ls["garbage"], ls["bad_checksum"]) == (2, 2)
    assert d.state.stats.timeouts == 0


def test_corrupted_reply_times_out_without_misattribution(rig: PtyRig) -> None:
    d = armed(rig)
    d.reply_timeout_s = 0.1
    fb = d.state.feedback
    d.sync(0)
    assert d.wait_feedback(DT, 1, 2.0)
    before = (fb[0].pos_turns, fb[1].pos_turns)
    rig.fake.corrupt_feedback_axis = 0  # the reply to "f 0" has a wrong checksum
    d.send_torques(0.0, 0.0)
    t0 = time.monotonic()  # the reply timeout runs from the queries, sent by sync
    d.sync(1)
    assert not d.wait_feedback(2 * DT, 2, 2.0)  # the reply timeout (0.1 s), not 2 s
    assert 0.1 <= time.monotonic() - t0 < 1.0
    st = d.state.stats
    assert st.timeouts == 1 and st.malformed == 1 and st.dropped == 1
    # atomic: the valid "f 1" reply was NOT applied to either wheel
    assert (fb[0].pos_turns, fb[1].pos_turns) == before
    rig.fake.corrupt_feedback_axis = None
    d.reply_timeout_s = 2.0
    d.sync(2)
    assert d.wait_feedback(3 * DT, 3, 2.0)  # back in step
    assert (fb[0].pos_turns, fb[1].pos_turns) == (script_pos(2, 0), -script_pos(2, 1))
    assert fb[0].stamp_s == 3 * DT


def test_missing_checksum_and_silence(rig: PtyRig) -> None:
    d = armed(rig)
    d.reply_timeout_s = 0.05
    rig.fake.unchecked_feedback = True
    assert not d.wait_feedback(0.0, 0, 2.0)
    assert d.line_stats()["missing_checksum"] == 2
    assert d.state.stats.timeouts == 1
    rig.fake.unchecked_feedback = False
    rig.fake.mute = True
    assert not d.wait_feedback(DT, 1, 2.0)
    assert d.state.stats.timeouts == 2
    rig.fake.mute = False
    d.reply_timeout_s = 2.0
    assert d.wait_feedback(2 * DT, 2, 2.0)


def test_nonfinite_torque_sends_zero(rig: PtyRig) -> None:
    d = armed(rig)
    n0 = len(rig.fake.wait_lines(16))
    d.send_torques(float("nan"), float("-inf"))
    assert rig.fake.wait_lines(n0 + 2)[n0:] == ["c 0 0", "c 1 0"]
    assert d.nonfinite_torques == 2


# --------------------------------------------------------------------------- factory


def test_factory_and_errors(rig: PtyRig) -> None:
    cfg = BusConfig(transport="serial", serial=SerialSpec(port=""))
    with pytest.raises(BusError, match="no serial port"):
        open_drives(cfg, DT)
    with pytest.raises(ValueError, match="only supported"):
        open_drives(cfg, DT, serial_port=rig.path, log_path="x.asc")
    d = open_drives(cfg, DT, serial_port=rig.path)
    try:
        assert isinstance(d, OdriveSerialDrives) and d.port == rig.path and d.checksums
    finally:
        d.close()
    with pytest.raises(BusError, match="cannot open"):
        open_drives(cfg, DT, serial_port=rig.path + "-does-not-exist")


# --------------------------------------------------------------------------- receive times


def test_realtime_replies_are_stamped_when_read_not_when_polled(rig: PtyRig) -> None:
    """Replies read (here by a drain outside the poll, as sync's settle does) and then
    processed after a 0.3 s stall are 0.3 s old, not fresh. (Bytes still unread in the
    kernel's buffer cannot be dated: they are read, and stamped, at the poll.)"""
    d = armed(rig, lockstep=False)
    n0 = len(rig.fake.wait_lines(16))
    d.poll(time.monotonic())  # sends f 0, f 1 (the loop clock: monotonic, as the daemon's)
    rig.fake.wait_lines(n0 + 2)
    time.sleep(0.05)  # the replies are in
    d._rx_once(0.0)  # read now
    read_at = time.monotonic()
    time.sleep(0.3)
    now = time.monotonic()
    d.poll(now)
    ages = [now - fb.stamp_s for fb in d.state.feedback]
    assert all(now - read_at <= age <= 0.5 for age in ages), ages


def test_electrical_readings_in_the_feedback_batch(rig: PtyRig) -> None:
    d = armed(rig, lockstep=False)
    n0 = len(rig.fake.wait_lines(16))
    assert d.electrical_every == 10
    assert d.wait_feedback(0.0, 0, 2.0)
    for _ in range(10):
        d.send_torques(0.0, 0.0)
    d.sync(0)
    assert d.wait_feedback(DT, 1, 2.0)
    got = rig.fake.wait_lines(n0 + 28)[n0:]
    assert got[-6:] == ["f 0", "f 1", "r vbus_voltage", "r ibus",
                        "r axis0.motor.current_control.Iq_measured",
                        "r axis1.motor.current_control.Iq_measured"]
    el = d.state.electrical
    assert [e.bus_voltage_v for e in el] == [24.0, 24.0]
    assert [e.bus_current_a for e in el] == [1.25, 1.25]
    assert [e.iq_measured_a for e in el] == [3.5, -4.5]  # the left one mirrored
    st = d.state.stats
    assert (st.malformed, st.timeouts) == (0, 0)


def test_a_board_without_the_electrical_properties_loses_one_batch_only(rig: PtyRig) -> None:
    rig.fake.no_iq = True
    d = armed(rig, lockstep=False)
    assert d.wait_feedback(0.0, 0, 2.0)
    for _ in range(10):
        d.send_torques(0.0, 0.0)
    d.sync(0)
    assert not d.wait_feedback(DT, 1, 2.0)  # that batch is discarded whole ...
    assert d.electrical_every == 0 and d.state.stats.malformed == 1
    for k in range(2, 30):  # ... and no later one
        d.send_torques(0.0, 0.0)
        d.sync(k)
        assert d.wait_feedback(k * DT, k, 2.0)
    assert d.state.stats.malformed == 1
    assert math.isnan(d.state.electrical[0].iq_measured_a)
