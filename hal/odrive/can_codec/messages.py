"""The CAN Simple messages as frozen dataclasses, one per payload layout, plus our SYNC.

Each class names the fields of one message in its byte order, with units in the field
names (turns, turns/s, Nm, A, V, deg C, W). ``CMD`` is the command id (:class:`Cmd`). A
docstring gives the layout (``@n``: byte offset; u8/u32/i32/f32: field type, little-endian)
and the line, when the message exists on one line only (0.5 or 0.6); the table of which
class each line puts on each command id is :data:`~hal.odrive.can_codec.layouts.TABLES`.

Floats are IEEE-754 float32 on the wire, so a value survives a round trip only to float32
precision.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, TypeAlias

from hal.odrive.can_codec.ids import Cmd

__all__ = [
    "AdcVoltage", "Address", "BusVoltageCurrent", "CanMessage", "ClearErrors",
    "ControllerError", "EncoderCount", "EncoderError", "EncoderEstimates", "EnterDfu", "Estop",
    "GetError", "GetVersion", "Heartbeat", "Iq", "MotorError", "Opaque", "Powers", "Reboot",
    "Request", "SensorlessError", "SensorlessEstimates", "SetAbsolutePosition",
    "SetAxisNodeId", "SetAxisStartupConfig", "SetAxisState", "SetControllerMode",
    "SetInputPos", "SetInputTorque", "SetInputVel", "SetLimits", "SetLinearCount",
    "SetPosGain", "SetTrajAccelLimits", "SetTrajInertia", "SetTrajVelLimit", "SetVelGains",
    "StartAnticogging", "Sync", "Temperature", "Torques",
]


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
    :data:`~hal.odrive.can_codec.ids.UNADDRESSED_NODE_ID`, a discovery request all drives
    answer). Host -> drive: a data frame whose serial number matches the drive's sets its
    node id.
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
"""Any decoded payload dataclass of the CAN codec (not :class:`Request`)."""
