"""Faults the SIL target injects into its emulated drives (tests, ``--fault`` of ``rbfbot sim``).

No control message of ours is allowed on the ODrive IDs, so faults are methods of
:class:`DriveFaults` or :class:`FaultSpec` entries scheduled at a simulated time:

* ``drive_error``: latch an error on one drive, which disarms it to IDLE;
* ``heartbeat_stop``: the drive sends no more heartbeats (it still answers and moves);
* ``feedback_freeze``: the reported encoder estimate stays at its value of that moment;
* ``feedback_stop``: no encoder estimates are reported any more (a lost feedback path).

Every fault is logged once (warning) on the ``sim_target.faults`` logger. Times in s.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass

from sim_target.odrive.axis import AxisError
from sim_target.odrive.errors import U32_MASK
from sim_target.target_core import TargetCore

__all__ = ["AXIS_NAMES", "EPS_S", "FAULT_KINDS", "DriveFaults", "FaultSpec", "axis_number",
           "parse_fault"]

_fault_log = logging.getLogger("sim_target.faults")

AXIS_NAMES = ("right", "left")
"""Names of the two axes, in the order of ``node_ids`` / :attr:`TargetCore.axes`."""

FAULT_KINDS = ("drive_error", "heartbeat_stop", "feedback_freeze", "feedback_stop")
"""Fault kinds accepted by :func:`parse_fault`."""

EPS_S = 1e-9
"""Tolerance [s] when comparing accumulated simulated time with a schedule."""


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


class DriveFaults:
    """The injected faults of the two drives of ``core``: what each drive still reports,
    and the faults scheduled for later.

    ``axis`` arguments are 0/"right" or 1/"left"; faults take effect at once (no transport
    delay).
    """

    def __init__(self, core: TargetCore) -> None:
        self.core = core
        self._scheduled: list[FaultSpec] = []
        self._frozen: list[tuple[float, float] | None] = [None, None]
        self._heartbeats_on = [True, True]
        self._feedback_on = [True, True]

    def inject_error(self, axis: int | str, bits: int = AxisError.INJECTED_FAULT) -> None:
        """Latch the error ``bits`` (non-zero u32) on ``axis`` now and disarm it to IDLE."""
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

    def schedule(self, fault: FaultSpec) -> None:
        """Apply ``fault`` once simulated time reaches ``fault.at_s`` (at once if it has)."""
        self._scheduled.append(fault)
        self._scheduled.sort(key=lambda f: f.at_s)
        self.apply_due()

    @property
    def pending(self) -> tuple[FaultSpec, ...]:
        """Scheduled faults that have not taken effect yet."""
        return tuple(self._scheduled)

    def apply_due(self) -> None:
        """Apply the scheduled faults whose time has come, in time order."""
        while self._scheduled and self._scheduled[0].at_s <= self.core.t_s + EPS_S:
            f = self._scheduled.pop(0)
            if f.kind == "drive_error":
                self.inject_error(f.axis, f.bits)
            elif f.kind == "heartbeat_stop":
                self.stop_heartbeats(f.axis)
            elif f.kind == "feedback_stop":
                self.stop_feedback(f.axis)
            else:
                self.freeze_feedback(f.axis)

    def feedback(self, axis: int) -> tuple[float, float]:
        """Reported ``(pos turns, vel turns/s)`` of axis index ``axis`` in the drive frame
        (the frozen value after :meth:`freeze_feedback`)."""
        frozen = self._frozen[axis]
        return frozen if frozen is not None else self.core.reported(axis)
