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

Firmware line (``core.fw``): frames are decoded and encoded with that line's table, and the
watchdog is fed by that line's rule: on 0.5 every frame addressed to the axis (requests,
unknown and malformed frames included, as ``can_simple.cpp`` does); on 0.6 the setpoints
Set_Input_Pos / Set_Input_Vel / Set_Input_Torque. SYNC frames never feed it. See
``docs/odrive.md`` for every message and its status.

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
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

import can

from hal.odrive import can_codec as codec
from sim_target.frontends.master_guard import MasterGuard
from sim_target.odrive.axis import AxisError, OdriveAxis
from sim_target.odrive.endpoints import Endpoint, endpoint_table
from sim_target.odrive.errors import ERROR_BITS, U32_MASK
from sim_target.odrive.estimate import LINEAR_COUNT_CPR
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
        master_guard: The single-master check (None when the bus file's ``target`` says
            ``single_master: false``); see :mod:`sim_target.frontends.master_guard`.
        second_master_trips: How often a second master disarmed both drives.
        second_master_refused: Setpoints dropped while the drives wait for a clear.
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
        self.master_guard = MasterGuard(self.period_s) if core.spec.single_master else None
        self.second_master_trips = 0
        self.second_master_refused = 0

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
        self._frozen[i] = self.core.reported(i)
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
        return frozen if frozen is not None else self.core.reported(axis)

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

    # ----------------------------------------------------------------- one master

    def _setpoint_allowed(self, idx: int, key: object, wall_s: float) -> bool:
        """Count setpoint ``key`` for axis index ``idx`` with the single-master check; False
        when it must be dropped (the check tripped now, or earlier and no clear came)."""
        g = self.master_guard
        if g is None:
            return True
        if g.tripped:
            self.second_master_refused += 1
            return False
        reason = g.setpoint(idx, key, lockstep=self.lockstep, wall_s=wall_s)
        if reason is None:
            return True
        self._second_master(reason)
        self.second_master_refused += 1
        return False

    def _sync_seen(self, seq: int) -> None:
        """Count a lockstep SYNC with the single-master check."""
        g = self.master_guard
        if g is not None:
            reason = g.sync(seq)
            if reason is not None:
                self._second_master(reason)

    def _master_cleared(self) -> None:
        """An explicit clear (Clear_Errors / ``sc``): the single-master check starts over."""
        if self.master_guard is not None and self.master_guard.tripped:
            self.master_guard.reset()
            log.warning("rbfbot sim: errors cleared: commands accepted again at t=%.4f s",
                        self.core.t_s)

    def _second_master(self, reason: str) -> None:
        """Disarm both drives with the line's ``second_master`` error bit (latched until
        Clear_Errors / ``sc``) and say so once."""
        bits = ERROR_BITS[self.core.fw]["second_master"]
        for ax in self.core.axes:
            ax.inject_error(bits, self.core.t_s)
        self.second_master_trips += 1
        log.warning("rbfbot sim: a second master is commanding the drives (%s) at t=%.4f s: "
                    "both drives disarmed to IDLE with error 0x%X until Clear_Errors",
                    reason, self.core.t_s, bits)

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


REBOOT_GAP_S = 0.5
"""Simulated time [s] a rebooting drive is silent (no frames sent, frames received ignored)."""

_VERSION = codec.GetVersion(protocol_version=2, hw_version_major=4, hw_version_minor=4,
                            hw_version_variant=58, fw_version_major=0, fw_version_minor=6,
                            fw_version_revision=10, fw_version_unreleased=0)
"""What the emulated 0.6 drive answers to Get_Version (an ODrive Pro on fw 0.6.10)."""
_TEMPERATURE_C = 25.0
"""FET and motor temperature [deg C] the emulated drives report."""

_SETPOINTS = (codec.SetInputTorque, codec.SetInputVel, codec.SetInputPos)


class CanTarget(TargetFrontEnd):
    """Two emulated ODrive CAN Simple nodes (``core.node_ids``) on a python-can bus.

    The firmware line is ``core.fw``: frames are decoded and encoded with that line's table
    (:data:`hal.odrive.can_codec.TABLES`), and the watchdog feed rule is that line's:

    * 0.5 (``can_simple.cpp`` at fw-v0.5.6): every frame addressed to the axis feeds it
      before it is looked at, requests, unknown and malformed frames included;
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
        super().__init__(core, period_s, lockstep)
        self.bus = bus
        self.fw = core.fw
        self._clock = clock
        self.auto_lockstep = bool(auto_lockstep)
        spec = core.spec
        self._hb = _Every(spec.heartbeat_period_s)
        self._enc = _Every(spec.encoder_period_s)
        self._cyclic: list[tuple[_Every, codec.Cmd]] = []
        if self.fw == codec.FW_06:
            for period, cmd in ((spec.error_period_s, codec.Cmd.GET_ERROR),
                                (spec.iq_period_s, codec.Cmd.GET_IQ),
                                (spec.temperature_period_s, codec.Cmd.GET_TEMPERATURE),
                                (spec.bus_voltage_period_s, codec.Cmd.GET_BUS_VOLTAGE_CURRENT),
                                (spec.torques_period_s, codec.Cmd.GET_TORQUES),
                                (spec.powers_period_s, codec.Cmd.GET_POWERS)):
                if period > 0.0:
                    self._cyclic.append((_Every(period), cmd))
        self._reboot_until = [-math.inf, -math.inf]
        self._endpoints = endpoint_table()
        self.frames_rx = 0
        self.frames_tx = 0
        self.tx_errors = 0
        self.rx_errors = 0
        self.requests = 0
        self.ignored = 0
        self.unknown = 0
        self.malformed = 0
        self.malformed_reasons: dict[str, int] = {}
        self.deadlines: Deadlines | None = None
        self._rx_wall_s = 0.0

    @property
    def node_ids(self) -> tuple[int, int]:
        """Current node ids (right, left); Address / Set_Axis_Node_ID may change them."""
        return self.core.node_ids

    def rebooting(self, idx: int) -> bool:
        """True while axis index ``idx`` is in its reboot gap."""
        return self.core.t_s + _EPS_S < self._reboot_until[idx]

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
        self._rx_wall_s = ts if isinstance(ts, float) and math.isfinite(ts) and ts > 0.0 \
            else time.time()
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
        node = arb >> 5
        idx = self.core.axis_index(node)
        if idx is not None:
            targets = [idx]
        elif node == codec.UNADDRESSED_NODE_ID and self.fw == codec.FW_06:
            targets = [0, 1]
        else:
            self.ignored += 1  # another node's frame
            return
        targets = [i for i in targets if not self.rebooting(i)]
        if not targets:
            self.ignored += 1
            return
        if self.fw == codec.FW_05:  # 0.5: any frame addressed to the axis feeds it
            for i in targets:
                self.core.command(i, self._guard("feed", lambda ax, now: ax.feed_watchdog(now)))
        try:
            _, m = codec.decode(arb, bytes(msg.data), bool(msg.is_remote_frame), self.fw)
        except codec.FrameError as exc:
            if exc.reason == "unknown_id":
                self.unknown += 1  # the firmware does not answer unknown commands
                return
            self._malformed(exc.reason)
            return
        for i in targets:
            self._dispatch(i, m)

    def _malformed(self, reason: str) -> None:
        self.malformed += 1
        self.malformed_reasons[reason] = self.malformed_reasons.get(reason, 0) + 1

    def _cmd(self, idx: int, what: str, fn: Callable[[OdriveAxis, float], object]) -> None:
        self.core.command(idx, self._guard(what, fn))

    def _dispatch(self, idx: int, m: codec.CanMessage | codec.Request) -> None:
        c = codec
        if isinstance(m, c.Request):
            self._answer(idx, m.cmd)
        elif isinstance(m, _SETPOINTS) and not self._setpoint_allowed(idx, m, self._rx_wall_s):
            return
        elif isinstance(m, c.SetInputTorque):
            t = m.torque_nm
            self._cmd(idx, "Set_Input_Torque", lambda ax, now: ax.set_input_torque(t, now))
        elif isinstance(m, c.SetInputVel):
            v, ff = m.vel_turns_s, m.torque_ff_nm
            self._cmd(idx, "Set_Input_Vel", lambda ax, now: ax.set_input_vel(v, ff, now))
        elif isinstance(m, c.SetInputPos):
            p, vff, tff = m.pos_turns, m.vel_ff_turns_s, m.torque_ff_nm
            self._cmd(idx, "Set_Input_Pos", lambda ax, now: ax.set_input_pos(p, vff, tff, now))
        elif isinstance(m, c.SetAxisState):
            st = m.requested_state
            self._cmd(idx, "Set_Axis_State", lambda ax, now: ax.request_state(st, now))
        elif isinstance(m, c.SetControllerMode):
            cm, im = m.control_mode, m.input_mode
            self._cmd(idx, "Set_Controller_Mode",
                      lambda ax, now: ax.set_controller_mode(cm, im, now))
        elif isinstance(m, c.SetLimits):
            vl, cl = m.vel_limit_turns_s, m.current_limit_a
            self._cmd(idx, "Set_Limits", lambda ax, now: ax.set_limits(vl, cl, now))
        elif isinstance(m, c.SetTrajVelLimit):
            tv = m.vel_limit_turns_s
            self._cmd(idx, "Set_Traj_Vel_Limit", lambda ax, now: ax.set_traj_vel_limit(tv, now))
        elif isinstance(m, c.SetTrajAccelLimits):
            a, d = m.accel_limit_turns_s2, m.decel_limit_turns_s2
            self._cmd(idx, "Set_Traj_Accel_Limits",
                      lambda ax, now: ax.set_traj_accel_limits(a, d, now))
        elif isinstance(m, c.SetTrajInertia):
            j = m.inertia_nm_per_turn_s2
            self._cmd(idx, "Set_Traj_Inertia", lambda ax, now: ax.set_traj_inertia(j, now))
        elif isinstance(m, c.SetPosGain):
            g = m.pos_gain
            self._cmd(idx, "Set_Pos_Gain", lambda ax, now: ax.set_pos_gain(g, now))
        elif isinstance(m, c.SetVelGains):
            vg, vi = m.vel_gain, m.vel_integrator_gain
            self._cmd(idx, "Set_Vel_Gains", lambda ax, now: ax.set_vel_gains(vg, vi, now))
        elif isinstance(m, c.SetAbsolutePosition):
            ap = m.pos_turns
            self._cmd(idx, "Set_Absolute_Position",
                      lambda ax, now: ax.set_absolute_position(ap, now))
        elif isinstance(m, c.SetLinearCount):
            turns = m.count / LINEAR_COUNT_CPR
            self._cmd(idx, "Set_Linear_Count",
                      lambda ax, now: ax.set_absolute_position(turns, now))
        elif isinstance(m, c.ClearErrors):
            self._master_cleared()
            # 0.5 clears the whole board (odrv.clear_errors()); 0.6 the addressed drive.
            for i in ((0, 1) if self.fw == c.FW_05 else (idx,)):
                self._cmd(i, "Clear_Errors", lambda ax, now: ax.clear_errors(now))
        elif isinstance(m, c.Estop):
            self._cmd(idx, "Estop", lambda ax, now: ax.estop(now))
        elif isinstance(m, c.Reboot):
            self._reboot(idx, m.action)
        elif isinstance(m, c.Address):
            if m.serial_number == self.core.serial_numbers[idx]:
                self._set_node_id(idx, m.node_id)
        elif isinstance(m, c.SetAxisNodeId):
            self._set_node_id(idx, m.node_id)
        elif isinstance(m, c.Opaque) and m.cmd == c.Cmd.RX_SDO and self.fw == c.FW_06:
            self._sdo(idx, m.data)
        elif isinstance(m, c.SetAxisStartupConfig | c.StartAnticogging | c.EnterDfu
                        | c.Opaque):
            # Accepted by the firmware but not emulated (startup config is a no-op there
            # too): answered as the firmware answers an unknown request, not at all.
            self.unknown += 1
        else:
            # A drive->host payload (Heartbeat, encoder estimates ...) on one of our IDs:
            # our own echo or a second drive with the same node id. Not a command.
            self.ignored += 1

    def _sdo(self, idx: int, data: bytes) -> None:
        """0.6 RxSdo: read (answered with TxSdo) or write one endpoint of
        :func:`~sim_target.odrive.endpoints.endpoint_table`. Unknown ids, short frames and
        other opcodes get no answer (counted in ``unknown``)."""
        if len(data) < 4:
            self.unknown += 1
            return
        opcode, eid, _ = struct.unpack_from("<BHB", data)
        ep = self._endpoints.get(eid)
        if ep is None or opcode not in (0, 1):
            self.unknown += 1
            return
        local = ep.path.removeprefix("axis0.")
        if ep.type == "function":
            if opcode != 1 or len(data) < 4 + ep.in_struct.size:
                self.rejected_commands += 1
                return
            self._call(idx, ep, data)
            return
        if opcode == 0:
            self.requests += 1
            value: float | int | bool
            if local == "vbus_voltage":
                value = self.core.bus_voltage_v
            elif local == "ibus":
                value = self.core.bus_current_a(idx)
            else:
                text = self.core.axes[idx].read_property_exact(local)
                value = (text == "1" if ep.type == "bool"
                         else float(text) if ep.type == "float" else int(text))
            payload = struct.pack("<BHB", 0, eid, 0) + ep.struct.pack(value)
            self._send(self.node_ids[idx], codec.Opaque(codec.Cmd.TX_SDO, payload.ljust(8, b"\0")))
            return
        if not ep.writable or len(data) < 4 + ep.struct.size:
            self.rejected_commands += 1
            return
        (raw,) = ep.struct.unpack_from(data, 4)
        text = ("1" if raw else "0") if ep.type == "bool" else repr(raw)
        self._cmd(idx, f"RxSdo write {ep.path}",
                  lambda ax, now: ax.write_property(local, text, now))

    def _call(self, idx: int, ep: Endpoint, data: bytes) -> None:
        """Run a function endpoint (see :data:`~sim_target.odrive.endpoints.FUNCTIONS`)."""
        name = ep.path
        if name == "clear_errors":
            self._master_cleared()
            self._cmd(idx, "clear_errors()", lambda ax, now: ax.clear_errors(now))
        elif name == "save_configuration":
            self._cmd(idx, "save_configuration()", lambda ax, now: ax.save_configuration())
        elif name == "reboot":
            self._reboot(idx, 0)
        if ep.outputs:
            self.requests += 1
            outputs = (0.0,) if name == "get_adc_voltage" else ()
            payload = struct.pack("<BHB", 0, ep.id, 0) + ep.out_struct.pack(*outputs)
            self._send(self.node_ids[idx],
                       codec.Opaque(codec.Cmd.TX_SDO, payload.ljust(8, b"\0")))

    def _set_node_id(self, idx: int, node_id: int) -> None:
        if not 0 <= node_id < codec.UNADDRESSED_NODE_ID:
            self.rejected_commands += 1
            return
        ids = list(self.core.node_ids)
        ids[idx] = node_id
        self.core.node_ids = (ids[0], ids[1])
        log.info("%s axis now has node id %d", AXIS_NAMES[idx], node_id)

    def _reboot(self, idx: int, action: int) -> None:
        """0.5 reboots the board (both axes; no action byte), 0.6 the addressed drive."""
        if action not in (0, 1, 2):
            self.rejected_commands += 1
            return
        for i in ((0, 1) if self.fw == codec.FW_05 else (idx,)):
            self.core.axes[i].reboot(action, self.core.t_s)
            self._reboot_until[i] = self.core.t_s + REBOOT_GAP_S
        log.info("reboot (action %d) of %s at t=%.4f s", action,
                 "the board" if self.fw == codec.FW_05 else f"the {AXIS_NAMES[idx]} drive",
                 self.core.t_s)

    def _heartbeat(self, idx: int) -> codec.Heartbeat:
        err, state, result, done = self.core.axes[idx].heartbeat()
        if self.fw == codec.FW_05:
            return codec.Heartbeat(err, state, 0, done)
        return codec.Heartbeat(err, state, result, done)

    def _reply(self, idx: int, cmd: int) -> codec.CanMessage | None:
        """The message axis ``idx`` answers to a request for ``cmd`` (None: no answer)."""
        ax = self.core.axes[idx]
        C = codec.Cmd
        if cmd == C.HEARTBEAT:
            return self._heartbeat(idx) if self._heartbeats_on[idx] else None
        if cmd == C.GET_ENCODER_ESTIMATES:
            return codec.EncoderEstimates(*self.feedback(idx)) if self._feedback_on[idx] \
                else None
        if cmd == C.GET_IQ:
            return codec.Iq(ax.iq_setpoint_a, ax.iq_setpoint_a)
        if cmd == C.GET_BUS_VOLTAGE_CURRENT:
            return codec.BusVoltageCurrent(self.core.bus_voltage_v, self.core.bus_current_a(idx))
        if self.fw == codec.FW_06:
            if cmd == C.GET_VERSION:
                return _VERSION
            if cmd == C.GET_ERROR:
                return codec.GetError(ax.errors, ax.disarm_reason)
            if cmd == C.ADDRESS:
                return codec.Address(self.node_ids[idx], self.core.serial_numbers[idx])
            if cmd == C.GET_TEMPERATURE:
                return codec.Temperature(_TEMPERATURE_C, _TEMPERATURE_C)
            if cmd == C.GET_TORQUES:
                return codec.Torques(ax.torque_setpoint_nm, ax.torque_output_nm)
            if cmd == C.GET_POWERS:
                p = self.core.bus_current_a(idx) * self.core.bus_voltage_v
                return codec.Powers(p, p)
            return None
        if cmd == C.GET_MOTOR_ERROR:
            return codec.MotorError(0)
        if cmd == C.GET_ENCODER_ERROR:
            return codec.EncoderError(0)
        if cmd == C.GET_SENSORLESS_ERROR:
            return codec.SensorlessError(0)
        if cmd == C.GET_CONTROLLER_ERROR:
            return codec.ControllerError(0)
        if cmd == C.GET_ENCODER_COUNT:
            pos = self.feedback(idx)[0]
            shadow = max(-(1 << 31), min((1 << 31) - 1, round(pos * LINEAR_COUNT_CPR)))
            return codec.EncoderCount(shadow, shadow % LINEAR_COUNT_CPR)
        if cmd == C.GET_SENSORLESS_ESTIMATES:
            return codec.SensorlessEstimates(*self.feedback(idx))
        if cmd == C.GET_ADC_VOLTAGE:
            return codec.AdcVoltage(0.0)
        return None

    def _answer(self, idx: int, cmd: int) -> None:
        """Answer a request for axis index ``idx`` on the same arbitration ID."""
        self.requests += 1
        reply = self._reply(idx, cmd)
        if reply is not None:
            self._send(self.node_ids[idx], reply)

    # ----------------------------------------------------------------- time

    def on_sync(self, seq: int) -> None:
        """Handle SYNC ``seq``: in lockstep advance one period and send the cyclic frames.

        In real time with ``auto_lockstep`` the first SYNC switches to lockstep for good;
        the cyclic schedules restart then, so that from that SYNC on the frames are those
        of an explicit lockstep run.
        """
        if not self.lockstep:
            if not self.auto_lockstep:
                self.ignored_syncs += 1
                return
            self.lockstep = True
            self.auto_lockstep = False
            # From here on exactly as an explicit lockstep run: the cyclic schedules restart
            # (heartbeats with this first SYNC).
            self._hb = _Every(self._hb.period_s)
            self._enc = _Every(self._enc.period_s)
            self._cyclic = [(_Every(e.period_s), cmd) for e, cmd in self._cyclic]
            log.info("rbfbot sim: SYNC received at t=%.4f s: lockstep from now on",
                     self.core.t_s)
        self._count_sync(seq)
        self._sync_seen(seq)
        self._step()
        self._emit(encoders=True)

    def _emit(self, encoders: bool) -> None:
        """Send encoder estimates (if ``encoders`` or due), heartbeats and the other cyclic
        messages (if due); nothing for a drive in its reboot gap."""
        t = self.core.t_s
        live = [i for i in (0, 1) if not self.rebooting(i)]
        if encoders or self._enc.due(t):
            for i in live:
                if self._feedback_on[i]:
                    self._send(self.node_ids[i], codec.EncoderEstimates(*self.feedback(i)))
        if self._hb.period_s > 0.0 and self._hb.due(t):
            for i in live:
                if self._heartbeats_on[i]:
                    self._send(self.node_ids[i], self._heartbeat(i))
        for every, cmd in self._cyclic:
            if every.due(t):
                for i in live:
                    reply = self._reply(i, cmd)
                    if reply is not None:
                        self._send(self.node_ids[i], reply)

    def _send(self, node_id: int, message: codec.CanMessage) -> None:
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

    def stats(self) -> dict[str, object]:
        """Counters and the simulated time, for logging."""
        return {
            "t_s": round(self.core.t_s, 6), "syncs": self.syncs, "sync_gaps": self.sync_gaps,
            "frames_rx": self.frames_rx, "frames_tx": self.frames_tx,
            "requests": self.requests, "ignored": self.ignored, "unknown": self.unknown,
            "malformed": self.malformed, "odrive_fw": self.fw,
            "rejected_commands": self.rejected_commands, "tx_errors": self.tx_errors,
            "rx_errors": self.rx_errors, "ignored_syncs": self.ignored_syncs,
            "skipped_periods": self.deadlines.skipped if self.deadlines else 0,
            "second_master_trips": self.second_master_trips,
            "second_master_refused": self.second_master_refused,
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
