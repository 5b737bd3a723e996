"""ODrive ASCII (UART) front-end of the SIL target, served on a pseudo-terminal.

:class:`SerialTarget` opens a pty pair (or serves a given fd / device), reads the master
side with :class:`hal.odrive.ascii_codec.LineReader` and answers like an ODrive would.
The host opens the slave device (:attr:`SerialTarget.slave_path`) as a serial port.

Commands (``<axis>`` is the serial axis number; ``node_ids`` of the bus file say which
number is the right and which the left wheel drive):

* ``c <axis> <torque>``: switch the axis to TORQUE control (if it is not) and set the
  torque input [Nm]; feeds the watchdog. No reply.
* ``v <axis> <vel> [ff]``: switch to VELOCITY control (if it is not), set the velocity
  [turns/s] and torque feed-forward [Nm] inputs; feeds the watchdog. No reply.
* ``p <axis> <pos> [vel_ff [torque_ff]]``: switch to POSITION control and set the position
  [turns] and feed-forward inputs; ``q <axis> <pos> [vel_lim [torque_lim]]``: the same, also
  setting ``vel_limit`` [turns/s] and ``torque_lim`` [Nm] when given; ``t <axis> <goal>``:
  POSITION control with TRAP_TRAJ input, move to ``goal`` [turns]. All feed the watchdog.
  No reply.
* ``es <axis> <pos>``: the position estimate reads ``pos`` [turns] from now. No reply.
* ``u <axis>``: feed the watchdog. No reply.
* ``f <axis>``: reply ``<pos_turns> <vel_turns_s>`` (drive frame, 6 decimals).
* ``r <property>``: reply with the value. ``axisN.<path>`` is an axis property (see
  :meth:`OdriveAxis.property_names`); top level: ``vbus_voltage`` [V] and ``ibus`` [A].
  Unknown property -> ``invalid property``; axis number not in ``node_ids`` -> ``invalid
  motor``.
* ``w <property> <value>``: write, no reply on success; ``invalid property`` for an unknown
  or read-only property, ``invalid command format`` for a refused value, ``invalid motor``
  for a bad axis. Writes never feed the watchdog.
* ``i``: three lines (hardware version, firmware version, serial number); ``h``: a short
  command reference. ``se``: erase the configuration (factory settings) and reboot.
* ``sc``: clear the errors of both axes. ``ss``: the current configuration (and control /
  input modes) becomes the power-up one. ``sr``: reboot: both axes come back as after
  power-up (IDLE, no errors, the saved configuration; plant and time are kept). No replies.
* ``y <seq>``: our lockstep extension: advance exactly one control period (then apply
  due faults). No reply. Ignored (counted) in real-time mode.
* A line that fails to parse gets the codec's error reply (``invalid motor`` for an axis
  other than 0/1, ``unknown command`` for an unknown command letter, else ``invalid
  command format``). Lines with a wrong checksum, garbage
  bytes or more than 256 characters are dropped silently (counted in :attr:`malformed`);
  with ``checksums=True`` (``require_checksums`` of the bus file's ``target`` section;
  the firmware never requires one) lines without a checksum are dropped too.

One master: the CAN front-end's check applies to whole lines (``c``/``v``/``p``/``q``/``t``
per axis and ``y`` period, the ``y`` sequence): two processes writing the slave device
disarm both axes until ``sc`` (see ``docs/odrive.md``, "One master per bus").

Every reply carries a checksum exactly when its request did. Lines are handled strictly in
arrival order, so in lockstep ``c 0 ..``, ``c 1 ..``, ``y k``, ``f 0``, ``f 1`` yields two
feedback replies that already reflect the period advanced by ``y k``.

Time: in lockstep simulated time moves only on ``y``. In real time the serving loop
advances one period per absolute wall-clock deadline
(:class:`~sim_target.frontends.frontend_base.Deadlines`),
sleeping in ``select()`` until the next deadline or input.

Host disconnection: the target holds its own slave fd open until the host's first bytes
arrive, then closes it; after that, EOF/EIO on the master means the host closed the port
and :meth:`SerialTarget.run` returns :data:`STOP_HOST_DISCONNECTED`.

Units: turns, turns/s, Nm, A, V, seconds.
"""

from __future__ import annotations

import errno
import logging
import os
import re
import select
import sys
import termios
import time
import tty
from collections.abc import Callable
from pathlib import Path

from firmware_py.core.files import atomic_write
from hal.odrive import ascii_codec
from sim_target.frontends.frontend_base import (
    POLL_S,
    STOP_HOST_DISCONNECTED,
    STOP_MAX_SECONDS,
    STOP_REQUESTED,
    Deadlines,
    TargetFrontEnd,
)
from sim_target.odrive.axis import ControlMode, InputMode, OdriveAxis
from sim_target.odrive.identity import firmware_text, hardware_info_text
from sim_target.target_core import TargetCore

__all__ = [
    "MAX_PENDING_OUTPUT",
    "STOP_HOST_DISCONNECTED",
    "STOP_MAX_SECONDS",
    "STOP_REQUESTED",
    "SerialTarget",
]

log = logging.getLogger(__name__)

MAX_PENDING_OUTPUT = 1 << 20
"""Reply bytes [B] buffered for a host that does not read; beyond this replies are dropped."""

_READ_CHUNK = 4096
_SETPOINT_LINES = (ascii_codec.TorqueCmd, ascii_codec.VelCmd, ascii_codec.PosCmd,
                   ascii_codec.PosLimCmd, ascii_codec.TrajCmd)
"""Lines the single-master check counts (one per axis and period from one master)."""
_AXIS_PROP_RE = re.compile(r"axis(\d+)\.(.+)")


class SerialTarget(TargetFrontEnd):
    """Two emulated ODrive axes behind one ASCII-protocol serial link.

    Counters: ``lines`` (commands handled), ``replies``, ``tx_dropped`` (reply bytes
    dropped), ``malformed`` (from the line reader: overlong, garbage, bad/missing checksum,
    unparsable), plus those of :class:`TargetFrontEnd`.
    """

    def __init__(self, core: TargetCore, fd_or_port: int | str | None, period_s: float,
                 lockstep: bool = True, checksums: bool = False, *,
                 clock: Callable[[], float] = time.monotonic,
                 auto_lockstep: bool = False) -> None:
        """Open the link.

        Args:
            core: The emulated drives and plant.
            fd_or_port: None: open a new pty pair (raw mode) and serve its master side;
                an int: an already open fd to serve (switched to non-blocking, not closed
                by :meth:`close`); a str: a device path to open (raw mode) and serve.
            period_s: Control period [s] (one ``y`` in lockstep).
            lockstep: True: time moves only on ``y``; False: on the wall clock.
            checksums: Require a checksum on every incoming line (lines without one are
                dropped). Replies carry one whenever the request did, either way.
            clock: Wall clock [s] for the real-time mode.
            auto_lockstep: In real time, switch to lockstep for good at the first ``y``.
        """
        super().__init__(core, period_s, lockstep, clock=clock, auto_lockstep=auto_lockstep)
        self.checksums = bool(checksums)
        self.slave_path: str | None = None
        self._slave_fd: int | None = None
        self._owns_fd = True
        if fd_or_port is None:
            master, slave = os.openpty()
            tty.setraw(slave)
            self._slave_fd = slave
            self.slave_path = os.ttyname(slave)
            self.fd = master
        elif isinstance(fd_or_port, int):
            self.fd = fd_or_port
            self._owns_fd = False
        else:
            self.fd = os.open(fd_or_port, os.O_RDWR | os.O_NOCTTY)
            self.slave_path = str(fd_or_port)
            try:
                tty.setraw(self.fd)
            except termios.error:
                pass  # not a terminal (e.g. a FIFO): nothing to configure
        os.set_blocking(self.fd, False)
        self.reader = ascii_codec.LineReader(
            require_checksum=self.checksums, parse=ascii_codec.parse_command)
        self.host_seen = False
        self.lines = 0
        self.replies = 0
        self.tx_dropped = 0
        self._out = bytearray()
        self._pty_file: Path | None = None
        self._closed = False

    @property
    def malformed(self) -> int:
        """Lines dropped or refused by the line reader (see :class:`LineReader`)."""
        return self.reader.malformed

    # ----------------------------------------------------------------- announce

    def publish_path(self, pty_file: str | os.PathLike[str] | None = None) -> None:
        """Print :attr:`slave_path` on stdout (one flushed line) and, if ``pty_file`` is
        given, write it there atomically (one line). :meth:`close` removes that file."""
        if self.slave_path is None:
            raise RuntimeError("serving a bare fd: there is no device path to publish")
        sys.stdout.write(self.slave_path + "\n")
        sys.stdout.flush()
        if pty_file is not None:
            atomic_write(pty_file, (self.slave_path + "\n").encode(), durable=False)
            self._pty_file = Path(pty_file)

    # ----------------------------------------------------------------- I/O

    def _read(self) -> bool:
        """Read what is available; False if the host has disconnected."""
        try:
            data = os.read(self.fd, _READ_CHUNK)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            data = b""
        if not data:
            if self.host_seen:
                return False
            time.sleep(0.02)  # no slave open yet (only when serving a given fd)
            return True
        if not self.host_seen:
            self.host_seen = True
            self._close_held_slave()
        for line in self.reader.feed(data):
            self.handle_line(line)
        return True

    def _close_held_slave(self) -> None:
        if self._slave_fd is not None:
            os.close(self._slave_fd)
            self._slave_fd = None

    def _reply(self, text: str, with_checksum: bool) -> None:
        try:
            raw = ascii_codec.frame_reply(text, with_checksum)
        except ascii_codec.LineError as exc:
            log.warning("cannot frame reply %r: %s", text, exc)
            return
        if len(self._out) + len(raw) > MAX_PENDING_OUTPUT:
            self.tx_dropped += len(raw)
            return
        self._out += raw
        self.replies += 1
        self._flush()

    def _flush(self) -> None:
        while self._out:
            try:
                n = os.write(self.fd, self._out)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                # EIO: nobody has the slave open; drop, the read side sees the disconnect.
                log.debug("serial write failed: %s", exc)
                self.tx_dropped += len(self._out)
                self._out.clear()
                return
            del self._out[:n]

    # ----------------------------------------------------------------- commands

    def feed(self, data: bytes) -> None:
        """Handle raw received bytes as if read from the link (for in-process tests)."""
        for line in self.reader.feed(data):
            self.handle_line(line)

    def handle_line(self, line: ascii_codec.Line) -> None:
        """Execute one line from the reader and queue its reply, if any."""
        cs = line.checksummed
        if line.error is not None:
            self._reply(ascii_codec.error_reply(line.error), cs)
            return
        self.lines += 1
        cmd = line.value
        core = self.core
        if isinstance(cmd, ascii_codec.Sync):
            self._on_sync(cmd.seq, "'y'")
        elif isinstance(cmd, ascii_codec.FeedbackRequest):
            idx = core.axis_index(cmd.axis)
            if idx is None:
                self._reply(ascii_codec.REPLY_INVALID_MOTOR, cs)
            elif self.faults.feedback_enabled(idx):
                self._reply(ascii_codec.format_feedback_reply(*self.faults.feedback(idx)), cs)
        elif isinstance(cmd, ascii_codec.TorqueCmd | ascii_codec.VelCmd
                        | ascii_codec.FeedWatchdog | ascii_codec.PosCmd
                        | ascii_codec.PosLimCmd | ascii_codec.TrajCmd
                        | ascii_codec.EncoderSetAbs):
            idx = core.axis_index(cmd.axis)
            if idx is None:
                self._reply(ascii_codec.REPLY_INVALID_MOTOR, cs)
            elif isinstance(cmd, _SETPOINT_LINES) and not self.masters.setpoint_allowed(
                    idx, cmd, lockstep=self.lockstep, wall_s=time.time()):
                return
            else:
                self.command(idx, type(cmd).__name__, _setpoint_fn(cmd))
        elif isinstance(cmd, ascii_codec.ReadProperty):
            self._reply(self._read_property(cmd.name), cs)
        elif isinstance(cmd, ascii_codec.WriteProperty):
            err = self._write_property(cmd.name, cmd.value)
            if err is not None:
                self._reply(err, cs)
        elif isinstance(cmd, ascii_codec.ClearErrors):
            self.clear_errors((0, 1), "sc")
        elif isinstance(cmd, ascii_codec.EraseConfig):
            for i in range(2):
                self.command(i, "se", lambda ax, now: ax.reboot(2, now))
        elif isinstance(cmd, ascii_codec.Info):
            for text in self._info():
                self._reply(text, cs)
        elif isinstance(cmd, ascii_codec.Help):
            for text in _HELP:
                self._reply(text, cs)
        elif isinstance(cmd, ascii_codec.Reboot):
            for i in range(2):
                self.command(i, "sr", lambda ax, now: ax.reboot(0, now))
        elif isinstance(cmd, ascii_codec.SaveConfig):
            for i in range(2):
                self.command(i, "ss", lambda ax, now: ax.save_configuration())

    def _info(self) -> tuple[str, ...]:
        """The ``i`` reply lines: hardware, firmware, serial number (of the first drive)."""
        fw = firmware_text(self.core.fw)
        hw = hardware_info_text(self.core.fw)
        return (f"Hardware version: {hw}", f"Firmware version: {fw}",
                f"Serial number: {self.core.serial_numbers[0]:012X}")

    def _resolve(self, name: str) -> tuple[int | None, str] | str:
        """``axisN.path`` -> (axis index or None for top level, path), or an error reply."""
        m = _AXIS_PROP_RE.fullmatch(name)
        if m is None:
            return None, name
        idx = self.core.axis_index(int(m[1])) if len(m[1]) <= 3 else None
        if idx is None:
            return ascii_codec.REPLY_INVALID_MOTOR
        return idx, m[2]

    def _read_property(self, name: str) -> str:
        where = self._resolve(name)
        if isinstance(where, str):
            return where
        idx, path = where
        try:
            if idx is None:
                return self._read_top_level(path)
            return self.core.axes[idx].read_property(path)
        except KeyError:
            return ascii_codec.REPLY_INVALID_PROPERTY

    def _read_top_level(self, name: str) -> str:
        if name == "vbus_voltage":
            return ascii_codec.format_property_reply(self.core.bus_voltage_v)
        if name == "ibus":
            return ascii_codec.format_property_reply(
                sum(self.core.bus_current_a(i) for i in (0, 1)))
        raise KeyError(name)

    def _write_property(self, name: str, value: str) -> str | None:
        """Write; return the error reply text, or None on success (or when delayed)."""
        where = self._resolve(name)
        if isinstance(where, str):
            return where
        idx, path = where
        if idx is None:
            return ascii_codec.REPLY_INVALID_PROPERTY  # no writable top-level properties
        try:
            if not self.core.axes[idx].is_property_writable(path):
                return ascii_codec.REPLY_INVALID_PROPERTY
        except KeyError:
            return ascii_codec.REPLY_INVALID_PROPERTY
        outcome: list[str] = []

        def write(ax: OdriveAxis, now: float) -> None:
            try:
                ax.write_property(path, value, now)
                outcome.append("")
            except KeyError:
                outcome.append(ascii_codec.REPLY_INVALID_PROPERTY)
            except ValueError as exc:
                self.rejected_commands += 1
                log.debug("w %s %s refused: %s", name, value, exc)
                outcome.append(ascii_codec.REPLY_INVALID_FORMAT)

        # With a transport delay the write runs later and a refusal is only counted.
        self.core.command(idx, write)
        return (outcome[0] or None) if outcome else None

    # ----------------------------------------------------------------- serving loop

    def run(self, max_seconds: float | None = None) -> str:
        """Serve until a stop request, ``max_seconds`` of simulated time, or the host's
        disconnection; returns :data:`STOP_REQUESTED`, :data:`STOP_MAX_SECONDS` or
        :data:`STOP_HOST_DISCONNECTED`."""
        if max_seconds is not None:
            self.max_seconds = max_seconds
        dl = None if self.lockstep else Deadlines(self.period_s, self._clock)
        self.deadlines = dl
        while not self._stop:
            if self.lockstep:
                dl = None
            if dl is not None:
                self._step_due(dl)
            if self._time_up():
                return STOP_MAX_SECONDS
            timeout = POLL_S if dl is None else min(POLL_S, dl.timeout())
            wlist = [self.fd] if self._out else []
            try:
                readable, writable, _ = select.select([self.fd], wlist, [], timeout)
            except InterruptedError:
                continue
            if writable:
                self._flush()
            if readable and not self._read():
                return STOP_HOST_DISCONNECTED
        return STOP_REQUESTED

    def _link_stats(self) -> dict[str, object]:
        r = self.reader
        return {
            "lines": self.lines, "replies": self.replies, "malformed": r.malformed,
            "overlong": r.overlong, "garbage": r.garbage, "bad_checksum": r.bad_checksum,
            "missing_checksum": r.missing_checksum, "unparsable": r.unparsable,
            "tx_dropped": self.tx_dropped,
        }

    def close(self) -> None:
        """Close the fds this target opened and remove the published pty file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._close_held_slave()
        if self._owns_fd:
            try:
                os.close(self.fd)
            except OSError:
                pass
        if self._pty_file is not None:
            try:
                self._pty_file.unlink()
            except OSError:
                pass


_HELP = (
    "rbfbot SIL target: ODrive ASCII protocol",
    "p axis pos [vel_ff [torque_ff]] | q axis pos [vel_lim [torque_lim]] | t axis goal",
    "v axis vel [torque_ff] | c axis torque | u axis | f axis | es axis pos",
    "r property | w property value | sc | ss | se | sr | i | h",
)
"""The ``h`` reply lines (our own short reference)."""


def _setpoint_fn(cmd: ascii_codec.TorqueCmd | ascii_codec.VelCmd | ascii_codec.FeedWatchdog
                 | ascii_codec.PosCmd | ascii_codec.PosLimCmd | ascii_codec.TrajCmd
                 | ascii_codec.EncoderSetAbs) -> Callable[[OdriveAxis, float], object]:
    """The axis action of ``c`` / ``v`` / ``p`` / ``q`` / ``t`` / ``u`` / ``es`` (the
    setpoint commands also select the control mode they need, as the firmware does)."""
    if isinstance(cmd, ascii_codec.PosCmd | ascii_codec.PosLimCmd):
        pos = cmd.pos_turns
        vff, tff = ((cmd.vel_ff_turns_s, cmd.torque_ff_nm) if isinstance(cmd, ascii_codec.PosCmd)
                    else (0.0, 0.0))
        lims = ((cmd.vel_limit_turns_s, cmd.torque_limit_nm)
                if isinstance(cmd, ascii_codec.PosLimCmd) else (None, None))

        def pos_fn(ax: OdriveAxis, now: float) -> object:
            if lims[0] is not None:
                ax.write_property("controller.config.vel_limit", repr(lims[0]), now)
            if lims[1] is not None:
                ax.write_property("motor.config.torque_lim", repr(lims[1]), now)
            if ax.control_mode != ControlMode.POSITION:
                ax.set_controller_mode(ControlMode.POSITION, ax.input_mode, now)
            return ax.set_input_pos(pos, vff, tff, now)

        return pos_fn
    if isinstance(cmd, ascii_codec.TrajCmd):
        goal = cmd.goal_turns

        def traj_fn(ax: OdriveAxis, now: float) -> object:
            ax.set_controller_mode(ControlMode.POSITION, InputMode.TRAP_TRAJ, now)
            return ax.set_input_pos(goal, 0.0, 0.0, now)

        return traj_fn
    if isinstance(cmd, ascii_codec.EncoderSetAbs):
        target = cmd.pos_turns
        return lambda ax, now: ax.set_absolute_position(target, now)
    if isinstance(cmd, ascii_codec.TorqueCmd):
        torque = cmd.torque_nm

        def torque_fn(ax: OdriveAxis, now: float) -> object:
            if ax.control_mode != ControlMode.TORQUE:
                ax.set_controller_mode(ControlMode.TORQUE, ax.input_mode, now)
            return ax.set_input_torque(torque, now)

        return torque_fn
    if isinstance(cmd, ascii_codec.VelCmd):
        vel, ff = cmd.vel_turns_s, cmd.torque_ff_nm

        def vel_fn(ax: OdriveAxis, now: float) -> object:
            if ax.control_mode != ControlMode.VELOCITY:
                ax.set_controller_mode(ControlMode.VELOCITY, ax.input_mode, now)
            return ax.set_input_vel(vel, ff, now)

        return vel_fn
    return lambda ax, now: ax.feed_watchdog(now)


