"""ODrive ASCII (UART) backend on pyserial, two axes on one link.

The port is opened with ``serial.serial_for_url(port, baudrate, timeout=0)`` (a device path
or any pyserial URL). Every line goes through :mod:`hal.odrive.ascii_codec`; checksums are on
when ``config.serial.checksums`` (then replies without a valid checksum are rejected too).
Axis numbers are ``config.node_ids`` (0 or 1). No threads: lines are read from the calling
thread only.

Lines the host sends (``N`` = axis number; drive ``i`` = axis ``node_ids[i]``):

* arm, per axis (right, then left): ``w axisN.controller.config.control_mode 1``,
  ``w axisN.controller.config.input_mode 1``, ``sc``, ``w axisN.requested_state 8``; then
  status queries until both report state 8.
* each cycle: ``c N <torque_Nm>`` right then left (the watchdog feed); in lockstep then
  ``y <seq>`` (our extension) immediately followed by the feedback queries ``f R``, ``f L``.
  In real-time mode :meth:`~OdriveSerialDrives.wait_feedback` sends ``f R``, ``f L`` itself.
* status (ASCII has no heartbeats): ``r axisN.current_state`` and ``r axisN.active_errors``
  (``r axisN.error`` on the 0.5 line, ``config.odrive_fw``) for both axes, during
  connect/arm, and appended to the feedback queries every ``status_poll_every`` cycles
  (default 50). ``f`` and ``r`` never feed the watchdog.
* electrical (every ``electrical_poll_s``, requested from ``send_torques``): ``r
  vbus_voltage``, ``r ibus`` (the board's, stored for both wheels) and ``r
  axisN.motor.current_control.Iq_measured`` for both axes, appended to the next feedback
  batch. A board that answers one of them with an error (no such property) gets no more
  electrical queries (a warning is logged): that batch is lost, the next ones are not.
* disarm: ``c N 0`` for both, then ``w axisN.requested_state 1`` for both. estop: ASCII has no
  estop command, so it is ``w axisN.requested_state 1`` for both (no torque line first).

Replies. The drive answers every ``f``/``r`` with exactly one line, in order, and nothing for
``c``/``w``/``sc``/``y`` on success. Queries are sent as a *batch* written at once; valid
reply lines are matched to the batch's queries in order, and the batch is applied only when
all its replies have arrived and parsed (feedback ``<pos> <vel>``, integers for properties).
So a lost or garbled reply can never shift a value onto the wrong wheel:

* rejected lines (garbage, bad/missing checksum, overlong: the codec's LineReader counters)
  count in ``stats.malformed`` and take no reply slot (the drive's rule: a bad line does not
  exist);
* a valid reply that does not parse for its query (e.g. ``invalid property``) counts in
  ``stats.malformed`` and discards the whole batch (its other lines count as dropped);
* a batch incomplete after ``config.serial.reply_timeout_s`` counts in ``stats.timeouts``;
  its partial replies are discarded (dropped);
* lines arriving while no query is outstanding (late replies, unsolicited error replies) are
  dropped; pending input is drained before every new batch, and ``sync`` first waits (at most
  the reply timeout) for an outstanding batch so that ``y`` never overtakes its queries.

Stamps (real time): each reply is stamped with the ``time.monotonic()`` at which the read
that completed its line returned, mapped onto the loop clock (:mod:`hal.odrive.backend_base`).

``sc`` clears the errors of the whole board; it is sent once per axis in arm and
:meth:`~OdriveSerialDrives.clear_errors` (twice in all), which is harmless.

Serial exceptions on read/write count in ``stats.bus_errors``; ``send_torques`` raises
:class:`~hal.errors.BusError` after ``bus_error_limit`` (default 5) consecutive failures.
"""

from __future__ import annotations

import logging
import math
import select
import time
from collections.abc import Callable
from typing import Final

import serial

from hal.bus_config import BusConfig
from hal.errors import BusError
from hal.odrive import ascii_codec
from hal.odrive.backend_base import DEFAULT_BUS_ERROR_LIMIT, OdriveDrives
from hal.odrive.firmware import FW_05, AxisState

__all__ = ["DEFAULT_STATUS_POLL_EVERY", "OdriveSerialDrives"]

log = logging.getLogger(__name__)

DEFAULT_STATUS_POLL_EVERY: Final = 50
_READ_CHUNK: Final = 4096
#: Poll interval for ports without a file descriptor (pyserial URL handlers), s.
_NO_FD_POLL_S: Final = 0.0005

_FB, _STATE, _ERR = "f", "state", "err"
_VBUS, _IBUS, _IQ = "vbus", "ibus", "iq"
#: Slots whose reply is a float property.
_FLOAT_SLOTS = frozenset({_VBUS, _IBUS, _IQ})
#: How the reply of each slot is parsed.
_REPLY_PARSERS: Final[dict[str, Callable[[str], object]]] = {
    _FB: ascii_codec.parse_feedback_reply,
    _STATE: ascii_codec.parse_int_reply, _ERR: ascii_codec.parse_int_reply,
    **{kind: ascii_codec.parse_float_reply for kind in _FLOAT_SLOTS},
}


class OdriveSerialDrives(OdriveDrives):
    """Two ODrive axes over the ASCII protocol.

    Args:
        config: Bus configuration (``config.serial``: port, baud rate, checksums, reply
            timeout; node IDs = axis numbers, directions and lockstep from the top level).
        period_s: Nominal control period, s.
        port: Overrides ``config.serial.port`` (device path or pyserial URL).
        status_poll_every: Append the state/error queries to every N-th feedback batch.
        bus_error_limit: Consecutive serial failures before ``send_torques`` raises BusError.

    Raises:
        BusError: no port given, or the port cannot be opened.
    """

    def __init__(self, config: BusConfig, period_s: float, *, port: str | None = None,
                 status_poll_every: int = DEFAULT_STATUS_POLL_EVERY,
                 bus_error_limit: int = DEFAULT_BUS_ERROR_LIMIT) -> None:
        super().__init__(config.node_ids, config.directions, period_s=period_s,
                         lockstep=config.lockstep, bus_error_limit=bus_error_limit,
                         watchdog_timeout_s=config.watchdog_timeout_s,
                         # ASCII has no heartbeats: a status answer every N batches
                         heartbeat_period_s=period_s * status_poll_every,
                         encoder_period_s=period_s,
                         electrical_poll_s=config.electrical_poll_s,
                         limits=config.drive_limits.pair, fw=config.odrive_fw)
        if any(n not in (0, 1) for n in self.node_ids):
            raise ValueError(f"serial axis numbers must be 0 or 1, got {self.node_ids!r}")
        if status_poll_every < 1:
            raise ValueError(f"status_poll_every must be >= 1, got {status_poll_every!r}")
        spec = config.serial
        self._error_property = "error" if self.fw == FW_05 else "active_errors"
        #: The motor's current limit [A]: 0.6 moved it under the axis' config.
        self._current_limit_property = ("motor.config.current_lim" if self.fw == FW_05
                                        else "config.motor.current_soft_max")
        #: The property each query slot but feedback reads (``{a}``: the axis number).
        self._query_property: dict[str, str] = {
            _STATE: "axis{a}.current_state", _ERR: "axis{a}." + self._error_property,
            _VBUS: "vbus_voltage", _IBUS: "ibus", _IQ: "axis{a}.motor.current_control.Iq_measured",
        }
        self.port = port if port is not None else spec.port
        if not self.port:
            raise BusError("no serial port configured (config.serial.port is empty)")
        self.checksums = bool(spec.checksums)
        self.reply_timeout_s = float(spec.reply_timeout_s)
        self.status_poll_every = int(status_poll_every)
        #: Validating line splitter for the replies (its counters feed ``stats.malformed``).
        self.reader = ascii_codec.LineReader(require_checksum=self.checksums)
        self._reader_malformed = 0
        self._slots: list[tuple[str, int]] = []
        #: Replies to the batch so far: (text, time.monotonic() when read).
        self._replies: list[tuple[str, float]] = []
        self._want_electrical = False
        self._batch_deadline = -math.inf
        self._batches = 0
        try:
            self.ser = serial.serial_for_url(self.port, baudrate=spec.baudrate, timeout=0,
                                             write_timeout=max(self.reply_timeout_s, 0.05))
        except (serial.SerialException, OSError, ValueError) as exc:
            raise BusError(f"cannot open serial port {self.port!r}: {exc}") from exc
        try:
            self._fd: int | None = self.ser.fileno()
        except (AttributeError, OSError, ValueError):
            self._fd = None

    # ------------------------------------------------------------------ lines out

    def _write_lines(self, texts: list[str]) -> None:
        data = b"".join(ascii_codec.frame_line(t, self.checksums) for t in texts)
        try:
            self.ser.write(data)
        except (serial.SerialException, OSError) as exc:
            self._tx_failed(exc)
            return
        self._tx_ok(len(texts))

    def _axis(self, i: int) -> int:
        return self.node_ids[i]

    def _tx_controller_mode(self, i: int, control_mode: int, input_mode: int) -> None:
        a = self._axis(i)
        self._write_lines([
            ascii_codec.format_write(f"axis{a}.controller.config.control_mode", int(control_mode)),
            ascii_codec.format_write(f"axis{a}.controller.config.input_mode", int(input_mode)),
        ])

    def _tx_clear_errors(self, i: int) -> None:
        self._write_lines([ascii_codec.format_clear_errors()])

    def _tx_watchdog(self, i: int, timeout_s: float) -> None:
        a = self._axis(i)
        self._write_lines([
            ascii_codec.format_write(f"axis{a}.config.watchdog_timeout", float(timeout_s)),
            ascii_codec.format_write(f"axis{a}.config.enable_watchdog", True),
        ])

    def _tx_limits(self, i: int, vel_limit_turns_s: float, current_limit_a: float) -> None:
        a = self._axis(i)
        self._write_lines([
            ascii_codec.format_write(f"axis{a}.controller.config.vel_limit",
                                     float(vel_limit_turns_s)),
            ascii_codec.format_write(f"axis{a}.{self._current_limit_property}",
                                     float(current_limit_a)),
        ])

    def _tx_state(self, i: int, state: int) -> None:
        self._write_lines([ascii_codec.format_write(f"axis{self._axis(i)}.requested_state",
                                                    int(state))])

    def _tx_torque(self, i: int, torque_nm: float) -> None:
        self._write_lines([ascii_codec.format_torque(self._axis(i), torque_nm)])

    def _tx_estop(self, i: int) -> None:
        self._tx_state(i, AxisState.IDLE)

    def _tx_sync(self, seq: int) -> None:
        self._settle()
        self._write_lines([ascii_codec.format_sync(seq)])

    # ------------------------------------------------------------------ query batches

    @property
    def outstanding(self) -> int:
        """Replies still expected for the current query batch (0 = no batch)."""
        return len(self._slots) - len(self._replies)

    def _send_batch(self, slots: list[tuple[str, int]]) -> None:
        self._drain()  # stale lines go now, unmatched, before they could meet new queries
        texts = [self._query_text(kind, i) for kind, i in slots]
        self._slots = slots
        self._replies = []
        self._batch_deadline = time.monotonic() + self.reply_timeout_s
        self._write_lines(texts)

    def _query_text(self, kind: str, i: int) -> str:
        """The query line of slot ``kind`` for drive ``i``: ``f N`` or ``r <property>``."""
        a = self._axis(i)
        if kind == _FB:
            return ascii_codec.format_feedback_request(a)
        return ascii_codec.format_read(self._query_property[kind].format(a=a))

    def _status_slots(self) -> list[tuple[str, int]]:
        return [(_STATE, 0), (_ERR, 0), (_STATE, 1), (_ERR, 1)]

    def _discard_batch(self) -> None:
        self.state.stats.dropped += len(self._replies)
        self._slots = []
        self._replies = []
        self._batch_deadline = -math.inf

    def _expire_if_late(self) -> None:
        if self._slots and time.monotonic() >= self._batch_deadline:
            self.state.stats.timeouts += 1
            self._discard_batch()

    def _settle(self) -> None:
        """Wait for the outstanding batch (at most its reply timeout), so that new lines
        never interleave with its replies."""
        while self._slots:
            remaining = self._batch_deadline - time.monotonic()
            if remaining <= 0.0:
                self._expire_if_late()
                return
            self._rx_once(remaining)

    def _request_status(self) -> None:
        self._expire_if_late()
        if not self._slots:
            self._send_batch(self._status_slots())

    def _request_feedback(self) -> bool:
        self._expire_if_late()
        if self._slots:
            return False
        slots = [(_FB, 0), (_FB, 1)]
        self._batches += 1
        if self._batches % self.status_poll_every == 0:
            slots += self._status_slots()
        if self._want_electrical:
            self._want_electrical = False
            slots += [(_VBUS, 0), (_IBUS, 0), (_IQ, 0), (_IQ, 1)]
        self._send_batch(slots)
        return True

    def _request_electrical(self) -> None:
        """The next feedback batch also reads vbus_voltage, ibus and both axes' Iq."""
        self._want_electrical = True

    def _reply_deadline(self) -> float:
        # Feedback only ever comes as a reply: with nothing outstanding, none can arrive.
        return self._batch_deadline if self._slots else -math.inf

    def _abandon_requests(self) -> None:
        self._discard_batch()

    def _complete_batch(self) -> None:
        stats = self.state.stats
        values: list[tuple[str, int, object, float]] = []
        for (kind, i), (text, rx) in zip(self._slots, self._replies):
            try:
                value: object = _REPLY_PARSERS[kind](text)
            except ascii_codec.LineError:
                if kind in _FLOAT_SLOTS and self.electrical_every:
                    # a board without that property (another firmware): stop asking, so
                    # that its error reply cannot cost the feedback of every poll
                    self.electrical_every = 0
                    log.warning("serial: %r answered %r: electrical readings off",
                                kind, text[:40])
                stats.malformed += 1
                stats.dropped += len(self._replies) - 1
                self._slots, self._replies = [], []
                self._batch_deadline = -math.inf
                return
            values.append((kind, i, value, rx))
        self._slots, self._replies = [], []
        self._batch_deadline = -math.inf
        stats.received += len(values)
        status: dict[int, dict[str, int]] = {}
        status_rx: dict[int, float] = {}
        electrical: dict[str, tuple[float, float]] = {}
        for kind, i, value, rx in values:
            if kind == _FB:
                pos, vel = value  # type: ignore[misc]
                self._on_encoder(i, pos, vel, rx)
            elif kind in _FLOAT_SLOTS:
                name = f"{_IQ}{i}" if kind == _IQ else kind
                electrical[name] = (value, rx)  # type: ignore[assignment]
            else:
                status.setdefault(i, {})[kind] = value  # type: ignore[assignment]
                status_rx[i] = rx
        for i, st in status.items():
            if _STATE in st and _ERR in st:
                self._on_heartbeat(i, st[_ERR], st[_STATE], status_rx[i])
        if electrical:
            self._store_electrical(electrical)

    def _store_electrical(self, got: dict[str, tuple[float, float]]) -> None:
        """``got``: slot name -> (value, receive time). The board's vbus/ibus go to both
        wheels, each axis' Iq to its own."""
        vbus, ibus = got.get(_VBUS), got.get(_IBUS)
        for i in (0, 1):
            iq = got.get(f"{_IQ}{i}")
            parts = [v for v in (vbus, ibus, iq) if v is not None]
            if parts:
                self._on_electrical(i, bus_voltage_v=None if vbus is None else vbus[0],
                                    bus_current_a=None if ibus is None else ibus[0],
                                    iq_measured_a=None if iq is None else iq[0],
                                    rx_s=max(v[1] for v in parts))

    # ------------------------------------------------------------------ lines in

    def _readable(self, timeout_s: float) -> bool:
        if self._fd is not None:
            r, _, _ = select.select([self._fd], [], [], timeout_s)
            return bool(r)
        deadline = time.monotonic() + timeout_s
        while not self.ser.in_waiting:
            if time.monotonic() >= deadline:
                return False
            time.sleep(_NO_FD_POLL_S)
        return True

    def _rx_once(self, timeout_s: float) -> bool:
        try:
            if timeout_s > 0.0 and not self._readable(timeout_s):
                return False
            data = self.ser.read(max(1, min(self.ser.in_waiting, _READ_CHUNK)))
        except (serial.SerialException, OSError, ValueError) as exc:
            self._rx_failed(exc, timeout_s)
            return False
        self._rx_ok()
        if not data:
            return False
        rx = time.monotonic()
        lines = self.reader.feed(data)
        bad = self.reader.malformed - self._reader_malformed
        if bad:
            self._reader_malformed = self.reader.malformed
            self.state.stats.malformed += bad
        for line in lines:
            self._on_line(line.text, rx)
        return True

    def _on_line(self, text: str, rx_s: float) -> None:
        if not self._slots:
            self.state.stats.dropped += 1
            return
        self._replies.append((text, rx_s))
        if len(self._replies) == len(self._slots):
            self._complete_batch()

    # ------------------------------------------------------------------ WheelDrives

    def poll(self, now_s: float) -> None:
        """Process the replies received so far (stamped ``now_s``) without blocking; in
        real-time mode then send the next feedback queries if none are outstanding, so the
        next poll finds their replies."""
        super().poll(now_s)
        self._expire_if_late()
        if not self.lockstep:
            self._request_feedback()

    def line_stats(self) -> dict[str, int]:
        """The reply LineReader's counters (lines_ok, malformed, garbage, bad_checksum...)."""
        r = self.reader
        return {k: getattr(r, k) for k in ("lines_ok", "malformed", "overlong", "garbage",
                                           "bad_checksum", "missing_checksum", "unparsable")}

    def _close_transport(self) -> None:
        self.ser.close()
