"""The command-id table of each firmware line: which message each id carries, and how.

:data:`TABLES` maps a firmware line (``"0.5"``, ``"0.6"``) to its table, command id ->
:class:`MessageLayout`: the ODrive name of the message, its class, its ``struct`` format,
whether a host may request it (RTR / empty frame), the data lengths accepted besides the
natural one and 8, and the :class:`~hal.odrive.can_codec.payloads.Payload` that packs and
unpacks it. A command id absent from a line's table is unknown there. Encoding finds the
command id of a message class in :data:`COMMAND_OF_CLASS`.

The messages with the same bytes on both lines are listed once (:func:`_shared_layouts`);
0.5 firmware pads every reply to DLC 8 (ODrive firmware fw-v0.5.6, ``can_simple.cpp``), so
its table pads the requestable ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from hal.odrive.can_codec.ids import Cmd
from hal.odrive.can_codec.messages import (
    AdcVoltage,
    Address,
    BusVoltageCurrent,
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
    Temperature,
    Torques,
)
from hal.odrive.can_codec.payloads import (
    AddressPayload,
    HeartbeatV05Payload,
    HeartbeatV06Payload,
    NoPayload,
    OpaquePayload,
    Payload,
    SetInputPosPayload,
    StructPayload,
)
from hal.odrive.firmware import DEFAULT_FW, FW_05, FW_06, check_fw

__all__ = ["COMMAND_OF_CLASS", "REQUESTABLE", "REQUESTABLE_BY_LINE", "TABLES", "MessageLayout",
           "cmd_name", "requestable"]


@dataclass(frozen=True, slots=True)
class MessageLayout:
    """How one message is laid out on one line."""

    name: str         # ODrive's name of the message, e.g. "Set_Input_Torque"
    cls: type
    fmt: str          # struct format of the fields in declaration order ("" = no payload)
    payload: Payload  # packs and unpacks the data bytes
    requestable: bool = False
    pad8: bool = False  # encode padded to DLC 8
    extra_dlcs: frozenset[int] = frozenset()

    @property
    def size(self) -> int:
        """The natural payload length, bytes (0 = no payload modelled)."""
        return self.payload.size


def _layout(name: str, cls: type, fmt: str, *, req: bool = False, pad8: bool = False,
            extra: tuple[int, ...] = (), payload: Payload | None = None) -> MessageLayout:
    """A table entry; the payload is the plain struct of ``fmt`` unless one is given."""
    if payload is None:
        payload = (StructPayload(cls, fmt, pad8=pad8, short_form=cls() if 0 in extra else None)
                   if fmt else NoPayload(cls))
    return MessageLayout(name, cls, fmt, payload, req, pad8, frozenset(extra))


def _shared_layouts(pad_replies: bool) -> dict[int, MessageLayout]:
    """The messages with the same bytes on both lines (replies padded to 8 on 0.5)."""
    p = pad_replies
    return {
        Cmd.ESTOP: _layout("Estop", Estop, ""),
        Cmd.SET_AXIS_STATE: _layout("Set_Axis_State", SetAxisState, "<I"),
        Cmd.GET_ENCODER_ESTIMATES: _layout("Get_Encoder_Estimates", EncoderEstimates, "<ff",
                                           req=True, pad8=p),
        Cmd.SET_CONTROLLER_MODE: _layout("Set_Controller_Mode", SetControllerMode, "<II"),
        Cmd.SET_INPUT_POS: _layout("Set_Input_Pos", SetInputPos, "<fhh",
                                   payload=SetInputPosPayload()),
        Cmd.SET_INPUT_VEL: _layout("Set_Input_Vel", SetInputVel, "<ff"),
        Cmd.SET_INPUT_TORQUE: _layout("Set_Input_Torque", SetInputTorque, "<f"),
        Cmd.SET_LIMITS: _layout("Set_Limits", SetLimits, "<ff"),
        Cmd.SET_TRAJ_VEL_LIMIT: _layout("Set_Traj_Vel_Limit", SetTrajVelLimit, "<f"),
        Cmd.SET_TRAJ_ACCEL_LIMITS: _layout("Set_Traj_Accel_Limits", SetTrajAccelLimits,
                                           "<ff"),
        Cmd.SET_TRAJ_INERTIA: _layout("Set_Traj_Inertia", SetTrajInertia, "<f"),
        Cmd.GET_IQ: _layout("Get_Iq", Iq, "<ff", req=True, pad8=p),
        Cmd.GET_BUS_VOLTAGE_CURRENT: _layout("Get_Bus_Voltage_Current", BusVoltageCurrent,
                                             "<ff", req=True, pad8=p),
        Cmd.SET_POS_GAIN: _layout("Set_Pos_Gain", SetPosGain, "<f"),
        Cmd.SET_VEL_GAINS: _layout("Set_Vel_Gains", SetVelGains, "<ff"),
    }


_TABLE_06: Final[dict[int, MessageLayout]] = {
    **_shared_layouts(pad_replies=False),
    Cmd.GET_VERSION: _layout("Get_Version", GetVersion, "<8B", req=True),
    Cmd.HEARTBEAT: _layout("Heartbeat", Heartbeat, "<IBBBB", req=True,
                           payload=HeartbeatV06Payload()),
    Cmd.GET_ERROR: _layout("Get_Error", GetError, "<II", req=True),
    Cmd.RX_SDO: _layout("RxSdo", Opaque, "", payload=OpaquePayload()),
    Cmd.TX_SDO: _layout("TxSdo", Opaque, "", payload=OpaquePayload()),
    Cmd.ADDRESS: _layout("Address", Address, "<B6s", req=True, extra=(7,),
                         payload=AddressPayload()),
    Cmd.GET_TEMPERATURE: _layout("Get_Temperature", Temperature, "<ff", req=True),
    Cmd.REBOOT: _layout("Reboot", Reboot, "<B", extra=(0,)),
    Cmd.CLEAR_ERRORS: _layout("Clear_Errors", ClearErrors, "<B", extra=(0,)),
    Cmd.SET_ABSOLUTE_POSITION: _layout("Set_Absolute_Position", SetAbsolutePosition, "<f"),
    Cmd.GET_TORQUES: _layout("Get_Torques", Torques, "<ff", req=True),
    Cmd.GET_POWERS: _layout("Get_Powers", Powers, "<ff", req=True),
    Cmd.ENTER_DFU_MODE: _layout("Enter_DFU_Mode", EnterDfu, ""),
}

_TABLE_05: Final[dict[int, MessageLayout]] = {
    **_shared_layouts(pad_replies=True),
    # Heartbeat: the 0.5 SIL answers RTR heartbeats (the 0.5.6 firmware ignores them).
    Cmd.HEARTBEAT: _layout("Heartbeat", Heartbeat, "<IBBBB", req=True,
                           payload=HeartbeatV05Payload()),
    Cmd.GET_MOTOR_ERROR: _layout("Get_Motor_Error", MotorError, "<Q", req=True),
    Cmd.GET_ENCODER_ERROR: _layout("Get_Encoder_Error", EncoderError, "<I", req=True,
                                   pad8=True),
    Cmd.GET_SENSORLESS_ERROR: _layout("Get_Sensorless_Error", SensorlessError, "<I",
                                      req=True, pad8=True),
    Cmd.SET_AXIS_NODE_ID: _layout("Set_Axis_Node_ID", SetAxisNodeId, "<I"),
    Cmd.SET_AXIS_STARTUP_CONFIG: _layout("Set_Axis_Startup_Config", SetAxisStartupConfig, ""),
    Cmd.GET_ENCODER_COUNT: _layout("Get_Encoder_Count", EncoderCount, "<ii", req=True),
    Cmd.START_ANTICOGGING: _layout("Start_Anticogging", StartAnticogging, ""),
    Cmd.GET_SENSORLESS_ESTIMATES: _layout("Get_Sensorless_Estimates", SensorlessEstimates,
                                          "<ff", req=True),
    Cmd.REBOOT: _layout("Reboot", Reboot, "", payload=NoPayload(Reboot, "0.5 Reboot")),
    Cmd.CLEAR_ERRORS: _layout("Clear_Errors", ClearErrors, "",
                              payload=NoPayload(ClearErrors, "0.5 Clear_Errors")),
    Cmd.SET_LINEAR_COUNT: _layout("Set_Linear_Count", SetLinearCount, "<i"),
    Cmd.GET_ADC_VOLTAGE: _layout("Get_ADC_Voltage", AdcVoltage, "<f", req=True, pad8=True),
    Cmd.GET_CONTROLLER_ERROR: _layout("Get_Controller_Error", ControllerError, "<I",
                                      req=True, pad8=True),
}

TABLES: Final[dict[str, dict[int, MessageLayout]]] = {FW_06: _TABLE_06, FW_05: _TABLE_05}
"""Per firmware line: cmd id -> layout. A cmd id absent from a line's table is unknown there."""

COMMAND_OF_CLASS: Final[dict[str, dict[type, int]]] = {
    fw: {s.cls: cmd for cmd, s in t.items() if s.cls is not Opaque} for fw, t in TABLES.items()
}
"""Per firmware line: message class -> its command id (Opaque has none of its own)."""

REQUESTABLE_BY_LINE: Final[dict[str, frozenset[int]]] = {
    fw: frozenset(c for c, s in t.items() if s.requestable) for fw, t in TABLES.items()
}
"""Per firmware line: the command ids a host may request."""

REQUESTABLE: Final[frozenset[Cmd]] = frozenset(
    Cmd(c) for c, s in TABLES[DEFAULT_FW].items() if s.requestable)
"""Commands a host may request with an RTR / empty frame on the 0.6 line."""


def requestable(fw: str = DEFAULT_FW) -> frozenset[int]:
    """Cmd ids a host may request on line ``fw``."""
    return REQUESTABLE_BY_LINE[check_fw(fw)]


def cmd_name(cmd: int, fw: str = DEFAULT_FW) -> str:
    """ODrive's name of command id ``cmd`` on line ``fw`` (``"cmd 0x1E"`` if it has none)."""
    layout = TABLES[check_fw(fw)].get(cmd)
    return layout.name if layout is not None else f"cmd 0x{cmd:02X}"
