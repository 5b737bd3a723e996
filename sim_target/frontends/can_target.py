"""CAN Simple front-end of the SIL target: two emulated ODrive nodes on a python-can bus.

:class:`CanTarget` decodes every frame addressed to its two node ids with
:mod:`hal.odrive.can_codec`, turns it into a call on the emulated axis (through
:meth:`TargetCore.command`, so the configured transport delay applies) and answers ``Get_*``
requests on the same arbitration ID. It owns no clock of its own in lockstep mode.

Lockstep (``lockstep=True``): simulated time only moves on our SYNC frame (ID 0x080). For
each SYNC the target, in this order,

1. advances the core by exactly one control period (``period_s``),
2. applies scheduled faults that have become due (``--fault``),
3. sends Get_Encoder_Estimates of ``node_ids[0]`` then of ``node_ids[1]``,
4. sends a Heartbeat of ``node_ids[0]`` then of ``node_ids[1]`` on the first SYNC and then
   whenever ``heartbeat_period_s`` of *simulated* time has passed since the previous one
   (``heartbeat_period_s = 0`` disables heartbeats, as ODrive's rate setting 0 does).

Real time (``lockstep=False``): :meth:`CanTarget.run` keeps absolute ``time.monotonic``
deadlines ``t0 + k * period_s`` and advances the core one period per deadline passed
(catching up step by step when late, see :class:`Deadlines`). After the steps due at one
wake-up it sends the encoder estimates if ``encoder_period_s`` has passed (0 = every
period) and heartbeats if ``heartbeat_period_s`` has passed. SYNC frames are ignored.

Watchdog: the setpoint and state commands (Set_Input_Torque, Set_Input_Vel,
Set_Axis_State, Set_Controller_Mode, Clear_Errors) call the axis methods, which feed the
watchdog according to the axis' feeding rule. ``Get_*`` requests and SYNC frames never
feed it.

Robustness: frames that fail to decode are counted in :attr:`CanTarget.malformed` (per
reason in :attr:`CanTarget.malformed_reasons`) and dropped; a decoded command whose value
the axis refuses (unknown state or mode) is counted in :attr:`CanTarget.rejected_commands`.
Frames for other node ids, extended-ID frames, error frames and drive->host payloads on our
IDs are ignored (counted in :attr:`CanTarget.ignored`).

Fault injection (tests, and ``--fault`` of ``rbfbot sim``): no control message of ours is
allowed on the ODrive IDs, so faults are methods (:meth:`TargetFrontEnd.inject_error`,
:meth:`TargetFrontEnd.stop_heartbeats`, :meth:`TargetFrontEnd.freeze_feedback`) or
:class:`FaultSpec` entries scheduled at a simulated time with
:meth:`TargetFrontEnd.schedule_fault`.

Units: turns, turns/s, Nm, A, V, seconds.
"""

from __future__ import annotations

import logging
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass

import can

from hal.odrive import can_codec as codec
from sim_target.odrive.axis import U32_MASK, AxisError, OdriveAxis
from sim_target.target_core import TargetCore

__all__ = [
    "AXIS_NAMES",
    "FAULT_KINDS",
    "STOP_HOST_DISCONNECTED",
    "STOP_MAX_SECONDS",
    "STOP_REQUESTED",
    "BusLostError",
    "CanTarget",
    "Deadlines",
    "FaultSpec",
    "TargetFrontEnd",
    "axis_number",
    "parse_fault",
]

log = logging.getLogger(__name__)
_fault_log = logging.getLogger("sim_target.faults")

AXIS_NAMES = ("right", "left")
"""Names of the two axes, in the order of ``node_ids`` / :attr:`TargetCore.axes`."""

FAULT_KINDS = ("drive_error", "heartbeat_stop", "feedback_freeze", "feedback_stop")
"""Fault kinds accepted by :func:`parse_fault`."""

STOP_REQUESTED = "stopped"
""":meth:`TargetFrontEnd.run` result: :meth:`TargetFrontEnd.request_stop` was called."""
STOP_MAX_SECONDS = "max_seconds"
""":meth:`TargetFrontEnd.run` result: the simulated-time limit was reached."""
STOP_HOST_DISCONNECTED = "host_disconnected"
""":meth:`TargetFrontEnd.run` result: the host closed the link (serial only)."""

_EPS_S = 1e-9
"""Tolerance [s] when comparing accumulated simulated time with a schedule."""
POLL_S = 0.1
"""Longest blocking wait [s] of a serving loop, so that a stop request is seen promptly."""
_SEQ_MASK = 0xFFFF_FFFF


class BusLostError(RuntimeError):
    """The transport failed for good (e.g. the python-can-remote server went away)."""


# --------------------------------------------------------------------------- faults


def axis_number(axis: int | str) -> int:
    """Index (0 right, 1 left) of ``axis`` given as an index or as ``"right"``/``"left"``.

    Raises:
        ValueError: Anything else.
    """
    if isinstance(axis, str):
        name = axis.strip().lower()
        if name in AXIS_NAMES:
            return AXIS_NAMES.index(name)
        raise ValueError(f"axis must be 'right' or 'left', got {axis!r}")
    if isinstance(axis, bool) or not isinstance(axis, int) or axis not in (0, 1):
        raise ValueError(f"axis index must be 0 (right) or 1 (left), got {axis!r}")
    return axis


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """A fault to inject at simulated time ``at_s`` [s].

    ``kind`` is one of :data:`FAULT_KINDS`; ``axis`` is 0 (right) or 1 (left); ``bits`` is
    the u32 error mask latched by ``drive_error`` (ignored by the other kinds).
    """

    kind: str
    axis: int
    at_s: float = 0.0
    bits: int = AxisError.INJECTED_FAULT

    def __post_init__(self) -> None:
        """Validate the fields (``ValueError``)."""
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind must be one of {FAULT_KINDS}, got {self.kind!r}")
        axis_number(self.axis)
        if not (math.isfinite(self.at_s) and self.at_s >= 0.0):
            raise ValueError(f"fault time must be a finite number >= 0 s, got {self.at_s!r}")
        if not 0 < self.bits <= U32_MASK:
            raise ValueError(f"fault error bits must be a non-zero u32, got {self.bits!r}")

    def __str__(self) -> str:
        """The spec in :func:`parse_fault` syntax."""
        bits = f":0x{self.bits:X}" if self.kind == "drive_error" else ""
        return f"{self.kind}:{AXIS_NAMES[self.axis]}{bits}@{self.at_s:g}"


_FAULT_RE = re.compile(
    r"(?P<kind>[a-z_]+):(?P<axis>[a-z]+)(?::(?P<bits>0[xX][0-9a-fA-F]+|\d+))?"
    r"(?:@(?P<at>[0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?))?"
)


def parse_fault(text: str) -> FaultSpec:
    """Parse ``KIND:AXIS[:BITS][@TIME]``, e.g. ``drive_error:right@5.0``.

    ``KIND`` is one of :data:`FAULT_KINDS`, ``AXIS`` is ``right`` or ``left``, ``BITS`` (only
    for ``drive_error``; decimal or 0x hex, default ``AxisError.INJECTED_FAULT`` = 0x400) is
    the latched error mask, ``TIME`` is the simulated time [s] at which the fault takes
    effect (default 0 = at once).

    Raises:
        ValueError: Malformed spec.
    """
    m = _FAULT_RE.fullmatch(text.strip())
    if m is None:
        raise ValueError(
            f"bad fault spec {text!r}; expected KIND:AXIS[:BITS][@TIME] with KIND in "
            f"{FAULT_KINDS} and AXIS right|left, e.g. drive_error:right@5.0")
    kind = m["kind"]
    if m["bits"] is not None and kind != "drive_error":
        raise ValueError(f"bad fault spec {text!r}: only drive_error takes error bits")
    bits = int(m["bits"], 0) if m["bits"] is not None else AxisError.INJECTED_FAULT
    at_s = float(m["at"]) if m["at"] is not None else 0.0
    return FaultSpec(kind, axis_number(m["axis"]), at_s, bits)


# --------------------------------------------------------------------------- wall clock


class Deadlines:
    """Absolute wall-clock deadlines ``t0 + k * period_s`` for the real-time mode.

    :meth:`take_due` returns how many periods have ended since the last call, so the caller
    advances the simulation one period per deadline and catches up after a late wake-up.
    When more than ``max_catchup_s`` of periods are overdue (the process was stopped or
    starved) the excess is skipped and counted in :attr:`skipped`: the simulation then
    runs slower than the wall clock instead of bursting through seconds of steps.
    """

    def __init__(self, period_s: float, clock: Callable[[], float] = time.monotonic,
                 max_catchup_s: float = 1.0) -> None:
        """``period_s`` > 0 [s]; ``clock`` returns seconds; ``max_catchup_s`` >= 0 [s]."""
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be finite and > 0, got {period_s!r}")
        self.period_s = float(period_s)
        self._clock = clock
        self._t0 = clock()
        self._k = 0
        self._max_steps = max(1, math.ceil(max_catchup_s / self.period_s))
        self.skipped = 0

    @property
    def next_deadline(self) -> float:
        """Clock time [s] at which the next period ends."""
        return self._t0 + (self._k + 1) * self.period_s

    def timeout(self) -> float:
        """Seconds until the next deadline (0 if it has passed)."""
        return max(0.0, self.next_deadline - self._clock())

    def take_due(self) -> int:
        """Number of periods that ended since the previous call (0 if none)."""
        elapsed = math.floor((self._clock() - self._t0) / self.period_s)
        n = elapsed - self._k
        if n <= 0:
            return 0
        if n > self._max_steps:
            extra = n - self._max_steps
            self.skipped += extra
            self._t0 += extra * self.period_s
            n = self._max_steps
        self._k += n
        return n


class _Every:
    """A schedule on simulated time: due at the first check, then every ``period_s``."""

    __slots__ = ("period_s", "_next_s")

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._next_s: float | None = None

    def due(self, t_s: float) -> bool:
        """True if an event is due at simulated time ``t_s`` [s] (and book the next one)."""
        if self.period_s <= 0.0:
            return True
        if self._next_s is None:
            self._next_s = t_s + self.period_s
            return True
        if t_s + _EPS_S < self._next_s:
            return False
        while self._next_s <= t_s + _EPS_S:
            self._next_s += self.period_s
        return True


# --------------------------------------------------------------------------- base


class TargetFrontEnd:
    """What the CAN and serial front-ends share: stepping, faults, limits, the stop flag.

    Attributes:
        core: The emulated drives and plant.
        period_s: Control period [s]: one SYNC (lockstep) or one deadline (real time).
        lockstep: True: time moves only on sync messages; False: on the wall clock.
        max_seconds: Stop :meth:`run` once this much simulated time [s] has passed
            (None = no limit).
        rejected_commands: Decoded commands the axis refused (unknown state or mode...).
        ignored_syncs: Sync messages received in real-time mode (ignored).
        sync_gaps: Syncs whose sequence number was not the previous one + 1 (mod 2**32).
    """

    def __init__(self, core: TargetCore, period_s: float, lockstep: bool) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be finite and > 0, got {period_s!r}")
        self.core = core
        self.period_s = float(period_s)
        self.lockstep = bool(lockstep)
        self.max_seconds: float | None = None
        self.rejected_commands = 0
        self.ignored_syncs = 0
        self.syncs = 0
        self.sync_gaps = 0
        self._last_seq: int | None = None
        self._faults: list[FaultSpec] = []
        self._frozen: list[tuple[float, float] | None] = [None, None]
        self._heartbeats_on = [True, True]
        self._feedback_on = [True, True]
        self._stop = False

    # ----------------------------------------------------------------- stop / limits

    def request_stop(self) -> None:
        """Ask :meth:`run` to return soon (safe to call from a signal handler)."""
        self._stop = True

    @property
    def stop_requested(self) -> bool:
        """True once :meth:`request_stop` was called."""
        return self._stop

    def _time_up(self) -> bool:
        return self.max_seconds is not None and self.core.t_s + _EPS_S >= self.max_seconds

    # ----------------------------------------------------------------- faults

    def inject_error(self, axis: int | str, bits: int = AxisError.INJECTED_FAULT) -> None:
        """Latch the error ``bits`` (non-zero u32) on ``axis`` now and disarm it to IDLE.

        ``axis``: 0/"right" or 1/"left". Takes effect at once (no transport delay).
        """
        i = axis_number(axis)
        self.core.axes[i].inject_error(bits, self.core.t_s)
        _fault_log.warning("fault: drive error 0x%X on the %s axis at t=%.4f s",
                    bits, AXIS_NAMES[i], self.core.t_s)

    def stop_heartbeats(self, axis: int | str) -> None:
        """Stop sending heartbeats for ``axis``, cyclic and requested (the drive still answers
        other requests and moves)."""
        i = axis_number(axis)
        self._heartbeats_on[i] = False
        _fault_log.warning("fault: heartbeats of the %s axis stopped at t=%.4f s",
                    AXIS_NAMES[i], self.core.t_s)

    def freeze_feedback(self, axis: int | str) -> None:
        """Freeze the reported encoder estimate of ``axis`` at its current value.

        Every later encoder report (cyclic, requested, ASCII ``f``) repeats the frozen
        position and velocity while the plant keeps moving: a stuck feedback path.
        """
        i = axis_number(axis)
        self._frozen[i] = self.core.encoders[i]
        _fault_log.warning("fault: feedback of the %s axis frozen at t=%.4f s",
                    AXIS_NAMES[i], self.core.t_s)

    def stop_feedback(self, axis: int | str) -> None:
        """Stop reporting encoder estimates of ``axis`` (cyclic and requested: CAN sends
        none, ASCII ``f`` gets no reply) while the drive keeps running: a lost feedback
        path, which the host sees as feedback that grows old."""
        i = axis_number(axis)
        self._feedback_on[i] = False
        _fault_log.warning("fault: feedback of the %s axis stopped at t=%.4f s",
                           AXIS_NAMES[i], self.core.t_s)

    def feedback_enabled(self, axis: int) -> bool:
        """False after :meth:`stop_feedback` for axis index ``axis``."""
        return self._feedback_on[axis]

    def heartbeats_enabled(self, axis: int | str) -> bool:
        """False after :meth:`stop_heartbeats` for ``axis``."""
        return self._heartbeats_on[axis_number(axis)]

    def schedule_fault(self, fault: FaultSpec) -> None:
        """Apply ``fault`` once simulated time reaches ``fault.at_s`` (at once if it has)."""
        self._faults.append(fault)
        self._faults.sort(key=lambda f: f.at_s)
        self._apply_due_faults()

    @property
    def pending_faults(self) -> tuple[FaultSpec, ...]:
        """Scheduled faults that have not taken effect yet."""
        return tuple(self._faults)

    def _apply_due_faults(self) -> None:
        while self._faults and self._faults[0].at_s <= self.core.t_s + _EPS_S:
            f = self._faults.pop(0)
            if f.kind == "drive_error":
                self.inject_error(f.axis, f.bits)
            elif f.kind == "heartbeat_stop":
                self.stop_heartbeats(f.axis)
            elif f.kind == "feedback_stop":
                self.stop_feedback(f.axis)
            else:
                self.freeze_feedback(f.axis)

    # ----------------------------------------------------------------- stepping

    def feedback(self, axis: int) -> tuple[float, float]:
        """Reported ``(pos turns, vel turns/s)`` of axis index ``axis`` in the drive frame."""
        frozen = self._frozen[axis]
        return frozen if frozen is not None else self.core.encoders[axis]

    def _step(self) -> None:
        """Advance one control period, then apply the faults that became due."""
        self.core.advance(self.period_s)
        self._apply_due_faults()

    def _step_due(self, dl: Deadlines) -> int:
        """Real time: advance one period per deadline passed since the last call (stopping
        at ``max_seconds``); returns the number of periods stepped."""
        steps = 0
        for _ in range(dl.take_due()):
            if self._time_up():
                break
            self._step()
            steps += 1
        return steps

    def _count_sync(self, seq: int) -> None:
        if self._last_seq is not None and seq != (self._last_seq + 1) & _SEQ_MASK:
            self.sync_gaps += 1
        self._last_seq = seq
        self.syncs += 1

    def _guard(self, what: str, fn: Callable[[OdriveAxis, float], object]
               ) -> Callable[[OdriveAxis, float], None]:
        """Wrap an axis command so that a refused value is counted, never raised.

        The core may run the command later (transport delay), inside ``advance``.
        """
        def run(axis: OdriveAxis, now_s: float) -> None:
            try:
                fn(axis, now_s)
            except ValueError as exc:
                self.rejected_commands += 1
                log.debug("%s refused: %s", what, exc)

        return run


# --------------------------------------------------------------------------- CAN


class CanTarget(TargetFrontEnd):
    """Two emulated ODrive CAN Simple nodes (``core.node_ids``) on a python-can bus.

    Counters (all ints): ``frames_rx``, ``frames_tx``, ``tx_errors``, ``rx_errors``,
    ``requests``, ``ignored``, ``malformed`` (with ``malformed_reasons`` per codec reason),
    plus those of :class:`TargetFrontEnd`.
    """

    def __init__(self, core: TargetCore, bus: can.BusABC, period_s: float,
                 lockstep: bool = True, *, clock: Callable[[], float] = time.monotonic) -> None:
        """Serve ``core``'s two nodes on ``bus``.

        Args:
            core: The emulated drives and plant; ``core.node_ids`` are the CAN node ids.
            bus: Any python-can bus; :meth:`close` shuts it down.
            period_s: Control period [s] (one SYNC in lockstep, one deadline in real time).
            lockstep: True: time moves only on SYNC; False: on ``clock``.
            clock: Wall clock [s] for the real-time mode (tests may pass a fake one).
        """
        super().__init__(core, period_s, lockstep)
        self.bus = bus
        self.node_ids = core.node_ids
        self._clock = clock
        spec = core.spec
        self._hb = _Every(spec.heartbeat_period_s)
        self._enc = _Every(spec.encoder_period_s)
        self.frames_rx = 0
        self.frames_tx = 0
        self.tx_errors = 0
        self.rx_errors = 0
        self.requests = 0
        self.ignored = 0
        self.malformed = 0
        self.malformed_reasons: dict[str, int] = {}
        self.deadlines: Deadlines | None = None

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
        if msg.is_error_frame or msg.is_extended_id:
            self.ignored += 1
            return
        arb = msg.arbitration_id
        if arb != codec.SYNC_ID:
            if not 0 <= arb <= 0x7FF:
                self._malformed("unknown_id")
                return
            idx = self.core.axis_index(arb >> 5)
            if idx is None:
                self.ignored += 1  # another node's frame
                return
        else:
            idx = None
        try:
            _, m = codec.decode(arb, bytes(msg.data), bool(msg.is_remote_frame))
        except codec.FrameError as exc:
            self._malformed(exc.reason)
            return
        if isinstance(m, codec.Sync):
            self.on_sync(m.seq)
            return
        assert idx is not None
        self._dispatch(idx, m)

    def _malformed(self, reason: str) -> None:
        self.malformed += 1
        self.malformed_reasons[reason] = self.malformed_reasons.get(reason, 0) + 1

    def _dispatch(self, idx: int, m: codec.CanMessage | codec.Request) -> None:
        core = self.core
        if isinstance(m, codec.Request):
            self._answer(idx, m.cmd)
        elif isinstance(m, codec.SetInputTorque):
            t = m.torque_nm
            core.command(idx, self._guard(
                "Set_Input_Torque", lambda ax, now: ax.set_input_torque(t, now)))
        elif isinstance(m, codec.SetInputVel):
            v, ff = m.vel_turns_s, m.torque_ff_nm
            core.command(idx, self._guard(
                "Set_Input_Vel", lambda ax, now: ax.set_input_vel(v, ff, now)))
        elif isinstance(m, codec.SetAxisState):
            s = m.requested_state
            core.command(idx, self._guard(
                "Set_Axis_State", lambda ax, now: ax.request_state(s, now)))
        elif isinstance(m, codec.SetControllerMode):
            cm, im = m.control_mode, m.input_mode
            core.command(idx, self._guard(
                "Set_Controller_Mode", lambda ax, now: ax.set_controller_mode(cm, im, now)))
        elif isinstance(m, codec.ClearErrors):
            core.command(idx, self._guard("Clear_Errors", lambda ax, now: ax.clear_errors(now)))
        elif isinstance(m, codec.Estop):
            core.command(idx, self._guard("Estop", lambda ax, now: ax.estop(now)))
        else:
            # A drive->host payload (Heartbeat, encoder estimates ...) on one of our IDs:
            # our own echo or a second drive with the same node id. Not a command.
            self.ignored += 1

    def _answer(self, idx: int, cmd: codec.Cmd) -> None:
        """Answer a Get_* request for axis index ``idx`` on the same arbitration ID."""
        self.requests += 1
        ax = self.core.axes[idx]
        reply: codec.CanMessage
        if cmd == codec.Cmd.HEARTBEAT:  # the host asks while lockstep time stands still
            if not self._heartbeats_on[idx]:
                return
            reply = codec.Heartbeat(*ax.heartbeat())
        elif cmd == codec.Cmd.GET_ENCODER_ESTIMATES:
            if not self._feedback_on[idx]:
                return
            reply = codec.EncoderEstimates(*self.feedback(idx))
        elif cmd == codec.Cmd.GET_ERROR:
            reply = codec.GetError(ax.errors, ax.disarm_reason)
        elif cmd == codec.Cmd.GET_IQ:
            iq = ax.iq_setpoint_a
            reply = codec.Iq(iq, iq)
        elif cmd == codec.Cmd.GET_BUS_VOLTAGE_CURRENT:
            reply = codec.BusVoltageCurrent(self.core.bus_voltage_v, self.core.bus_current_a(idx))
        else:  # GET_TORQUES: the only other requestable command
            reply = codec.Torques(ax.torque_setpoint_nm, ax.torque_output_nm)
        self._send(self.node_ids[idx], reply)

    # ----------------------------------------------------------------- time

    def on_sync(self, seq: int) -> None:
        """Handle SYNC ``seq``: in lockstep advance one period and send the cyclic frames."""
        if not self.lockstep:
            self.ignored_syncs += 1
            return
        self._count_sync(seq)
        self._step()
        self._emit(encoders=True)

    def _emit(self, encoders: bool) -> None:
        """Send encoder estimates (if ``encoders`` or due) and heartbeats (if due)."""
        t = self.core.t_s
        if encoders or self._enc.due(t):
            for i, node in enumerate(self.node_ids):
                if self._feedback_on[i]:
                    self._send(node, codec.EncoderEstimates(*self.feedback(i)))
        if self._hb.period_s > 0.0 and self._hb.due(t):
            for i, node in enumerate(self.node_ids):
                if self._heartbeats_on[i]:
                    err, state, result, done = self.core.axes[i].heartbeat()
                    self._send(node, codec.Heartbeat(err, state, result, done))

    def _send(self, node_id: int, message: codec.CanMessage) -> None:
        try:
            arb, data = codec.encode(node_id, message)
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
        if self.lockstep:
            while not self._stop:
                if self._time_up():
                    return STOP_MAX_SECONDS
                self.poll(POLL_S)
            return STOP_REQUESTED
        self.deadlines = dl = Deadlines(self.period_s, self._clock)
        while not self._stop:
            if self._step_due(dl):
                self._emit(encoders=False)
            if self._time_up():
                return STOP_MAX_SECONDS
            # Handle everything already queued, then sleep in recv until the deadline.
            if not self.poll(min(dl.timeout(), POLL_S)):
                continue
            while not self._stop and dl.timeout() > 0.0 and self.poll(0.0):
                pass
        return STOP_REQUESTED

    def stats(self) -> dict[str, object]:
        """Counters and the simulated time, for logging."""
        return {
            "t_s": round(self.core.t_s, 6), "syncs": self.syncs, "sync_gaps": self.sync_gaps,
            "frames_rx": self.frames_rx, "frames_tx": self.frames_tx,
            "requests": self.requests, "ignored": self.ignored, "malformed": self.malformed,
            "rejected_commands": self.rejected_commands, "tx_errors": self.tx_errors,
            "rx_errors": self.rx_errors, "ignored_syncs": self.ignored_syncs,
            "skipped_periods": self.deadlines.skipped if self.deadlines else 0,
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
