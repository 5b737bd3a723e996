"""What the safety supervisor reads and writes: its thresholds (:class:`SafetyConfig`, the
``safety`` section of the daemon file), the loop's figures of a cycle
(:class:`LoopFigures`) and the fault records it keeps (:class:`Fault`, :class:`FaultKind`).

Units: times in s (the loop's clock), torques in Nm, currents in A, voltages in V, wheel
positions in turns and speeds in turns/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from firmware_py.core.config import ConfigError, choice, rng
from hal.odrive.firmware import AxisState

__all__ = ["MAX_POSITION_TURNS", "WHEEL_NAMES", "Fault", "FaultKind", "LoopFigures",
           "SafetyConfig"]


class FaultKind(StrEnum):
    DRIVE_ERROR = "drive_error"
    AXIS_STATE = "axis_state"
    HEARTBEAT_TIMEOUT = "heartbeat_timeout"
    FEEDBACK_STALE = "feedback_stale"
    FEEDBACK_FROZEN = "feedback_frozen"
    NONFINITE_STATE = "nonfinite_state"
    NONFINITE_OUTPUT = "nonfinite_output"
    OVERRUNS = "overruns"
    BUS_ERROR = "bus_error"
    CONNECT_FAILED = "connect_failed"
    ARM_FAILED = "arm_failed"
    ENCODER_JUMP = "encoder_jump"
    FEEDBACK_IMPLAUSIBLE = "feedback_implausible"
    FOREIGN_MASTER = "foreign_master"
    SECOND_SOURCE = "second_source"



@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """Fault thresholds and the recovery policy (section ``safety`` of the daemon file)."""

    #: A drive whose last heartbeat is older than this is lost, s.
    heartbeat_timeout_s: float = field(default=0.25, metadata=rng(0.0, 60.0, lo_open=True))
    #: Feedback older than this many control periods is stale.
    feedback_stale_periods: int = field(default=5, metadata=rng(1, 1_000_000))
    #: Fault after this many new encoder messages in a row with bit-identical values while
    #: the wheel is under torque; 0 = off.
    feedback_frozen_count: int = field(default=50, metadata=rng(0, 1_000_000))
    #: The torque [Nm] from which a wheel counts as commanded for ``feedback_frozen_count``.
    feedback_frozen_min_torque_nm: float = field(default=0.02, metadata=rng(0.0, 1e3))
    #: Real time: fault when more overruns than this happen in a row.
    max_consecutive_overruns: int = field(default=5, metadata=rng(0, 1_000_000))
    #: Real time: fault when one late cycle made the loop skip more deadlines than this
    #: (a single long stall); 0 = off.
    max_missed_deadlines: int = field(default=25, metadata=rng(0, 1_000_000))
    #: Real time: fault when one period lasts longer than this, s; 0 = off.
    max_period_s: float = field(default=0.1, metadata=rng(0.0, 60.0))
    #: Fastest plausible wheel, turns/s: a larger position step between two encoder
    #: messages is a discontinuity (``encoder_jump``); 0 = off.
    max_wheel_speed_turns_s: float = field(default=50.0, metadata=rng(0.0, 1e6))
    #: Heartbeats and encoder estimates of a node may arrive this much faster than the
    #: drive sends them (0.5 = 50 %) before it is a ``second_source`` fault ...
    frame_rate_margin: float = field(default=0.5, metadata=rng(0.0, 100.0))
    #: ... plus this many messages early (jitter) ...
    frame_rate_burst: int = field(default=4, metadata=rng(1, 1_000_000))
    #: ... averaged over this long, s: a sender that stalled and catches up sends a burst
    #: (up to ``frame_rate_margin`` x this window of messages at once).
    frame_rate_window_s: float = field(default=0.5, metadata=rng(0.0, 60.0))
    #: Plausible DC bus voltage, V (ODrive: undervoltage trip 8 V, 56 V boards trip near
    #: 60 V); outside is ``feedback_implausible``.
    bus_voltage_min_v: float = field(default=8.0, metadata=rng(0.0, 1000.0))
    bus_voltage_max_v: float = field(default=60.0, metadata=rng(0.0, 1000.0))
    #: Motor torque constant, Nm/A (ODrive: 8.27 / KV; the SIL's 270 KV motor: 0.0306).
    torque_constant_nm_per_a: float = field(default=8.27 / 270.0,
                                            metadata=rng(0.0, 100.0, lo_open=True))
    #: |Iq| and |bus current| above this many times torque limit / torque constant are
    #: ``feedback_implausible``.
    current_margin: float = field(default=1.5, metadata=rng(1.0, 1000.0))
    #: Fault when the transport counted more bus errors than this since arming.
    max_bus_errors: int = field(default=0, metadata=rng(0, 1_000_000))
    #: Fault when a drive leaves closed-loop control while RUNNING.
    require_closed_loop: bool = True
    #: The axis state meaning closed-loop control (ODrive: 8).
    closed_loop_state: int = field(default=int(AxisState.CLOSED_LOOP_CONTROL), metadata=rng(0, 255))
    #: What to do after a fault: stay stopped (``none``) or re-arm (``rearm``).
    recovery: str = field(default="none", metadata=choice("none", "rearm"))
    #: Wait this long after requesting IDLE before re-arming, s.
    rearm_delay_s: float = field(default=1.0, metadata=rng(0.0, 3600.0))
    #: Re-arm at most this many times in the daemon's life.
    max_rearms: int = field(default=3, metadata=rng(0, 1_000_000))

    def validate(self, source: str, prefix: str) -> None:
        if not self.bus_voltage_min_v < self.bus_voltage_max_v:
            key = f"{prefix}.bus_voltage_min_v" if prefix else "bus_voltage_min_v"
            raise ConfigError(source, key, f"{self.bus_voltage_min_v:g} is not below "
                              f"bus_voltage_max_v ({self.bus_voltage_max_v:g}); allowed "
                              f"[0.0, bus_voltage_max_v)")


@dataclass(frozen=True, slots=True)
class Fault:
    """One detected fault.

    Attributes:
        kind: what went wrong.
        wheel: 0 right, 1 left, or None when not wheel-specific.
        figures: the numbers behind it (ages in s, counts, error bits ...).
        t_s: when it was detected, loop clock s.
        message: one readable line.
    """

    kind: FaultKind
    wheel: int | None
    figures: dict[str, float]
    t_s: float
    message: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (for telemetry and logs)."""
        return {"kind": self.kind.value, "wheel": self.wheel, "figures": dict(self.figures),
                "t_s": self.t_s, "message": self.message}


@dataclass(slots=True)
class LoopFigures:
    """What the loop tells the supervisor each cycle.

    Attributes:
        period_s: nominal control period, s.
        consecutive_overruns: overruns in a row up to this cycle.
        last_tau_nm: torques written in the previous cycle (right, left), Nm.
    """

    period_s: float
    consecutive_overruns: int = 0
    #: The torques written in the previous cycle (right, left), Nm.
    last_tau_nm: tuple[float, float] = (0.0, 0.0)
    #: The loop runs on the wall clock (False in lockstep: timing limits do not apply).
    realtime: bool = True
    #: Deadlines skipped just before this cycle.
    missed_deadlines: int = 0
    #: The measured length of the period that ended with this cycle, s.
    measured_period_s: float = 0.0


#: The wheels by index, as fault messages name them.
WHEEL_NAMES = ("right", "left")
#: No wheel turns this far in the daemon's life (a billion turns), turns.
MAX_POSITION_TURNS = 1e9
