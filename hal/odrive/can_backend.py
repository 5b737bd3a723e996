"""ODrive CAN Simple backend on python-can (any interface python-can supports).

The bus is opened as ``can.Bus(interface=spec.interface, channel=spec.channel,
bitrate=spec.bitrate, **spec.options)``; nothing interface-specific lives here. Every byte goes
through :mod:`hal.odrive.can_codec`. There are no threads and no ``can.Notifier``: frames are
read with ``bus.recv(timeout)`` from the calling thread only, so processing order is the bus
order and a lockstep run is deterministic.

Wire conventions (drive ``i`` = node ``config.node_ids[i]``; 0 right, 1 left):

* connect: waits for a Heartbeat (cmd 0x01) from both nodes. Real time: nothing is sent.
  Lockstep: the SIL's cyclic heartbeat runs on simulated time, which stands still before the
  first SYNC, so the wait loops of connect and arm send RTR heartbeat requests (ID
  ``node << 5 | 0x01``, DLC 0, node right then left) at most every 20 ms; the SIL target
  answers each with a Heartbeat. They are never sent by the running loop.
* arm, per node (right, then left): Set_Controller_Mode(TORQUE=1, PASSTHROUGH=1),
  Clear_Errors(identify=0; DLC 1 on 0.6, 0 on 0.5), Set_Axis_State(CLOSED_LOOP_CONTROL=8);
  then waits for a heartbeat received after those frames reporting state 8.
* each cycle: Set_Input_Torque to node right, then left (the watchdog feed); in lockstep then
  SYNC (ID 0x080, u32 seq LE, DLC 4). The SIL target answers SYNC by advancing one period and
  sending Get_Encoder_Estimates of both axes; :meth:`wait_feedback` waits for both.
  Cycle 0 (the first wait_feedback, before any SYNC) sends one RTR Get_Encoder_Estimates
  per node (right, then left) and waits for the answers: the initial encoder values.
* feedback: Get_Encoder_Estimates (cmd 0x09) frames update the wheels; Heartbeats update
  state/errors. Apart from that single lockstep cycle-0 request, poll/wait_feedback/sync
  never send requests (RTR), so reading feedback cannot keep a watchdog fed (and the SIL
  target does not feed its watchdog on requests at all). Real time: nothing, ever.
* electrical (every ``electrical_poll_s``, from ``send_torques`` right after the torques,
  so only with the command path alive): RTR Get_Bus_Voltage_Current and Get_Iq per node
  (right, then left). Their answers, cyclic or requested, fill ``state.electrical``.
* disarm: Set_Input_Torque(0) to both, then Set_Axis_State(IDLE=1) to both. estop: Estop.

Stamps (real time): python-can's ``msg.timestamp`` is the receive time (``time.time()``
base with ``can.rx_timestamps: wall``, see :mod:`hal.odrive.backend_base`); with
``poll`` the frames carry the poll's ``now_s``.

Firmware line: ``config.odrive_fw`` ("0.6" or "0.5") selects the codec table
(:data:`~hal.odrive.can_codec.TABLES`): heartbeat layout, error words, Clear_Errors' payload
(DLC 1 on 0.6, DLC 0 on 0.5). :meth:`OdriveCanDrives.detect_firmware` asks the drives
(Get_Version answers on 0.6 only; else a 0.5 heartbeat carries trajectory_done in byte 7
bit 7) and :meth:`connect` logs what it found when it differs from the configuration.

Filters: with ``can.kernel_filters`` (default) on SocketCAN the bus is opened with
python-can ``can_filters`` for our two node ids (``node << 5``, mask ``0x7E0``), so that
the kernel drops every other frame before it reaches Python. Other interfaces get no
filters from us (python-can would apply them in software, where ``recv(0)`` returns
nothing when the first queued frame is filtered out, which would stall our non-blocking
drain); frames of other nodes are then dropped here. Filters of the adapter itself can be
given as ``can.options.can_filters``.

Received frames that fail to decode (:class:`~hal.odrive.can_codec.FrameError`: wrong DLC,
unknown cmd, NaN/inf floats...) count in ``stats.malformed`` (by reason in
:attr:`OdriveCanDrives.malformed_reasons`); valid ODrive messages of our nodes that we do
not use (Get_Error answers, Get_Temperature, commands from another host...) count in
``stats.dropped`` and by message name in :attr:`OdriveCanDrives.ignored`; frames of other
nodes count in ``stats.dropped`` and ``stats.foreign``; extended IDs and SYNC in
``stats.dropped`` only; error frames count in
``stats.bus_errors``. None of them raises.

``can.CanError`` on send or receive counts in ``stats.bus_errors``; ``send_torques`` raises
:class:`~hal.errors.BusError` after ``bus_error_limit`` (default 5) consecutive failures.

Optional log: ``log_path`` opens ``can.Logger(log_path)`` (format by suffix: ``.asc`` Vector
ASC, ``.log`` candump; python-can's other formats work too) and records every frame sent
(``is_rx=False``) and received (``is_rx=True``), stamped with the loop clock ``now_s`` (the
``now_s`` of the latest poll/wait_feedback, 0.0 before), never with the wall clock.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from collections import Counter
from collections.abc import Callable
from typing import Any, Final

import can

from firmware_py.core.runtime import AUTO, announced_channel, channel_file
from hal.bus_config import BusConfig
from hal.errors import BusError
from hal.odrive import can_codec as codec
from hal.odrive.backend_base import DEFAULT_BUS_ERROR_LIMIT, OdriveDrives

__all__ = ["KERNEL_FILTER_INTERFACES", "STATUS_REQUEST_INTERVAL_S", "OdriveCanDrives",
           "node_filters"]

KERNEL_FILTER_INTERFACES: Final = frozenset({"socketcan"})
"""python-can interfaces whose ``can_filters`` are applied by the kernel."""

log = logging.getLogger(__name__)

#: Frames only a master sends to a drive: seen on the bus, they are another master's.
_COMMANDS = (codec.SetAxisState, codec.SetInputTorque, codec.SetInputVel, codec.SetInputPos,
             codec.SetControllerMode, codec.SetLimits, codec.Estop, codec.ClearErrors,
             codec.Reboot, codec.SetAbsolutePosition, codec.SetLinearCount)
STATUS_REQUEST_INTERVAL_S: Final = 0.02
"""Lockstep connect/arm: least time between two rounds of RTR heartbeat requests, s."""


def node_filters(node_ids: tuple[int, int]) -> list[dict[str, Any]]:
    """python-can ``can_filters`` passing only standard frames of ``node_ids``."""
    return [{"can_id": n << 5, "can_mask": 0x7E0, "extended": False} for n in node_ids]


class OdriveCanDrives(OdriveDrives):
    """Two ODrive axes over CAN Simple.

    Args:
        config: Bus configuration (``config.can`` says how to open the bus; node IDs,
            directions and lockstep from the top level).
        period_s: Nominal control period, s.
        channel: Overrides ``config.can.channel`` (e.g. the URL of a RemoteBusServer).
        log_path: Optional CAN log file (``.asc`` or candump ``.log``).
        bus_error_limit: Consecutive CAN failures before ``send_torques`` raises BusError.

    Raises:
        BusError: the bus (or the log file) cannot be opened.
    """

    def __init__(self, config: BusConfig, period_s: float, *, channel: str | None = None,
                 log_path: str | os.PathLike[str] | None = None,
                 bus_error_limit: int = DEFAULT_BUS_ERROR_LIMIT) -> None:
        spec = config.can
        super().__init__(config.node_ids, config.directions, period_s=period_s,
                         lockstep=config.lockstep, bus_error_limit=bus_error_limit,
                         heartbeat_period_s=config.heartbeat_period_s,
                         encoder_period_s=config.encoder_period_s,
                         electrical_poll_s=config.electrical_poll_s,
                         rx_timestamps=spec.rx_timestamps == "wall",
                         limits=config.drive_limits.pair, fw=config.odrive_fw)
        self.channel = channel if channel is not None else spec.channel
        #: ``channel: auto``: the bus is the one rbfbot sim --start-bus-server announced,
        #: looked up again by :meth:`reconnect` (a restarted target announces a new one).
        self.auto_channel = self.channel == AUTO
        if self.auto_channel:
            found = announced_channel()
            if found is None:
                raise BusError(f"channel: auto, but no bus is announced in {channel_file()}: "
                               "start the SIL target with rbfbot sim --bus can "
                               "--start-bus-server, or name the channel in the bus file")
            self.channel = found
        #: What :meth:`detect_firmware` found: "0.6", "0.5", or None (not run / no answer).
        self.detected_fw: str | None = None
        #: The drives' Get_Version answers (0.6), by drive index.
        self.versions: dict[int, codec.GetVersion] = {}
        #: Malformed received frames by :class:`~hal.odrive.can_codec.FrameError` reason.
        self.malformed_reasons: Counter[str] = Counter()
        #: Valid ODrive messages of our nodes that we do not use, by message name.
        self.ignored: Counter[str] = Counter()
        self._hb_byte7: list[int | None] = [None, None]
        self._detect = bool(spec.detect_firmware)
        self._last_status_request = -math.inf
        self._sync_sent = False
        self._asked_initial_feedback = False
        self._log: can.Listener | None = None
        if log_path is not None:
            try:
                self._log = can.Logger(os.fspath(log_path))
            except (OSError, ValueError) as exc:
                raise BusError(f"cannot open CAN log {os.fspath(log_path)!r}: {exc}") from exc
        self._spec = spec
        try:
            self.bus: can.BusABC = self._open_bus(self.channel)
        except BusError:
            if self._log is not None:
                self._log.stop()
            raise

    def _open_bus(self, channel: str) -> can.BusABC:
        spec = self._spec
        options = dict(spec.options)
        if (spec.kernel_filters and spec.interface in KERNEL_FILTER_INTERFACES
                and "can_filters" not in options):
            options["can_filters"] = node_filters(self.node_ids)
        try:
            return can.Bus(interface=spec.interface, channel=channel, bitrate=spec.bitrate,
                           **options)
        except Exception as exc:  # python-can raises interface-specific types
            raise BusError(f"cannot open CAN bus {spec.interface}:{channel}: {exc}") from exc

    def reconnect(self) -> str | None:
        """With ``channel: auto``: when the announced bus is not ours any more (the SIL
        target restarted on a new port), shut ours down and open the announced one; the
        drives' heartbeats then arrive again and a re-arm can succeed."""
        if not self.auto_channel:
            return None
        found = announced_channel()
        if found is None or found == self.channel:
            return None
        try:
            bus = self._open_bus(found)
        except BusError as exc:
            log.warning("announced bus %s cannot be opened yet: %s", found, exc)
            return None
        old, self.channel = self.channel, found
        _shutdown_quietly(self.bus)  # the old bus is usually gone already
        self.bus = bus
        self._sync_sent = False
        self._asked_initial_feedback = False
        return f"CAN bus {old} -> {found} (announced in {channel_file()})"

    # ------------------------------------------------------------------ frames out

    def _send(self, frame: tuple[int, bytes], remote: bool = False) -> None:
        arb_id, data = frame
        msg = can.Message(arbitration_id=arb_id, data=data, is_extended_id=False,
                          is_remote_frame=remote, dlc=len(data), timestamp=self._now_s,
                          is_rx=False)
        try:
            self.bus.send(msg)
        except Exception as exc:  # can.CanError, or an interface's own (OSError, websocket)
            self._tx_failed(exc)
            return
        self._tx_ok()
        if self._log is not None:
            self._log.on_message_received(msg)

    def _node_send(self, i: int, msg: codec.CanMessage) -> None:
        self._send(codec.encode(self.node_ids[i], msg, self.fw))

    def _tx_controller_mode(self, i: int, control_mode: int, input_mode: int) -> None:
        self._node_send(i, codec.SetControllerMode(int(control_mode), int(input_mode)))

    def _tx_clear_errors(self, i: int) -> None:
        self._node_send(i, codec.ClearErrors(0))  # DLC 1 on 0.6, DLC 0 on 0.5

    def _tx_limits(self, i: int, vel_limit_turns_s: float, current_limit_a: float) -> None:
        self._node_send(i, codec.SetLimits(vel_limit_turns_s, current_limit_a))

    def _tx_state(self, i: int, state: int) -> None:
        self._node_send(i, codec.SetAxisState(int(state)))

    def _tx_torque(self, i: int, torque_nm: float) -> None:
        self._node_send(i, codec.SetInputTorque(torque_nm))

    def _tx_estop(self, i: int) -> None:
        self._node_send(i, codec.Estop())

    def _tx_sync(self, seq: int) -> None:
        self._sync_sent = True
        self._send(codec.encode_sync(seq))

    def _request_feedback(self) -> bool:
        """Lockstep only, once, in the first :meth:`wait_feedback` before any SYNC: the SIL
        sends encoder estimates only after a SYNC, so cycle 0 asks for them with RTR
        Get_Encoder_Estimates requests (node right, then left) and waits for both, instead of
        running on the 0.0 defaults. Never again afterwards, and never with real drives."""
        if not self.lockstep or self._sync_sent or self._asked_initial_feedback:
            return False
        self._asked_initial_feedback = True
        for i in (0, 1):
            self._send(codec.encode_request(self.node_ids[i], codec.Cmd.GET_ENCODER_ESTIMATES),
                       remote=True)
        return True

    def _request_electrical(self) -> None:
        """RTR Get_Bus_Voltage_Current and Get_Iq to each node (right, then left); sent from
        send_torques only (see the module doc)."""
        for i in (0, 1):
            for cmd in (codec.Cmd.GET_BUS_VOLTAGE_CURRENT, codec.Cmd.GET_IQ):
                self._send(codec.encode_request(self.node_ids[i], cmd, self.fw), remote=True)

    def _bus_clock(self) -> float:
        """python-can stamps received frames with ``time.time()`` (virtual, remote,
        socketcan)."""
        return time.time()

    def _request_status(self) -> None:
        """Lockstep only: simulated time (and so the cyclic heartbeat) stands still until the
        first SYNC, so connect/arm ask for heartbeats with RTR requests instead, at most once
        per :data:`STATUS_REQUEST_INTERVAL_S`. Only connect/arm call this, never the running
        loop; the SIL target does not feed its watchdog on requests. With real drives (no
        lockstep) the cyclic heartbeats are enough and nothing is sent."""
        if not self.lockstep:
            return
        now = time.monotonic()
        if now - self._last_status_request < STATUS_REQUEST_INTERVAL_S:
            return
        self._last_status_request = now
        for i in (0, 1):
            self._send(codec.encode_request(self.node_ids[i], codec.Cmd.HEARTBEAT), remote=True)

    # ------------------------------------------------------------------ frames in

    def _rx_once(self, timeout_s: float) -> bool:
        try:
            msg = self.bus.recv(timeout_s)
        except Exception as exc:  # can.CanError, or an interface's own (OSError, websocket)
            self._rx_failed(exc, timeout_s)
            return False
        self._rx_ok()
        if msg is None:
            return False
        rx_s = float(msg.timestamp)
        if self._log is not None:
            msg.timestamp = self._now_s
            msg.is_rx = True
            msg.channel = None  # as on the frames we send: one bus per log
            self._log.on_message_received(msg)
        self._handle(msg, rx_s)
        return True

    def _handle(self, msg: can.Message, rx_s: float | None = None) -> None:
        """One received frame: feedback and heartbeats of our nodes are used; a command
        frame to our nodes (we never receive our own) is another master's and counted in
        ``stats.foreign_commands``; the rest is counted as dropped or malformed. ``rx_s``:
        the receive time (``msg.timestamp``), None = stamp at the poll."""
        stats = self.state.stats
        if msg.is_error_frame:
            stats.bus_errors += 1
            return
        if msg.is_extended_id or msg.is_fd:
            stats.dropped += 1
            return
        i = self._index_of(msg.arbitration_id >> 5) if msg.arbitration_id != codec.SYNC_ID \
            else None
        if i is None:  # another node's frame, or our SYNC echo: not decoded at all
            stats.dropped += 1
            if msg.arbitration_id != codec.SYNC_ID:
                stats.foreign += 1
            return
        if (msg.arbitration_id & 0x1F) == codec.Cmd.GET_VERSION and not msg.is_remote_frame \
                and len(msg.data) == 8:
            # Get_Version exists on 0.6 only: decode it whatever line is configured.
            _, ver = codec.decode(msg.arbitration_id, msg.data, False, codec.FW_06)
            assert isinstance(ver, codec.GetVersion)
            self.versions[i] = ver
            self.ignored["Get_Version"] += 1
            stats.dropped += 1
            return
        try:
            _, m = codec.decode(msg.arbitration_id, msg.data, msg.is_remote_frame, self.fw)
        except codec.FrameError as exc:
            stats.malformed += 1
            self.malformed_reasons[exc.reason] += 1
            return
        use = _USED_MESSAGES.get(type(m))
        if use is not None:
            stats.received += 1
            use(self, i, m, msg.data, rx_s)
            return
        if isinstance(m, _COMMANDS):  # only a master sends these, and not us (no echo)
            stats.foreign_commands += 1
        stats.dropped += 1
        name = (codec.cmd_name(m.cmd, self.fw) + " request"
                if isinstance(m, codec.Request)
                else codec.cmd_name(msg.arbitration_id & 0x1F, self.fw))
        self.ignored[name] += 1

    def _use_estimate(self, i: int, m: codec.EncoderEstimates, data: bytes | bytearray,
                      rx_s: float | None) -> None:
        self._on_encoder(i, m.pos_turns, m.vel_turns_s, rx_s)

    def _use_heartbeat(self, i: int, m: codec.Heartbeat, data: bytes | bytearray,
                       rx_s: float | None) -> None:
        self._hb_byte7[i] = data[7] if len(data) == 8 else None  # for detect_firmware
        self._on_heartbeat(i, m.axis_error, m.axis_state, rx_s)

    def _use_bus_voltage_current(self, i: int, m: codec.BusVoltageCurrent,
                                 data: bytes | bytearray, rx_s: float | None) -> None:
        self._on_electrical(i, bus_voltage_v=m.voltage_v, bus_current_a=m.current_a, rx_s=rx_s)

    def _use_iq(self, i: int, m: codec.Iq, data: bytes | bytearray, rx_s: float | None) -> None:
        self._on_electrical(i, iq_setpoint_a=m.setpoint_a, iq_measured_a=m.measured_a,
                            rx_s=rx_s)

    # ------------------------------------------------------------------ firmware line

    def connect(self, timeout_s: float) -> None:
        """Wait for both drives' heartbeats (see :class:`OdriveDrives`); then, with
        ``can.detect_firmware``, run :meth:`detect_firmware` and log what it found."""
        super().connect(timeout_s)
        if self._detect:
            self.detect_firmware()

    def detect_firmware(self, timeout_s: float = 0.3) -> str | None:
        """Ask which firmware line the drives run; returns "0.6", "0.5" or None.

        Sends an RTR Get_Version (cmd 0x00) to each node and waits up to ``timeout_s`` s:
        an answer means 0.6. Otherwise a heartbeat with byte 7 bit 7 set (0.5's
        trajectory_done; 0.6 keeps byte 7 zero) means 0.5. None when neither is known (no
        heartbeat yet, or an idle 0.5 drive without trajectory_done). A 0.5 drive ignores
        the request (cmd 0 is CANopen NMT there) but counts it as a watchdog feed, so call
        this before arming. Stores the result in :attr:`detected_fw` and logs it.
        """
        self._ensure_open()
        for i in (0, 1):
            self._send(((self.node_ids[i] << 5) | codec.Cmd.GET_VERSION, b""), remote=True)
        self._wait_until(lambda: len(self.versions) == 2, timeout_s)
        if self.versions:
            found: str | None = codec.FW_06
        elif any(b is not None and b & 0x80 for b in self._hb_byte7):
            found = codec.FW_05
        else:
            found = None
        self.detected_fw = found
        if found is None:
            log.info("ODrive firmware line: not detected (configured %s)", self.fw)
        elif found != self.fw:
            log.warning("ODrive firmware line: the drives run %s but the bus file says "
                        "odrive_fw: %r; set odrive_fw: %r", found, self.fw, found)
        else:
            log.info("ODrive firmware line: %s, as configured%s", found,
                     "".join(f"; {self._version_text(i)}" for i in sorted(self.versions)))
        return found

    def _version_text(self, i: int) -> str:
        v = self.versions[i]
        return (f"node {self.node_ids[i]}: hw {v.hw_version_major}.{v.hw_version_minor}."
                f"{v.hw_version_variant} fw {v.fw_version_major}.{v.fw_version_minor}."
                f"{v.fw_version_revision}{' (unreleased)' if v.fw_version_unreleased else ''}")

    def _close_transport(self) -> None:
        try:
            exc = _shutdown_quietly(self.bus)
            if exc is not None:  # a transport already gone must not fail the exit path
                self._tx_failed(exc)
        finally:
            if self._log is not None:
                self._log.stop()


_USED_MESSAGES: Final[dict[type, Callable[[OdriveCanDrives, int, Any, bytes | bytearray,
                                             float | None], None]]] = {
    codec.EncoderEstimates: OdriveCanDrives._use_estimate,
    codec.Heartbeat: OdriveCanDrives._use_heartbeat,
    codec.BusVoltageCurrent: OdriveCanDrives._use_bus_voltage_current,
    codec.Iq: OdriveCanDrives._use_iq,
}
"""The messages of our nodes that are used, by class: what to do with one received."""


def _shutdown_quietly(bus: can.BusABC) -> Exception | None:
    """Shut ``bus`` down; when its transport is already gone, mark it shut down anyway (no
    retry and traceback from ``__del__`` at exit) and return what it raised."""
    try:
        bus.shutdown()
    except Exception as exc:  # can.CanError, or an interface's own (OSError, websocket)
        with contextlib.suppress(Exception):
            can.BusABC.shutdown(bus)
        return exc
    return None
