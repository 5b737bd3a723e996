"""CAN Simple front-end of the SIL target: two emulated ODrive nodes on a python-can bus.

:class:`CanTarget` owns the bus: it receives every frame, routes those addressed to its
two node ids to :class:`~sim_target.frontends.can_dispatch.CanCommands` (decoded with
:mod:`hal.odrive.can_codec`; axis commands go through :meth:`TargetCore.command`, so the
configured transport delay applies), sends the answers and the cyclic messages
(:mod:`sim_target.frontends.can_periodic`, :mod:`sim_target.frontends.can_replies`), and
runs the serving loop. It owns no clock of its own in lockstep mode.

Lockstep (``lockstep=True``): simulated time only moves on our SYNC frame (ID 0x080). For
each SYNC the target, in this order,

1. advances the core by exactly one control period (``period_s``),
2. applies scheduled faults that have become due (``--fault``),
3. sends Get_Encoder_Estimates of ``node_ids[0]`` then of ``node_ids[1]``,
4. sends a Heartbeat of ``node_ids[0]`` then of ``node_ids[1]`` on the first SYNC and then
   whenever ``heartbeat_period_s`` of *simulated* time has passed since the previous one
   (``heartbeat_period_s = 0`` disables heartbeats, as ODrive's rate setting 0 does),
5. on 0.6, the other cyclic messages that are due.

Real time (``lockstep=False``): :meth:`CanTarget.run` keeps absolute ``time.monotonic``
deadlines ``t0 + k * period_s`` and advances the core one period per deadline passed
(catching up step by step when late, see :class:`Deadlines`). After the steps due at one
wake-up it sends the encoder estimates if ``encoder_period_s`` has passed (0 = every
period) and heartbeats if ``heartbeat_period_s`` has passed. SYNC frames are ignored.

Firmware line (``core.fw``): frames are decoded and encoded with that line's table, and the
watchdog is fed by that line's rule: on 0.5 every frame addressed to the axis (requests,
unknown and malformed frames included, as ODrive firmware fw-v0.5.6 ``can_simple.cpp``
does); on 0.6 the setpoints Set_Input_Pos / Set_Input_Vel / Set_Input_Torque. SYNC frames
never feed it. See ``docs/odrive.md`` for every message and its status.

Bare ``rbfbot sim`` (``auto_lockstep``): real time until the first SYNC, lockstep from it on.

Robustness: frames that fail to decode are counted in :attr:`CanTarget.malformed` (per
reason in :attr:`CanTarget.malformed_reasons`) and dropped; unknown command ids (and
messages the firmware acts on but the SIL does not emulate) are counted in
:attr:`CanTarget.unknown` and get no answer, as on the firmware; a decoded command whose
value the axis refuses (unknown state or mode) is counted in
:attr:`CanTarget.rejected_commands`.
Frames for other node ids, extended-ID frames, error frames and drive->host payloads on our
IDs are ignored (counted in :attr:`CanTarget.ignored`).

One master (our extension, ``single_master`` of the bus file's ``target``, on by default):
a command stream no single master sends (setpoints beyond one per period, two interleaved
SYNC sequences; :mod:`sim_target.frontends.master_guard`) disarms both drives with a
latched error (0.6 SYSTEM_LEVEL 0x2, 0.5 INVALID_STATE 0x1) until Clear_Errors; counted in
:attr:`TargetFrontEnd.second_master_trips`. See ``docs/odrive.md``, "One master per bus".

Fault injection: :attr:`TargetFrontEnd.faults` (:mod:`sim_target.frontends.faults`).

Units: turns, turns/s, Nm, A, V, seconds.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

import can

from hal.odrive import can_codec as codec
from sim_target.frontends.can_dispatch import CanCommands
from sim_target.frontends.can_periodic import CyclicMessages
from sim_target.frontends.can_replies import CanReplies
from sim_target.frontends.frontend_base import (
    POLL_S,
    STOP_MAX_SECONDS,
    STOP_REQUESTED,
    Deadlines,
    TargetFrontEnd,
)
from sim_target.target_core import TargetCore

__all__ = ["BusLostError", "CanTarget"]

log = logging.getLogger(__name__)


class BusLostError(RuntimeError):
    """The transport failed for good (e.g. the python-can-remote server went away)."""


class CanTarget(TargetFrontEnd):
    """Two emulated ODrive CAN Simple nodes (``core.node_ids``) on a python-can bus.

    The firmware line is ``core.fw``: frames are decoded and encoded with that line's table
    (:data:`hal.odrive.can_codec.TABLES`), and the watchdog feed rule is that line's:

    * 0.5 (ODrive firmware fw-v0.5.6, ``can_simple.cpp``): every frame addressed to the
      axis feeds it before it is looked at, requests, unknown and malformed frames
      included;
    * 0.6: the setpoint messages Set_Input_Pos, Set_Input_Vel and Set_Input_Torque.

    Frames on node 63 (0.6's broadcast id) go to both axes. Unknown command ids on our
    nodes are answered as the firmware answers them: not at all (counted in
    ``unknown``). Counters (all ints): ``frames_rx``, ``frames_tx``, ``tx_errors``,
    ``rx_errors``, ``requests``, ``ignored``, ``unknown``, ``malformed`` (with
    ``malformed_reasons`` per codec reason), plus those of :class:`TargetFrontEnd`.
    """

    def __init__(self, core: TargetCore, bus: can.BusABC, period_s: float,
                 lockstep: bool = True, *, clock: Callable[[], float] = time.monotonic,
                 auto_lockstep: bool = False) -> None:
        """Serve ``core``'s two nodes on ``bus``.

        Args:
            core: The emulated drives and plant; ``core.node_ids`` are the CAN node ids.
            bus: Any python-can bus; :meth:`close` shuts it down.
            period_s: Control period [s] (one SYNC in lockstep, one deadline in real time).
            lockstep: True: time moves only on SYNC; False: on ``clock``.
            clock: Wall clock [s] for the real-time mode (tests may pass a fake one).
            auto_lockstep: In real time, switch to lockstep for good at the first SYNC
                (the default of a bare ``rbfbot sim``).
        """
        super().__init__(core, period_s, lockstep, clock=clock, auto_lockstep=auto_lockstep)
        self.bus = bus
        self.fw = core.fw
        self.replies = CanReplies(core, self.faults)
        self.cyclic = CyclicMessages(core.spec, self.fw)
        self.commands = CanCommands(self)
        self.frames_rx = 0
        self.frames_tx = 0
        self.tx_errors = 0
        self.rx_errors = 0
        self.requests = 0
        self.ignored = 0
        self.unknown = 0
        self.malformed = 0
        self.malformed_reasons: dict[str, int] = {}

    @property
    def node_ids(self) -> tuple[int, int]:
        """Current node ids (right, left); Address / Set_Axis_Node_ID may change them."""
        return self.core.node_ids

    def rebooting(self, idx: int) -> bool:
        """True while axis index ``idx`` is in its reboot gap."""
        return self.commands.rebooting(idx)

    # ----------------------------------------------------------------- receive

    def poll(self, timeout_s: float | None = 0.0) -> bool:
        """Receive and handle at most one frame, waiting up to ``timeout_s`` [s].

        Returns True if a frame was received. A ``can.CanError`` from the bus is counted in
        ``rx_errors``; any other failure of the bus raises :class:`BusLostError`.
        """
        try:
            msg = self.bus.recv(timeout_s)
        except can.CanError as exc:
            self.rx_errors += 1
            log.warning("CAN receive error: %s", exc)
            if timeout_s:
                time.sleep(min(timeout_s, 0.01))
            return False
        except Exception as exc:  # any transport failure ends the target
            raise BusLostError(f"CAN bus lost: {exc!r}") from exc
        if msg is None:
            return False
        self.handle(msg)
        return True

    def handle(self, msg: can.Message) -> None:
        """Handle one received frame (never raises for any frame content)."""
        self.frames_rx += 1
        ts = msg.timestamp
        wall_s = ts if isinstance(ts, float) and math.isfinite(ts) and ts > 0.0 else time.time()
        if msg.is_error_frame or msg.is_extended_id:
            self.ignored += 1
            return
        arb = msg.arbitration_id
        if arb == codec.SYNC_ID:
            try:
                _, m = codec.decode(arb, bytes(msg.data), bool(msg.is_remote_frame), self.fw)
            except codec.FrameError as exc:
                self._malformed(exc.reason)
                return
            assert isinstance(m, codec.Sync)
            self.on_sync(m.seq)
            return
        if not 0 <= arb <= 0x7FF:
            self._malformed("unknown_id")
            return
        targets = self._addressed(arb >> 5)
        if not targets:
            return
        if self.fw == codec.FW_05:  # 0.5: any frame addressed to the axis feeds it
            for i in targets:
                self.command(i, "feed", lambda ax, now: ax.feed_watchdog(now))
        try:
            _, m = codec.decode(arb, bytes(msg.data), bool(msg.is_remote_frame), self.fw)
        except codec.FrameError as exc:
            if exc.reason == "unknown_id":
                self.unknown += 1  # the firmware does not answer unknown commands
                return
            self._malformed(exc.reason)
            return
        for i in targets:
            self.commands.dispatch(i, m, wall_s)

    def _addressed(self, node: int) -> list[int]:
        """The axis indices a frame to ``node`` is for (none: counted as ignored): ours,
        both on 0.6's broadcast id, none in a reboot gap."""
        idx = self.core.axis_index(node)
        if idx is not None:
            targets = [idx]
        elif node == codec.UNADDRESSED_NODE_ID and self.fw == codec.FW_06:
            targets = [0, 1]
        else:
            self.ignored += 1  # another node's frame
            return []
        targets = [i for i in targets if not self.rebooting(i)]
        if not targets:
            self.ignored += 1
        return targets

    def _malformed(self, reason: str) -> None:
        self.malformed += 1
        self.malformed_reasons[reason] = self.malformed_reasons.get(reason, 0) + 1

    # ----------------------------------------------------------------- time

    def on_sync(self, seq: int) -> None:
        """Handle SYNC ``seq``: in lockstep advance one period and send the cyclic frames.

        In real time with ``auto_lockstep`` the first SYNC switches to lockstep for good;
        the cyclic schedules restart then, so that from that SYNC on the frames are those
        of an explicit lockstep run.
        """
        if self._on_sync(seq, "SYNC"):
            self._emit(encoders=True)

    def _entered_lockstep(self) -> None:
        # From here on exactly as an explicit lockstep run: the cyclic schedules restart
        # (heartbeats with this first SYNC).
        self.cyclic.restart()

    def _emit(self, encoders: bool) -> None:
        """Send encoder estimates (if ``encoders`` or due), heartbeats and the other cyclic
        messages (if due); nothing for a drive in its reboot gap."""
        live = [i for i in (0, 1) if not self.rebooting(i)]
        for cmd in self.cyclic.due(self.core.t_s, encoders):
            for i in live:
                reply = self.replies.reply(i, cmd)
                if reply is not None:
                    self.send(self.node_ids[i], reply)

    def send(self, node_id: int, message: codec.CanMessage) -> None:
        """Encode ``message`` of node ``node_id`` and send it. Encoding and bus errors are
        counted in ``tx_errors``; any other failure of the bus raises :class:`BusLostError`."""
        try:
            arb, data = codec.encode(node_id, message, self.fw)
        except codec.FrameError as exc:
            self.tx_errors += 1
            log.warning("cannot encode %r: %s", message, exc)
            return
        frame = can.Message(arbitration_id=arb, data=data, is_extended_id=False)
        try:
            self.bus.send(frame)
        except can.CanError as exc:
            self.tx_errors += 1
            log.debug("CAN send error: %s", exc)
            return
        except Exception as exc:  # any transport failure ends the target
            raise BusLostError(f"CAN bus lost: {exc!r}") from exc
        self.frames_tx += 1

    # ----------------------------------------------------------------- serving loop

    def run(self, max_seconds: float | None = None) -> str:
        """Serve until :meth:`request_stop` or until ``max_seconds`` of simulated time.

        Returns :data:`STOP_REQUESTED` or :data:`STOP_MAX_SECONDS` (a CAN host's
        disconnection cannot be detected). Raises :class:`BusLostError` if the bus fails.
        """
        if max_seconds is not None:
            self.max_seconds = max_seconds
        dl: Deadlines | None = None
        while not self._stop:
            if self.lockstep:
                if self._time_up():
                    return STOP_MAX_SECONDS
                self.poll(POLL_S)
                continue
            if dl is None:
                self.deadlines = dl = Deadlines(self.period_s, self._clock)
            if self._step_due(dl):
                self._emit(encoders=False)
            if self._time_up():
                return STOP_MAX_SECONDS
            # Handle everything already queued, then sleep in recv until the deadline.
            if not self.poll(min(dl.timeout(), POLL_S)):
                continue
            while (not self._stop and not self.lockstep and dl.timeout() > 0.0
                   and self.poll(0.0)):
                pass
        return STOP_REQUESTED

    def _link_stats(self) -> dict[str, object]:
        return {
            "frames_rx": self.frames_rx, "frames_tx": self.frames_tx,
            "requests": self.requests, "ignored": self.ignored, "unknown": self.unknown,
            "malformed": self.malformed, "odrive_fw": self.fw, "tx_errors": self.tx_errors,
            "rx_errors": self.rx_errors,
        }

    def close(self) -> None:
        """Shut the bus down (idempotent)."""
        try:
            self.bus.shutdown()
        except Exception as exc:  # closing must not fail the exit path
            log.debug("bus shutdown: %s", exc)
            # A transport whose connection is already gone (python-can-remote) fails in
            # its own shutdown before marking itself shut down; mark it, or its __del__
            # retries and prints the same error at exit.
            try:
                can.BusABC.shutdown(self.bus)
            except Exception as exc2:
                log.debug("bus base shutdown: %s", exc2)
