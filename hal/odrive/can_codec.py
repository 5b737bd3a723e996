"""Byte-level codec for ODrive CAN Simple, per firmware line (0.5.x / 0.6.x), plus our SIL SYNC.

This module is the single definition of the bytes of every CAN Simple message. It is shared
by the host-side HAL and the simulated drive: both call :func:`encode` and :func:`decode`
with the firmware line of the drive (``fw``: :data:`FW_05` or :data:`FW_06`, default 0.6).
It performs no I/O and reads no clocks.

Wire facts (``/work/shared/odrive/PROTOCOL.md``; ODrive's ``can_simple.cpp`` at fw-v0.5.6 and
its DBC for 0.5; ``can_simple_messages.hpp`` of ``ros_odrive`` for 0.6):

* 11-bit arbitration ID = ``node_id << 5 | cmd_id``; node_id 0..63, cmd_id 0..31. Each motor
  axis is its own node.
* Multi-byte fields are little-endian; floats are IEEE-754 float32, so a value survives a
  round trip only to float32 precision.
* Units: positions in turns, velocities in turns/s, torques in Nm, currents in A, voltages
  in V, temperatures in deg C, powers in W, gains in ODrive's units (see each message).
* An RTR frame, or (since firmware 0.5.5) an empty data frame, on a requestable ID asks the
  drive to answer on the same ID. :func:`decode` returns a :class:`Request` for those.

Where the lines differ (one table per line, :data:`TABLES`; everything else is shared):

==========  ==================================  =====================================
cmd         0.5.x                               0.6.x
==========  ==================================  =====================================
0x00        (CANopen NMT, ignored)              Get_Version
0x01        Heartbeat: flags motor @5 bit0,     Heartbeat: procedure_result @5,
            encoder @6 bit0, controller @7      trajectory_done @6 bit0
            bit0, trajectory_done @7 bit7
0x03        Get_Motor_Error (u64)               Get_Error (active_errors, disarm_reason)
0x04, 0x05  Get_Encoder_Error, Get_Sensorless_  RxSdo, TxSdo (not modelled: :class:`Opaque`)
            Error (u32)
0x06        Set_Axis_Node_ID (u32)              Address (u8 node_id, u48 serial number)
0x08        Set_Axis_Startup_Config (no-op)     -
0x0A        Get_Encoder_Count (i32, i32)        -
0x10        Start_Anticogging (DLC 0)           -
0x15        Get_Sensorless_Estimates            Get_Temperature (FET, motor)
0x16        Reboot, DLC 0                       Reboot, u8 action (0 reboot, 1 save, 2 erase)
0x18        Clear_Errors, DLC 0                 Clear_Errors, u8 identify
0x19        Set_Linear_Count (i32)              Set_Absolute_Position (f32 turns)
0x1C        Get_ADC_Voltage (f32)               Get_Torques (target, estimate)
0x1D        Get_Controller_Error (u32)          Get_Powers (electrical, mechanical)
0x1F        -                                   Enter_DFU_Mode (DLC 0)
==========  ==================================  =====================================

Error words differ too: 0.5 has per-component words (``axis.error`` in the heartbeat,
``motor.error``, ``encoder.error``, ``controller.error``), 0.6 one ``active_errors`` word;
see :data:`AXIS_ERROR_NAMES`. 0.5 firmware sends every reply with DLC 8 (zero padding);
:func:`encode` does the same for ``fw="0.5"``.

Accepted data lengths (DLC): every message has a natural payload length ``n``.
:func:`decode` accepts ``n`` and also 8, because 0.5-era senders and ODrive's own DBC pad
every frame to 8 bytes; padding bytes are ignored. Clear_Errors and Reboot accept DLC 0 on
both lines (the 0.5 form; identify / action 0). Messages without a modelled payload
(Estop, Start_Anticogging, Enter_DFU_Mode, the 0.5 Reboot/Clear_Errors, RxSdo/TxSdo...)
accept any DLC 0..8, as the firmware reads nothing from them.

SYNC (our lockstep SIL extension, not part of ODrive's protocol): arbitration ID
``SYNC_ID = 0x080`` (the CANopen SYNC ID; arithmetically node 4, cmd 0), payload u32
sequence number little-endian, DLC 4. It is bus-wide: :func:`decode` reports it with node
id :data:`BROADCAST_NODE` (-1). Consequence: node 4 cannot use Get_Version (0.6) on a bus
that carries our SYNC; use other node ids in SIL.

Every decoding problem raises :class:`FrameError` (a ``ValueError``) with a short
``reason``; encoding problems (value out of range for its field, NaN/inf, bad node id, a
message the line does not have) raise it too.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, fields
from enum import IntEnum
from typing import Any, ClassVar, Final, TypeAlias

__all__ = [
    "AXIS_ERROR_ESTOP_REQUESTED_V05",
    "AXIS_ERROR_NAMES",
    "AXIS_ERROR_WATCHDOG_TIMER_EXPIRED_V05",
    "BROADCAST_NODE",
    "DEFAULT_FW",
    "ESTOP_REQUESTED",
    "FW_05",
    "FW_06",
    "FW_LINES",
    "MAX_CMD_ID",
    "MAX_NODE_ID",
    "REQUESTABLE",
    "SYNC_ID",
    "TABLES",
    "UNADDRESSED_NODE_ID",
    "WATCHDOG_TIMER_EXPIRED",
    "AdcVoltage",
    "Address",
    "AxisState",
    "BusVoltageCurrent",
    "CanMessage",
    "ClearErrors",
    "Cmd",
    "ControlMode",
    "ControllerError",
    "EncoderCount",
    "EncoderError",
    "EncoderEstimates",
    "EnterDfu",
    "Estop",
    "FrameError",
    "GetError",
    "GetVersion",
    "Heartbeat",
    "InputMode",
    "Iq",
    "MotorError",
    "Opaque",
    "Powers",
    "Reboot",
    "Request",
    "SensorlessError",
    "SensorlessEstimates",
    "SetAbsolutePosition",
    "SetAxisNodeId",
    "SetAxisStartupConfig",
    "SetAxisState",
    "SetControllerMode",
    "SetInputPos",
    "SetInputTorque",
    "SetInputVel",
    "SetLimits",
    "SetLinearCount",
    "SetPosGain",
    "SetTrajAccelLimits",
    "SetTrajInertia",
    "SetTrajVelLimit",
    "SetVelGains",
    "StartAnticogging",
    "Sync",
    "Temperature",
    "Torques",
    "arbitration_id",
    "check_fw",
    "cmd_name",
    "decode",
    "decode_sync",
    "describe_axis_error",
    "encode",
    "encode_request",
    "encode_sync",
    "requestable",
    "split_id",
]

MAX_NODE_ID: Final = 63
MAX_CMD_ID: Final = 31
SYNC_ID: Final = 0x080
"""Arbitration ID of our lockstep SYNC frame (CANopen SYNC ID; equals node 4, cmd 0)."""
BROADCAST_NODE: Final = -1
"""Node id :func:`decode` reports for bus-wide frames (SYNC)."""
UNADDRESSED_NODE_ID: Final = 0x3F
"""0.6: node id of a drive without an address, and of the Address discovery request."""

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


class Cmd(IntEnum):
    """CAN Simple command ids (the low 5 bits of the arbitration ID).

    Names follow 0.6 where the lines share an id; the 0.5 names are aliases.
    """

    GET_VERSION = 0x00
    HEARTBEAT = 0x01
    ESTOP = 0x02
    GET_ERROR = 0x03
    GET_MOTOR_ERROR = 0x03
    RX_SDO = 0x04
    GET_ENCODER_ERROR = 0x04
    TX_SDO = 0x05
    GET_SENSORLESS_ERROR = 0x05
    ADDRESS = 0x06
    SET_AXIS_NODE_ID = 0x06
    SET_AXIS_STATE = 0x07
    SET_AXIS_STARTUP_CONFIG = 0x08
    GET_ENCODER_ESTIMATES = 0x09
    GET_ENCODER_COUNT = 0x0A
    SET_CONTROLLER_MODE = 0x0B
    SET_INPUT_POS = 0x0C
    SET_INPUT_VEL = 0x0D
    SET_INPUT_TORQUE = 0x0E
    SET_LIMITS = 0x0F
    START_ANTICOGGING = 0x10
    SET_TRAJ_VEL_LIMIT = 0x11
    SET_TRAJ_ACCEL_LIMITS = 0x12
    SET_TRAJ_INERTIA = 0x13
    GET_IQ = 0x14
    GET_TEMPERATURE = 0x15
    GET_SENSORLESS_ESTIMATES = 0x15
    REBOOT = 0x16
    GET_BUS_VOLTAGE_CURRENT = 0x17
    CLEAR_ERRORS = 0x18
    SET_ABSOLUTE_POSITION = 0x19
    SET_LINEAR_COUNT = 0x19
    SET_POS_GAIN = 0x1A
    SET_VEL_GAINS = 0x1B
    GET_TORQUES = 0x1C
    GET_ADC_VOLTAGE = 0x1C
    GET_POWERS = 0x1D
    GET_CONTROLLER_ERROR = 0x1D
    ENTER_DFU_MODE = 0x1F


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


class FrameError(ValueError):
    """A CAN frame (or a message to encode) is invalid.

    ``reason`` is one of:

    * ``"dlc"``: data length not valid for the command (includes truncated frames);
    * ``"unknown_id"``: arbitration ID outside 11 bits, or a cmd id the line does not have;
    * ``"non_finite"``: NaN or +-inf in a float field;
    * ``"rtr"``: RTR frame on an ID that is not requestable;
    * ``"range"``: value does not fit its field (encode side), e.g. u32 < 0, float32 overflow;
    * ``"node"``: node id outside 0..63 (or cmd id outside 0..31);
    * ``"type"``: object given to :func:`encode` is not a message of this module, or not
      one of the line ``fw``.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason: str = reason
        self.detail: str = detail


# --------------------------------------------------------------------------- IDs


def arbitration_id(node_id: int, cmd_id: int) -> int:
    """Return the 11-bit arbitration ID ``node_id << 5 | cmd_id``.

    Raises :class:`FrameError` (reason ``"node"``) unless 0 <= node_id <= 63 and
    0 <= cmd_id <= 31.
    """
    if not 0 <= node_id <= MAX_NODE_ID:
        raise FrameError("node", f"node_id {node_id!r} not in 0..{MAX_NODE_ID}")
    if not 0 <= cmd_id <= MAX_CMD_ID:
        raise FrameError("node", f"cmd_id {cmd_id!r} not in 0..{MAX_CMD_ID}")
    return (node_id << 5) | cmd_id


def split_id(arb_id: int) -> tuple[int, int]:
    """Split an 11-bit arbitration ID into ``(node_id, cmd_id)``.

    Raises :class:`FrameError` (reason ``"unknown_id"``) for IDs outside 0..0x7FF.
    """
    if not 0 <= arb_id <= 0x7FF:
        raise FrameError("unknown_id", f"arbitration id {arb_id!r} is not an 11-bit id")
    return arb_id >> 5, arb_id & 0x1F


# --------------------------------------------------------------------------- messages
# Shared by both lines unless the docstring names one.


@dataclass(frozen=True, slots=True)
class GetVersion:
    """Cmd 0x00 (0.6), drive -> host, on request: eight u8 fields. DLC 8."""

    protocol_version: int = 2
    hw_version_major: int = 0
    hw_version_minor: int = 0
    hw_version_variant: int = 0
    fw_version_major: int = 0
    fw_version_minor: int = 6
    fw_version_revision: int = 0
    fw_version_unreleased: int = 0
    CMD: ClassVar[Cmd] = Cmd.GET_VERSION


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Cmd 0x01, drive -> host, cyclic (default every 100 ms). DLC 8.

    0.6: u32 axis_error @0, u8 axis_state @4, u8 procedure_result @5, trajectory_done
    byte 6 bit 0, byte 7 = 0.

    0.5: u32 axis_error @0, u8 axis_state @4, motor_error_flag byte 5 bit 0,
    encoder_error_flag byte 6 bit 0, controller_error_flag byte 7 bit 0, trajectory_done
    byte 7 bit 7 (ODrive's 0.5.6 DBC; the 0.5.6 firmware leaves the three error flags 0).
    ``procedure_result`` does not exist there (encoded as nothing, decoded as 0).
    """

    axis_error: int
    axis_state: int
    procedure_result: int = 0
    trajectory_done: bool = False
    motor_error_flag: bool = False
    encoder_error_flag: bool = False
    controller_error_flag: bool = False
    CMD: ClassVar[Cmd] = Cmd.HEARTBEAT


@dataclass(frozen=True, slots=True)
class Estop:
    """Cmd 0x02, host -> drive: emergency stop (disarms, latches ESTOP_REQUESTED). DLC 0."""

    CMD: ClassVar[Cmd] = Cmd.ESTOP


@dataclass(frozen=True, slots=True)
class GetError:
    """Cmd 0x03 (0.6), drive -> host: u32 active_errors @0, u32 disarm_reason @4. DLC 8."""

    active_errors: int
    disarm_reason: int
    CMD: ClassVar[Cmd] = Cmd.GET_ERROR


@dataclass(frozen=True, slots=True)
class MotorError:
    """Cmd 0x03 (0.5), drive -> host: ``motor.error`` as u64 @0 (the 0.5.6 firmware sends
    64 bits; ODrive's DBC declares the low 32). DLC 8."""

    motor_error: int
    CMD: ClassVar[Cmd] = Cmd.GET_MOTOR_ERROR


@dataclass(frozen=True, slots=True)
class EncoderError:
    """Cmd 0x04 (0.5), drive -> host: ``encoder.error`` u32 @0. DLC 8 (padded)."""

    encoder_error: int
    CMD: ClassVar[Cmd] = Cmd.GET_ENCODER_ERROR


@dataclass(frozen=True, slots=True)
class SensorlessError:
    """Cmd 0x05 (0.5), drive -> host: ``sensorless_estimator.error`` u32 @0. DLC 8."""

    sensorless_error: int
    CMD: ClassVar[Cmd] = Cmd.GET_SENSORLESS_ERROR


@dataclass(frozen=True, slots=True)
class Address:
    """Cmd 0x06 (0.6), both directions: u8 node_id @0, u48 serial_number @1, byte 7 zero
    (DLC 8; DLC 7, as ODrive's enumeration example sends it, is accepted).

    Drive -> host: the answer to an RTR request on ``node_id << 5 | 0x06`` (or on node
    :data:`UNADDRESSED_NODE_ID`, a discovery request all drives answer). Host -> drive: a
    data frame whose serial number matches the drive's sets its node id.
    """

    node_id: int
    serial_number: int
    CMD: ClassVar[Cmd] = Cmd.ADDRESS


@dataclass(frozen=True, slots=True)
class SetAxisNodeId:
    """Cmd 0x06 (0.5), host -> drive: u32 new node id @0. DLC 8 in ODrive's DBC; 4 accepted."""

    node_id: int
    CMD: ClassVar[Cmd] = Cmd.SET_AXIS_NODE_ID


@dataclass(frozen=True, slots=True)
class SetAxisState:
    """Cmd 0x07, host -> drive: u32 requested_state (an :class:`AxisState`). DLC 4."""

    requested_state: int
    CMD: ClassVar[Cmd] = Cmd.SET_AXIS_STATE


@dataclass(frozen=True, slots=True)
class SetAxisStartupConfig:
    """Cmd 0x08 (0.5), host -> drive: "not implemented" in the firmware; any payload."""

    CMD: ClassVar[Cmd] = Cmd.SET_AXIS_STARTUP_CONFIG


@dataclass(frozen=True, slots=True)
class EncoderEstimates:
    """Cmd 0x09, drive -> host: f32 pos [turns] @0, f32 vel [turns/s] @4. DLC 8."""

    pos_turns: float
    vel_turns_s: float
    CMD: ClassVar[Cmd] = Cmd.GET_ENCODER_ESTIMATES


@dataclass(frozen=True, slots=True)
class EncoderCount:
    """Cmd 0x0A (0.5), drive -> host: i32 shadow_count @0, i32 count_in_cpr @4 [counts]."""

    shadow_count: int
    count_in_cpr: int
    CMD: ClassVar[Cmd] = Cmd.GET_ENCODER_COUNT


@dataclass(frozen=True, slots=True)
class SetControllerMode:
    """Cmd 0x0B, host -> drive: u32 control_mode @0, u32 input_mode @4. DLC 8."""

    control_mode: int
    input_mode: int
    CMD: ClassVar[Cmd] = Cmd.SET_CONTROLLER_MODE


@dataclass(frozen=True, slots=True)
class SetInputPos:
    """Cmd 0x0C, host -> drive: f32 pos [turns] @0, i16 vel_ff [0.001 turns/s] @4,
    i16 torque_ff [0.001 Nm] @6. DLC 8.

    The feed-forwards are rounded to the nearest 0.001 on encoding (so +-32.767 at most).
    """

    pos_turns: float
    vel_ff_turns_s: float = 0.0
    torque_ff_nm: float = 0.0
    CMD: ClassVar[Cmd] = Cmd.SET_INPUT_POS


@dataclass(frozen=True, slots=True)
class SetInputVel:
    """Cmd 0x0D, host -> drive: f32 vel [turns/s] @0, f32 torque_ff [Nm] @4. DLC 8."""

    vel_turns_s: float
    torque_ff_nm: float = 0.0
    CMD: ClassVar[Cmd] = Cmd.SET_INPUT_VEL


@dataclass(frozen=True, slots=True)
class SetInputTorque:
    """Cmd 0x0E, host -> drive: f32 torque [Nm] @0. DLC 4."""

    torque_nm: float
    CMD: ClassVar[Cmd] = Cmd.SET_INPUT_TORQUE


@dataclass(frozen=True, slots=True)
class SetLimits:
    """Cmd 0x0F, host -> drive: f32 velocity limit [turns/s] @0, f32 current limit [A] @4."""

    vel_limit_turns_s: float
    current_limit_a: float
    CMD: ClassVar[Cmd] = Cmd.SET_LIMITS


@dataclass(frozen=True, slots=True)
class StartAnticogging:
    """Cmd 0x10 (0.5), host -> drive: start anticogging calibration. DLC 0."""

    CMD: ClassVar[Cmd] = Cmd.START_ANTICOGGING


@dataclass(frozen=True, slots=True)
class SetTrajVelLimit:
    """Cmd 0x11, host -> drive: f32 ``trap_traj.config.vel_limit`` [turns/s]. DLC 4."""

    vel_limit_turns_s: float
    CMD: ClassVar[Cmd] = Cmd.SET_TRAJ_VEL_LIMIT


@dataclass(frozen=True, slots=True)
class SetTrajAccelLimits:
    """Cmd 0x12, host -> drive: f32 accel_limit @0, f32 decel_limit @4 [turns/s^2]. DLC 8."""

    accel_limit_turns_s2: float
    decel_limit_turns_s2: float
    CMD: ClassVar[Cmd] = Cmd.SET_TRAJ_ACCEL_LIMITS


@dataclass(frozen=True, slots=True)
class SetTrajInertia:
    """Cmd 0x13, host -> drive: f32 ``controller.config.inertia`` [Nm/(turn/s^2)]. DLC 4."""

    inertia_nm_per_turn_s2: float
    CMD: ClassVar[Cmd] = Cmd.SET_TRAJ_INERTIA


@dataclass(frozen=True, slots=True)
class Iq:
    """Cmd 0x14, drive -> host: f32 iq_setpoint [A] @0, f32 iq_measured [A] @4. DLC 8."""

    setpoint_a: float
    measured_a: float
    CMD: ClassVar[Cmd] = Cmd.GET_IQ


@dataclass(frozen=True, slots=True)
class Temperature:
    """Cmd 0x15 (0.6), drive -> host: f32 FET [deg C] @0, f32 motor [deg C] @4. DLC 8."""

    fet_c: float
    motor_c: float
    CMD: ClassVar[Cmd] = Cmd.GET_TEMPERATURE


@dataclass(frozen=True, slots=True)
class SensorlessEstimates:
    """Cmd 0x15 (0.5), drive -> host: f32 pos [turns] @0, f32 vel [turns/s] @4. DLC 8."""

    pos_turns: float
    vel_turns_s: float
    CMD: ClassVar[Cmd] = Cmd.GET_SENSORLESS_ESTIMATES


@dataclass(frozen=True, slots=True)
class Reboot:
    """Cmd 0x16, host -> drive. 0.6: u8 action (0 reboot, 1 save configuration and reboot,
    2 erase configuration and reboot), DLC 1. 0.5: DLC 0 (reboot; ``action`` must be 0)."""

    action: int = 0
    CMD: ClassVar[Cmd] = Cmd.REBOOT


@dataclass(frozen=True, slots=True)
class BusVoltageCurrent:
    """Cmd 0x17, drive -> host: f32 bus voltage [V] @0, f32 bus current [A] @4. DLC 8."""

    voltage_v: float
    current_a: float
    CMD: ClassVar[Cmd] = Cmd.GET_BUS_VOLTAGE_CURRENT


@dataclass(frozen=True, slots=True)
class ClearErrors:
    """Cmd 0x18, host -> drive. 0.6: u8 identify (1: blink the LED), DLC 1. 0.5: DLC 0.

    DLC 0 decodes as identify 0 on both lines.
    """

    identify: int = 0
    CMD: ClassVar[Cmd] = Cmd.CLEAR_ERRORS


@dataclass(frozen=True, slots=True)
class SetAbsolutePosition:
    """Cmd 0x19 (0.6), host -> drive: f32 position [turns] the encoder now reads. DLC 4."""

    pos_turns: float
    CMD: ClassVar[Cmd] = Cmd.SET_ABSOLUTE_POSITION


@dataclass(frozen=True, slots=True)
class SetLinearCount:
    """Cmd 0x19 (0.5), host -> drive: i32 encoder linear count [counts]. DLC 4 (8 in DBC)."""

    count: int
    CMD: ClassVar[Cmd] = Cmd.SET_LINEAR_COUNT


@dataclass(frozen=True, slots=True)
class SetPosGain:
    """Cmd 0x1A, host -> drive: f32 ``pos_gain`` [(turns/s)/turn]. DLC 4."""

    pos_gain: float
    CMD: ClassVar[Cmd] = Cmd.SET_POS_GAIN


@dataclass(frozen=True, slots=True)
class SetVelGains:
    """Cmd 0x1B, host -> drive: f32 vel_gain [Nm/(turn/s)] @0, f32 vel_integrator_gain
    [Nm/turn] @4. DLC 8."""

    vel_gain: float
    vel_integrator_gain: float
    CMD: ClassVar[Cmd] = Cmd.SET_VEL_GAINS


@dataclass(frozen=True, slots=True)
class Torques:
    """Cmd 0x1C (0.6), drive -> host: f32 torque_target [Nm] @0, f32 torque_estimate [Nm] @4."""

    target_nm: float
    estimate_nm: float
    CMD: ClassVar[Cmd] = Cmd.GET_TORQUES


@dataclass(frozen=True, slots=True)
class AdcVoltage:
    """Cmd 0x1C (0.5), drive -> host: f32 ADC voltage [V] @0. DLC 8 (padded)."""

    voltage_v: float
    CMD: ClassVar[Cmd] = Cmd.GET_ADC_VOLTAGE


@dataclass(frozen=True, slots=True)
class Powers:
    """Cmd 0x1D (0.6), drive -> host: f32 electrical [W] @0, f32 mechanical [W] @4. DLC 8."""

    electrical_w: float
    mechanical_w: float
    CMD: ClassVar[Cmd] = Cmd.GET_POWERS


@dataclass(frozen=True, slots=True)
class ControllerError:
    """Cmd 0x1D (0.5), drive -> host: ``controller.error`` u32 @0. DLC 8 (padded)."""

    controller_error: int
    CMD: ClassVar[Cmd] = Cmd.GET_CONTROLLER_ERROR


@dataclass(frozen=True, slots=True)
class EnterDfu:
    """Cmd 0x1F (0.6), host -> drive: enter the DFU bootloader. DLC 0."""

    CMD: ClassVar[Cmd] = Cmd.ENTER_DFU_MODE


@dataclass(frozen=True, slots=True)
class Opaque:
    """A valid ODrive message whose payload this codec does not model (0.6 RxSdo/TxSdo).

    ``cmd`` is the command id, ``data`` the payload as received.
    """

    cmd: int
    data: bytes


@dataclass(frozen=True, slots=True)
class Sync:
    """Our lockstep SIL SYNC frame (not ODrive's): ID 0x080, u32 seq little-endian, DLC 4.

    Each SYNC advances the simulated drives by one control period.
    """

    seq: int


@dataclass(frozen=True, slots=True)
class Request:
    """A request for a message: RTR frame, or empty data frame (0.5.5+)."""

    node_id: int
    cmd: Cmd


CanMessage: TypeAlias = (
    GetVersion | Heartbeat | Estop | GetError | MotorError | EncoderError | SensorlessError
    | Address | SetAxisNodeId | SetAxisState | SetAxisStartupConfig | EncoderEstimates
    | EncoderCount | SetControllerMode | SetInputPos | SetInputVel | SetInputTorque
    | SetLimits | StartAnticogging | SetTrajVelLimit | SetTrajAccelLimits | SetTrajInertia
    | Iq | Temperature | SensorlessEstimates | Reboot | BusVoltageCurrent | ClearErrors
    | SetAbsolutePosition | SetLinearCount | SetPosGain | SetVelGains | Torques | AdcVoltage
    | Powers | ControllerError | EnterDfu | Opaque | Sync
)
"""Any decoded payload dataclass of this module (not :class:`Request`)."""

# --------------------------------------------------------------------------- tables

_EMPTY: Final = b""
_isfinite = math.isfinite


@dataclass(frozen=True, slots=True)
class _Spec:
    """How one message is laid out on one line."""

    cls: type
    fmt: str          # struct format of the fields in declaration order ("" = no payload)
    requestable: bool = False
    pad8: bool = False  # encode padded to DLC 8
    extra_dlcs: frozenset[int] = frozenset()

    @property
    def size(self) -> int:
        return struct.calcsize(self.fmt) if self.fmt else 0


def _spec(cls: type, fmt: str, *, req: bool = False, pad8: bool = False,
          extra: tuple[int, ...] = ()) -> _Spec:
    return _Spec(cls, fmt, req, pad8, frozenset(extra))


# Messages with the same bytes on both lines.
_SHARED: Final[dict[int, _Spec]] = {
    Cmd.ESTOP: _spec(Estop, ""),
    Cmd.SET_AXIS_STATE: _spec(SetAxisState, "<I"),
    Cmd.GET_ENCODER_ESTIMATES: _spec(EncoderEstimates, "<ff", req=True),
    Cmd.SET_CONTROLLER_MODE: _spec(SetControllerMode, "<II"),
    Cmd.SET_INPUT_POS: _spec(SetInputPos, "<fhh"),
    Cmd.SET_INPUT_VEL: _spec(SetInputVel, "<ff"),
    Cmd.SET_INPUT_TORQUE: _spec(SetInputTorque, "<f"),
    Cmd.SET_LIMITS: _spec(SetLimits, "<ff"),
    Cmd.SET_TRAJ_VEL_LIMIT: _spec(SetTrajVelLimit, "<f"),
    Cmd.SET_TRAJ_ACCEL_LIMITS: _spec(SetTrajAccelLimits, "<ff"),
    Cmd.SET_TRAJ_INERTIA: _spec(SetTrajInertia, "<f"),
    Cmd.GET_IQ: _spec(Iq, "<ff", req=True),
    Cmd.GET_BUS_VOLTAGE_CURRENT: _spec(BusVoltageCurrent, "<ff", req=True),
    Cmd.SET_POS_GAIN: _spec(SetPosGain, "<f"),
    Cmd.SET_VEL_GAINS: _spec(SetVelGains, "<ff"),
}

TABLES: Final[dict[str, dict[int, _Spec]]] = {
    FW_06: {
        **_SHARED,
        Cmd.GET_VERSION: _spec(GetVersion, "<8B", req=True),
        Cmd.HEARTBEAT: _spec(Heartbeat, "<IBBBB", req=True),
        Cmd.GET_ERROR: _spec(GetError, "<II", req=True),
        Cmd.RX_SDO: _spec(Opaque, ""),
        Cmd.TX_SDO: _spec(Opaque, ""),
        Cmd.ADDRESS: _spec(Address, "<B6s", req=True, extra=(7,)),
        Cmd.GET_TEMPERATURE: _spec(Temperature, "<ff", req=True),
        Cmd.REBOOT: _spec(Reboot, "<B", extra=(0,)),
        Cmd.CLEAR_ERRORS: _spec(ClearErrors, "<B", extra=(0,)),
        Cmd.SET_ABSOLUTE_POSITION: _spec(SetAbsolutePosition, "<f"),
        Cmd.GET_TORQUES: _spec(Torques, "<ff", req=True),
        Cmd.GET_POWERS: _spec(Powers, "<ff", req=True),
        Cmd.ENTER_DFU_MODE: _spec(EnterDfu, ""),
    },
    FW_05: {
        **{k: _Spec(v.cls, v.fmt, v.requestable, v.requestable, v.extra_dlcs)
           for k, v in _SHARED.items()},
        # Heartbeat: the 0.5 SIL answers RTR heartbeats (the 0.5.6 firmware ignores them).
        Cmd.HEARTBEAT: _spec(Heartbeat, "<IBBBB", req=True),
        Cmd.GET_MOTOR_ERROR: _spec(MotorError, "<Q", req=True),
        Cmd.GET_ENCODER_ERROR: _spec(EncoderError, "<I", req=True, pad8=True),
        Cmd.GET_SENSORLESS_ERROR: _spec(SensorlessError, "<I", req=True, pad8=True),
        Cmd.SET_AXIS_NODE_ID: _spec(SetAxisNodeId, "<I"),
        Cmd.SET_AXIS_STARTUP_CONFIG: _spec(SetAxisStartupConfig, ""),
        Cmd.GET_ENCODER_COUNT: _spec(EncoderCount, "<ii", req=True),
        Cmd.START_ANTICOGGING: _spec(StartAnticogging, ""),
        Cmd.GET_SENSORLESS_ESTIMATES: _spec(SensorlessEstimates, "<ff", req=True),
        Cmd.REBOOT: _spec(Reboot, ""),
        Cmd.CLEAR_ERRORS: _spec(ClearErrors, ""),
        Cmd.SET_LINEAR_COUNT: _spec(SetLinearCount, "<i"),
        Cmd.GET_ADC_VOLTAGE: _spec(AdcVoltage, "<f", req=True, pad8=True),
        Cmd.GET_CONTROLLER_ERROR: _spec(ControllerError, "<I", req=True, pad8=True),
    },
}
"""Per firmware line: cmd id -> layout. A cmd id absent from a line's table is unknown there."""

_BY_CLASS: Final[dict[str, dict[type, int]]] = {
    fw: {s.cls: cmd for cmd, s in t.items() if s.cls is not Opaque} for fw, t in TABLES.items()
}
_STRUCTS: Final[dict[str, struct.Struct]] = {
    s.fmt: struct.Struct(s.fmt) for t in TABLES.values() for s in t.values() if s.fmt
}
_FIELDS: Final[dict[type, tuple[str, ...]]] = {
    s.cls: tuple(f.name for f in fields(s.cls)) for t in TABLES.values() for s in t.values()
}

REQUESTABLE: Final[frozenset[Cmd]] = frozenset(
    Cmd(c) for c, s in TABLES[DEFAULT_FW].items() if s.requestable)
"""Commands a host may request with an RTR / empty frame on the 0.6 line."""


def requestable(fw: str = DEFAULT_FW) -> frozenset[int]:
    """Cmd ids a host may request on line ``fw``."""
    return _REQUESTABLE[check_fw(fw)]


_REQUESTABLE: Final[dict[str, frozenset[int]]] = {
    fw: frozenset(c for c, s in t.items() if s.requestable) for fw, t in TABLES.items()
}

_NAMES: Final[dict[str, dict[int, str]]] = {
    FW_06: {0x00: "Get_Version", 0x01: "Heartbeat", 0x02: "Estop", 0x03: "Get_Error",
            0x04: "RxSdo", 0x05: "TxSdo", 0x06: "Address", 0x07: "Set_Axis_State",
            0x09: "Get_Encoder_Estimates", 0x0B: "Set_Controller_Mode",
            0x0C: "Set_Input_Pos", 0x0D: "Set_Input_Vel", 0x0E: "Set_Input_Torque",
            0x0F: "Set_Limits", 0x11: "Set_Traj_Vel_Limit", 0x12: "Set_Traj_Accel_Limits",
            0x13: "Set_Traj_Inertia", 0x14: "Get_Iq", 0x15: "Get_Temperature",
            0x16: "Reboot", 0x17: "Get_Bus_Voltage_Current", 0x18: "Clear_Errors",
            0x19: "Set_Absolute_Position", 0x1A: "Set_Pos_Gain", 0x1B: "Set_Vel_Gains",
            0x1C: "Get_Torques", 0x1D: "Get_Powers", 0x1F: "Enter_DFU_Mode"},
    FW_05: {0x01: "Heartbeat", 0x02: "Estop", 0x03: "Get_Motor_Error",
            0x04: "Get_Encoder_Error", 0x05: "Get_Sensorless_Error",
            0x06: "Set_Axis_Node_ID", 0x07: "Set_Axis_State", 0x08: "Set_Axis_Startup_Config",
            0x09: "Get_Encoder_Estimates", 0x0A: "Get_Encoder_Count",
            0x0B: "Set_Controller_Mode", 0x0C: "Set_Input_Pos", 0x0D: "Set_Input_Vel",
            0x0E: "Set_Input_Torque", 0x0F: "Set_Limits", 0x10: "Start_Anticogging",
            0x11: "Set_Traj_Vel_Limit", 0x12: "Set_Traj_Accel_Limits",
            0x13: "Set_Traj_Inertia", 0x14: "Get_Iq", 0x15: "Get_Sensorless_Estimates",
            0x16: "Reboot", 0x17: "Get_Bus_Voltage_Current", 0x18: "Clear_Errors",
            0x19: "Set_Linear_Count", 0x1A: "Set_Pos_Gain", 0x1B: "Set_Vel_Gains",
            0x1C: "Get_ADC_Voltage", 0x1D: "Get_Controller_Error"},
}


def cmd_name(cmd: int, fw: str = DEFAULT_FW) -> str:
    """ODrive's name of command id ``cmd`` on line ``fw`` (``"cmd 0x1E"`` if it has none)."""
    return _NAMES[check_fw(fw)].get(cmd, f"cmd 0x{cmd:02X}")


# --------------------------------------------------------------------------- encode


def _check_floats(values: tuple[Any, ...], fmt: str) -> None:
    for v, code in zip(values, fmt.lstrip("<"), strict=False):
        if code == "f" and not _isfinite(v):
            raise FrameError("non_finite", f"float field is {v!r}")


def _pack(fw: str, spec: _Spec, m: Any) -> bytes:
    cls = spec.cls
    if cls is Heartbeat:
        if fw == FW_06:
            data = _STRUCTS["<IBBBB"].pack(m.axis_error, m.axis_state, m.procedure_result,
                                           1 if m.trajectory_done else 0, 0)
        else:
            b7 = (0x80 if m.trajectory_done else 0) | (1 if m.controller_error_flag else 0)
            data = _STRUCTS["<IBBBB"].pack(m.axis_error, m.axis_state,
                                           1 if m.motor_error_flag else 0,
                                           1 if m.encoder_error_flag else 0, b7)
        return data
    if cls is SetInputPos:
        _check_floats((m.pos_turns, m.vel_ff_turns_s, m.torque_ff_nm), "<fff")
        return _STRUCTS["<fhh"].pack(m.pos_turns, round(m.vel_ff_turns_s * 1000.0),
                                     round(m.torque_ff_nm * 1000.0))
    if cls is Address:
        if not 0 <= m.serial_number < 1 << 48:
            raise FrameError("range", f"serial number {m.serial_number!r} is not 48-bit")
        return _STRUCTS["<B6s"].pack(m.node_id, m.serial_number.to_bytes(6, "little")) + b"\0"
    if not spec.fmt:
        if cls is Reboot and m.action != 0:
            raise FrameError("range", f"0.5 Reboot has no action byte (got {m.action!r})")
        if cls is ClearErrors and m.identify != 0:
            raise FrameError("range", f"0.5 Clear_Errors has no identify byte "
                                      f"(got {m.identify!r})")
        return _EMPTY
    values = tuple(getattr(m, f) for f in _FIELDS[cls])
    _check_floats(values, spec.fmt)
    data = _STRUCTS[spec.fmt].pack(*values)
    return data.ljust(8, b"\0") if spec.pad8 else data


def encode_sync(seq: int) -> tuple[int, bytes]:
    """Encode our SYNC frame: returns ``(SYNC_ID, 4 bytes u32 seq little-endian)``.

    ``seq`` must be 0..2**32-1 (callers wrap it), else :class:`FrameError` ``"range"``.
    """
    try:
        return SYNC_ID, _STRUCTS["<I"].pack(seq)
    except struct.error as exc:
        raise FrameError("range", f"sync seq {seq!r}: {exc}") from None


def decode_sync(data: bytes | bytearray | memoryview) -> Sync:
    """Decode the payload of a SYNC frame (exactly 4 bytes) to :class:`Sync`."""
    if len(data) != 4:
        raise FrameError("dlc", f"Sync needs DLC 4, got {len(data)}")
    return Sync(_STRUCTS["<I"].unpack_from(data)[0])


def encode(node_id: int, msg: CanMessage, fw: str = DEFAULT_FW) -> tuple[int, bytes]:
    """Encode ``msg`` for axis ``node_id`` on firmware line ``fw``; returns
    ``(arbitration_id, data)``.

    ``data`` has the message's natural length (0.5 replies padded to 8, as the firmware
    sends them). For :class:`Sync` ``node_id`` is ignored and the ID is :data:`SYNC_ID`.
    Raises :class:`FrameError` with reason ``"node"``, ``"range"``, ``"non_finite"`` or
    ``"type"`` (also for a message the line ``fw`` does not have).
    """
    if type(msg) is Sync:
        return encode_sync(msg.seq)
    table = _BY_CLASS.get(fw)
    if table is None:
        raise FrameError("type", f"unknown firmware line {fw!r}")
    if type(msg) is Opaque:
        cmd = msg.cmd
        if (not isinstance(cmd, int) or cmd not in TABLES[fw]
                or TABLES[fw][cmd].cls is not Opaque):
            raise FrameError("type", f"cmd {cmd!r:.20} is not an opaque message on {fw}")
        if not isinstance(msg.data, bytes | bytearray | memoryview):
            raise FrameError("type", f"Opaque data must be bytes, not {type(msg.data).__name__}")
        data = bytes(msg.data)
        if len(data) > 8:
            raise FrameError("range", f"Opaque data of {len(data)} bytes (classic CAN: 0..8)")
    else:
        cmd_opt = table.get(type(msg))
        if cmd_opt is None:
            raise FrameError("type", f"cannot encode {type(msg).__name__} for firmware {fw}")
        cmd = cmd_opt
        try:
            data = _pack(fw, TABLES[fw][cmd], msg)
        except (struct.error, OverflowError) as exc:
            raise FrameError("range", f"{type(msg).__name__}: {exc}") from None
        except (TypeError, AttributeError) as exc:
            raise FrameError("type", f"{type(msg).__name__}: {exc}") from None
    if not 0 <= node_id <= MAX_NODE_ID:
        raise FrameError("node", f"node_id {node_id!r} not in 0..{MAX_NODE_ID}")
    return (node_id << 5) | cmd, data


def encode_request(node_id: int, cmd: int, fw: str = DEFAULT_FW) -> tuple[int, bytes]:
    """Build a request for message ``cmd`` on line ``fw``: returns ``(arbitration_id, b"")``.

    Send it as an RTR frame (or, for firmware >= 0.5.5, as an empty data frame). ``cmd``
    must be requestable on the line, else :class:`FrameError` ``"rtr"``.
    """
    if cmd not in _REQUESTABLE.get(fw, frozenset()):
        raise FrameError("rtr", f"cmd 0x{int(cmd):02X} cannot be requested on firmware {fw}")
    return arbitration_id(node_id, cmd), _EMPTY


# --------------------------------------------------------------------------- decode

_Buf: TypeAlias = bytes | bytearray | memoryview


def _unpack(fw: str, spec: _Spec, cmd: int, d: _Buf) -> CanMessage:
    cls = spec.cls
    if cls is Opaque:
        return Opaque(cmd, bytes(d))
    if not spec.fmt or len(d) < spec.size:  # no payload, or the DLC-0 form (identify 0)
        return _EMPTY_INSTANCES[cls]
    if cls is Heartbeat:
        err, state, b5, b6, b7 = _STRUCTS["<IBBBB"].unpack_from(d)
        if fw == FW_06:
            return Heartbeat(err, state, b5, bool(b6 & 0x01))
        return Heartbeat(err, state, 0, bool(b7 & 0x80), bool(b5 & 1), bool(b6 & 1),
                         bool(b7 & 1))
    if cls is SetInputPos:
        pos, vff, tff = _STRUCTS["<fhh"].unpack_from(d)
        if not _isfinite(pos):
            raise FrameError("non_finite", f"position {pos!r}")
        return SetInputPos(pos, vff * 0.001, tff * 0.001)
    if cls is Address:
        node, serial = _STRUCTS["<B6s"].unpack_from(d)
        return Address(node, int.from_bytes(serial, "little"))
    values = _STRUCTS[spec.fmt].unpack_from(d)
    for v, code in zip(values, spec.fmt.lstrip("<"), strict=False):
        if code == "f" and not _isfinite(v):
            raise FrameError("non_finite", f"float fields {values!r}")
    return cls(*values)  # type: ignore[no-any-return]


_EMPTY_INSTANCES: Final[dict[type, Any]] = {
    Estop: Estop(), SetAxisStartupConfig: SetAxisStartupConfig(),
    StartAnticogging: StartAnticogging(), EnterDfu: EnterDfu(), Reboot: Reboot(0),
    ClearErrors: ClearErrors(0),
}


def decode(
    arbitration_id: int, data: bytes | bytearray | memoryview, is_remote: bool = False,
    fw: str = DEFAULT_FW,
) -> tuple[int, CanMessage | Request]:
    """Decode one received frame of firmware line ``fw``; returns ``(node_id, message)``.

    ``message`` is a payload dataclass, or a :class:`Request` for an RTR frame / empty data
    frame on a requestable ID (a requestable ID with a full payload decodes as the reply).
    SYNC frames return ``(BROADCAST_NODE, Sync(seq))``.

    Raises :class:`FrameError` with reason ``"unknown_id"``, ``"dlc"``, ``"non_finite"``
    or ``"rtr"``; never any other exception for any bytes.
    """
    if arbitration_id == SYNC_ID:
        if is_remote:
            raise FrameError("rtr", "RTR on the SYNC id")
        return BROADCAST_NODE, decode_sync(data)
    if not 0 <= arbitration_id <= 0x7FF:
        raise FrameError("unknown_id", f"arbitration id {arbitration_id!r} is not 11-bit")
    table = TABLES.get(fw)
    if table is None:
        raise FrameError("unknown_id", f"unknown firmware line {fw!r}")
    cmd = arbitration_id & 0x1F
    node_id = arbitration_id >> 5
    spec = table.get(cmd)
    if spec is None:
        raise FrameError("unknown_id", f"cmd id 0x{cmd:02X} (node {node_id}) on firmware {fw}")
    n = len(data)
    if is_remote or (n == 0 and spec.requestable):
        if not spec.requestable:
            raise FrameError("rtr", f"cmd id 0x{cmd:02X} cannot be requested on {fw}")
        return node_id, Request(node_id, Cmd(cmd))
    if not spec.fmt:  # no payload modelled: the firmware ignores whatever is there
        if n > 8:
            raise FrameError("dlc", f"cmd id 0x{cmd:02X} with DLC {n} (classic CAN: 0..8)")
        return node_id, _unpack(fw, spec, cmd, bytes(data))
    size = spec.size
    if n != size and n != 8 and n not in spec.extra_dlcs:
        ok = sorted({size, 8} | spec.extra_dlcs)
        raise FrameError("dlc", f"cmd id 0x{cmd:02X} with DLC {n}, want one of {ok}")
    return node_id, _unpack(fw, spec, cmd, bytes(data))
