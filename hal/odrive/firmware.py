"""What the ODrive firmware defines whatever the transport (CAN Simple or ASCII).

* The firmware lines this project speaks: 0.5.x (:data:`FW_05`, as of ODrive firmware
  fw-v0.5.6) and 0.6.x (:data:`FW_06`, the default). The lines differ in their CAN Simple
  message tables, their ASCII property names and their error words.
* The axis states, control modes and input modes (``axis.current_state`` /
  ``requested_state``, ``controller.config.control_mode`` / ``input_mode``), the same on
  both lines.
* The axis error bits of each line: 0.5 has per-component words (``axis.error``,
  ``motor.error``, ``encoder.error``, ``controller.error``), 0.6 one ``active_errors``
  word (also its ``disarm_reason``); :data:`AXIS_ERROR_NAMES` names the axis-level bits.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Final

__all__ = [
    "AXIS_ERROR_ESTOP_REQUESTED_V05",
    "AXIS_ERROR_NAMES",
    "AXIS_ERROR_WATCHDOG_TIMER_EXPIRED_V05",
    "DEFAULT_FW",
    "ESTOP_REQUESTED",
    "FW_05",
    "FW_06",
    "FW_LINES",
    "WATCHDOG_TIMER_EXPIRED",
    "AxisState",
    "ControlMode",
    "InputMode",
    "check_fw",
    "describe_axis_error",
]

FW_05: Final = "0.5"
FW_06: Final = "0.6"
FW_LINES: Final = (FW_05, FW_06)
DEFAULT_FW: Final = FW_06
"""The current ODrive firmware line, used when none is given."""

# Error bits. 0.6: in Heartbeat.axis_error / GetError.active_errors / disarm_reason.
WATCHDOG_TIMER_EXPIRED: Final = 0x0100_0000
ESTOP_REQUESTED: Final = 0x0200_0000
# 0.5.x: the same conditions in axis_error.
AXIS_ERROR_WATCHDOG_TIMER_EXPIRED_V05: Final = 0x800
AXIS_ERROR_ESTOP_REQUESTED_V05: Final = 0x4000

AXIS_ERROR_NAMES: Final[dict[str, dict[int, str]]] = {
    FW_05: {
        0x1: "INVALID_STATE", 0x40: "MOTOR_FAILED", 0x80: "SENSORLESS_ESTIMATOR_FAILED",
        0x100: "ENCODER_FAILED", 0x200: "CONTROLLER_FAILED", 0x800: "WATCHDOG_TIMER_EXPIRED",
        0x1000: "MIN_ENDSTOP_PRESSED", 0x2000: "MAX_ENDSTOP_PRESSED",
        0x4000: "ESTOP_REQUESTED", 0x20000: "HOMING_WITHOUT_ENDSTOP", 0x40000: "OVER_TEMP",
        0x80000: "UNKNOWN_POSITION",
    },
    FW_06: {
        0x1: "INITIALIZING", 0x2: "SYSTEM_LEVEL", 0x4: "TIMING_ERROR",
        0x8: "MISSING_ESTIMATE", 0x10: "BAD_CONFIG", 0x20: "DRV_FAULT", 0x40: "MISSING_INPUT",
        0x100: "DC_BUS_OVER_VOLTAGE", 0x200: "DC_BUS_UNDER_VOLTAGE",
        0x400: "DC_BUS_OVER_CURRENT", 0x800: "DC_BUS_OVER_REGEN_CURRENT",
        0x1000: "CURRENT_LIMIT_VIOLATION", 0x2000: "MOTOR_OVER_TEMP",
        0x4000: "INVERTER_OVER_TEMP", 0x8000: "VELOCITY_LIMIT_VIOLATION",
        0x10000: "POSITION_LIMIT_VIOLATION", 0x100_0000: "WATCHDOG_TIMER_EXPIRED",
        0x200_0000: "ESTOP_REQUESTED", 0x400_0000: "SPINOUT_DETECTED",
        0x800_0000: "BRAKE_RESISTOR_DISARMED", 0x1000_0000: "THERMISTOR_DISCONNECTED",
        0x4000_0000: "CALIBRATION_ERROR",
    },
}
"""Axis error bit names per firmware line (0.5: ``axis.error``; 0.6: ``active_errors``)."""


def check_fw(fw: str) -> str:
    """Return ``fw`` if it is a known firmware line, else raise ``ValueError``."""
    if fw not in FW_LINES:
        raise ValueError(f"unknown ODrive firmware line {fw!r}; expected one of {FW_LINES}")
    return fw


def describe_axis_error(bits: int, fw: str = DEFAULT_FW) -> str:
    """``0x01000000 (WATCHDOG_TIMER_EXPIRED)``-style text for an axis error word of line ``fw``."""
    table = AXIS_ERROR_NAMES[check_fw(fw)]
    names = [name for bit, name in table.items() if bits & bit]
    rest = bits & ~sum(table) & 0xFFFF_FFFF
    if rest:
        names.append(f"other 0x{rest:08X}")
    return f"0x{bits:08X}" + (f" ({', '.join(names)})" if names else "")


class AxisState(IntEnum):
    """ODrive axis states (``axis.current_state`` / ``requested_state``).

    UNDEFINED (0) is ODrive's value for "no state yet"; a drive may report it at boot.
    """

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13


class ControlMode(IntEnum):
    """ODrive ``controller.config.control_mode``."""

    VOLTAGE = 0
    TORQUE = 1
    VELOCITY = 2
    POSITION = 3


class InputMode(IntEnum):
    """ODrive ``controller.config.input_mode``."""

    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    MIX_CHANNELS = 4
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6
    MIRROR = 7
    TUNING = 8
