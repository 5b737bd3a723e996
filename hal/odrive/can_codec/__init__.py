"""Byte-level codec for ODrive CAN Simple, per firmware line (0.5.x / 0.6.x), plus our SIL SYNC.

This package is the single definition of the bytes of every CAN Simple message. It is shared
by the host-side HAL and the simulated drive: both call :func:`encode` and :func:`decode`
with the firmware line of the drive (``fw``: :data:`FW_05` or :data:`FW_06`, default 0.6).
It performs no I/O and reads no clocks.

Wire facts (ODrive firmware fw-v0.5.6, ``can_simple.cpp``, and its DBC for 0.5;
``can_simple_messages.hpp`` of ODrive's ``ros_odrive`` for 0.6):

* 11-bit arbitration ID = ``node_id << 5 | cmd_id``; node_id 0..63, cmd_id 0..31. Each motor
  axis is its own node (:mod:`~hal.odrive.can_codec.ids`).
* Multi-byte fields are little-endian; floats are IEEE-754 float32, so a value survives a
  round trip only to float32 precision.
* Units: positions in turns, velocities in turns/s, torques in Nm, currents in A, voltages
  in V, temperatures in deg C, powers in W, gains in ODrive's units (see each message in
  :mod:`~hal.odrive.can_codec.messages`).
* An RTR frame, or (since firmware 0.5.5) an empty data frame, on a requestable ID asks the
  drive to answer on the same ID. :func:`decode` returns a :class:`Request` for those.

Where the lines differ (one table per line, :data:`TABLES` in
:mod:`~hal.odrive.can_codec.layouts`; everything else is shared):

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
see :data:`AXIS_ERROR_NAMES` (:mod:`hal.odrive.firmware`, re-exported here with the
firmware lines and the axis enums that the messages carry). 0.5 firmware sends every reply
with DLC 8 (zero padding); :func:`encode` does the same for ``fw="0.5"``. The accepted data
lengths are in :mod:`~hal.odrive.can_codec.frames`.

SYNC (our lockstep SIL extension, not part of ODrive's protocol): arbitration ID
``SYNC_ID = 0x080`` (the CANopen SYNC ID; arithmetically node 4, cmd 0), payload u32
sequence number little-endian, DLC 4. It is bus-wide: :func:`decode` reports it with node
id :data:`BROADCAST_NODE` (-1). Consequence: node 4 cannot use Get_Version (0.6) on a bus
that carries our SYNC; use other node ids in SIL.

Every decoding problem raises :class:`FrameError` (a ``ValueError``, from
:mod:`hal.odrive.codec_errors`) with a short ``reason``; encoding problems (value out of
range for its field, NaN/inf, bad node id, a message the line does not have) raise it too.

Modules: :mod:`~hal.odrive.can_codec.ids` (arbitration IDs, :class:`Cmd`),
:mod:`~hal.odrive.can_codec.messages` (the message dataclasses),
:mod:`~hal.odrive.can_codec.payloads` (fields <-> data bytes),
:mod:`~hal.odrive.can_codec.layouts` (the command-id table of each line),
:mod:`~hal.odrive.can_codec.frames` (:func:`encode` / :func:`decode`).
"""

from __future__ import annotations

from hal.odrive.can_codec.frames import decode, decode_sync, encode, encode_request, encode_sync
from hal.odrive.can_codec.ids import (
    BROADCAST_NODE,
    MAX_CMD_ID,
    MAX_NODE_ID,
    SYNC_ID,
    UNADDRESSED_NODE_ID,
    Cmd,
    arbitration_id,
    split_id,
)
from hal.odrive.can_codec.layouts import REQUESTABLE, TABLES, cmd_name, requestable
from hal.odrive.can_codec.messages import (
    AdcVoltage,
    Address,
    BusVoltageCurrent,
    CanMessage,
    ClearErrors,
    ControllerError,
    EncoderCount,
    EncoderError,
    EncoderEstimates,
    EnterDfu,
    Estop,
    GetError,
    GetVersion,
    Heartbeat,
    Iq,
    MotorError,
    Opaque,
    Powers,
    Reboot,
    Request,
    SensorlessError,
    SensorlessEstimates,
    SetAbsolutePosition,
    SetAxisNodeId,
    SetAxisStartupConfig,
    SetAxisState,
    SetControllerMode,
    SetInputPos,
    SetInputTorque,
    SetInputVel,
    SetLimits,
    SetLinearCount,
    SetPosGain,
    SetTrajAccelLimits,
    SetTrajInertia,
    SetTrajVelLimit,
    SetVelGains,
    StartAnticogging,
    Sync,
    Temperature,
    Torques,
)
from hal.odrive.codec_errors import FrameError
from hal.odrive.firmware import (
    AXIS_ERROR_ESTOP_REQUESTED_V05,
    AXIS_ERROR_NAMES,
    AXIS_ERROR_WATCHDOG_TIMER_EXPIRED_V05,
    DEFAULT_FW,
    ESTOP_REQUESTED,
    FW_05,
    FW_06,
    FW_LINES,
    WATCHDOG_TIMER_EXPIRED,
    AxisState,
    ControlMode,
    InputMode,
    check_fw,
    describe_axis_error,
)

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
