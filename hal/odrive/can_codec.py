"""Byte-level codec for ODrive CAN Simple (firmware 0.5.x / 0.6.x), plus our SIL SYNC frame.

This module is the single definition of the bytes of every CAN message the project uses. It
is shared by the host-side HAL and the simulated drive: both call :func:`encode` and
:func:`decode`. It performs no I/O and reads no clocks.

Wire facts (see ``/work/shared/odrive/PROTOCOL.md``):

* 11-bit arbitration ID = ``node_id << 5 | cmd_id``; node_id 0..63, cmd_id 0..31. Each motor
  axis is its own node.
* Multi-byte fields are little-endian; floats are IEEE-754 float32, so a value survives a
  round trip only to float32 precision.
* Units: positions in turns, velocities in turns/s, torques in Nm, currents in A, voltages
  in V.
* An RTR frame, or (since firmware 0.5.5) an empty data frame, on a ``Get_*`` ID asks the
  drive to answer on the same ID. :func:`decode` returns a :class:`Request` for those.

Accepted data lengths (DLC): every message has a natural payload length ``n`` (what
:func:`encode` produces). :func:`decode` accepts ``n`` and also 8, because 0.5-era senders
and ODrive's own DBC pad every frame to 8 bytes; padding bytes are ignored. Clear_Errors
additionally accepts DLC 0 (the 0.5 form, identify = 0). Sync accepts exactly 4.

SYNC (our lockstep SIL extension, not part of ODrive's protocol): arbitration ID
``SYNC_ID = 0x080`` (the CANopen SYNC ID; arithmetically node 4, cmd 0, and cmd 0 is unused
by ODrive), payload u32 sequence number little-endian, DLC 4. It is bus-wide: :func:`decode`
reports it with node id :data:`BROADCAST_NODE` (-1) so that no drive mistakes it for a
frame addressed to node 4.

Every decoding problem raises :class:`FrameError` (a ``ValueError``) with a short
``reason``; encoding problems (value out of range for its field, NaN/inf, bad node id)
raise it too.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, ClassVar, Final, TypeAlias

__all__ = [
    "AXIS_ERROR_ESTOP_REQUESTED_V05",
    "AXIS_ERROR_WATCHDOG_TIMER_EXPIRED_V05",
    "BROADCAST_NODE",
    "ESTOP_REQUESTED",
    "MAX_CMD_ID",
    "MAX_NODE_ID",
    "REQUESTABLE",
    "SYNC_ID",
    "WATCHDOG_TIMER_EXPIRED",
    "AxisState",
    "BusVoltageCurrent",
    "CanMessage",
    "ClearErrors",
    "Cmd",
    "ControlMode",
    "EncoderEstimates",
    "Estop",
    "FrameError",
    "GetError",
    "Heartbeat",
    "InputMode",
    "Iq",
    "Request",
    "SetAxisState",
    "SetControllerMode",
    "SetInputTorque",
    "SetInputVel",
    "Sync",
    "Torques",
    "arbitration_id",
    "decode",
    "decode_sync",
    "encode",
    "encode_request",
    "encode_sync",
    "split_id",
]

MAX_NODE_ID: Final = 63
MAX_CMD_ID: Final = 31
SYNC_ID: Final = 0x080
"""Arbitration ID of our lockstep SYNC frame (CANopen SYNC ID; equals node 4, cmd 0)."""
BROADCAST_NODE: Final = -1
"""Node id :func:`decode` reports for bus-wide frames (SYNC)."""

# Error bits. 0.6: in Heartbeat.axis_error / GetError.active_errors / disarm_reason.
WATCHDOG_TIMER_EXPIRED: Final = 0x0100_0000
ESTOP_REQUESTED: Final = 0x0200_0000
# 0.5.x: the same conditions in axis_error.
AXIS_ERROR_WATCHDOG_TIMER_EXPIRED_V05: Final = 0x800
AXIS_ERROR_ESTOP_REQUESTED_V05: Final = 0x4000


class Cmd(IntEnum):
    """CAN Simple command ids (the low 5 bits of the arbitration ID) used by the project."""

    HEARTBEAT = 0x01
    ESTOP = 0x02
    GET_ERROR = 0x03
    SET_AXIS_STATE = 0x07
    GET_ENCODER_ESTIMATES = 0x09
    SET_CONTROLLER_MODE = 0x0B
    SET_INPUT_VEL = 0x0D
    SET_INPUT_TORQUE = 0x0E
    GET_IQ = 0x14
    GET_BUS_VOLTAGE_CURRENT = 0x17
    CLEAR_ERRORS = 0x18
    GET_TORQUES = 0x1C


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
    HOMING = 11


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
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6


class FrameError(ValueError):
    """A CAN frame (or a message to encode) is invalid.

    ``reason`` is one of:

    * ``"dlc"``: data length not valid for the command (includes truncated frames);
    * ``"unknown_id"``: arbitration ID outside 11 bits, or a cmd id this codec does not know;
    * ``"non_finite"``: NaN or +-inf in a float field;
    * ``"rtr"``: RTR frame on an ID that is not a ``Get_*`` request;
    * ``"range"``: value does not fit its field (encode side), e.g. u32 < 0, float32 overflow;
    * ``"node"``: node id outside 0..63 (or cmd id outside 0..31);
    * ``"type"``: object given to :func:`encode` is not a message of this module.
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


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Cmd 0x01, drive -> host, cyclic (default every 100 ms). DLC 8.

    Layout (0.6): u32 axis_error @0, u8 axis_state @4, u8 procedure_result @5,
    u8 flags @6 (bit0 = trajectory_done), byte 7 = 0.

    Decoding also accepts the 0.5.x layout, which puts trajectory_done at byte 7 bit 7:
    ``trajectory_done`` is true if byte 6 bit 0 *or* byte 7 bit 7 is set. In 0.5.x
    heartbeats bytes 5 and 6 do not have the 0.6 meaning (they may carry 0.5's
    error-summary flags), so with 0.5.x firmware ignore ``procedure_result`` and use
    ``axis_error`` / Get_Error for error information.
    """

    axis_error: int
    axis_state: int
    procedure_result: int = 0
    trajectory_done: bool = False
    CMD: ClassVar[Cmd] = Cmd.HEARTBEAT


@dataclass(frozen=True, slots=True)
class Estop:
    """Cmd 0x02, host -> drive: emergency stop (disarms, sets ESTOP_REQUESTED). DLC 0."""

    CMD: ClassVar[Cmd] = Cmd.ESTOP


@dataclass(frozen=True, slots=True)
class GetError:
    """Cmd 0x03, drive -> host (0.6): u32 active_errors @0, u32 disarm_reason @4. DLC 8.

    (In 0.5.x this ID carries the motor error instead; not decoded differently here.)
    """

    active_errors: int
    disarm_reason: int
    CMD: ClassVar[Cmd] = Cmd.GET_ERROR


@dataclass(frozen=True, slots=True)
class SetAxisState:
    """Cmd 0x07, host -> drive: u32 requested_state (an :class:`AxisState`). DLC 4."""

    requested_state: int
    CMD: ClassVar[Cmd] = Cmd.SET_AXIS_STATE


@dataclass(frozen=True, slots=True)
class EncoderEstimates:
    """Cmd 0x09, drive -> host: f32 pos [turns] @0, f32 vel [turns/s] @4. DLC 8."""

    pos_turns: float
    vel_turns_s: float
    CMD: ClassVar[Cmd] = Cmd.GET_ENCODER_ESTIMATES


@dataclass(frozen=True, slots=True)
class SetControllerMode:
    """Cmd 0x0B, host -> drive: u32 control_mode @0, u32 input_mode @4. DLC 8.

    Values are :class:`ControlMode` and :class:`InputMode`.
    """

    control_mode: int
    input_mode: int
    CMD: ClassVar[Cmd] = Cmd.SET_CONTROLLER_MODE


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
class Iq:
    """Cmd 0x14, drive -> host: f32 iq_setpoint [A] @0, f32 iq_measured [A] @4. DLC 8."""

    setpoint_a: float
    measured_a: float
    CMD: ClassVar[Cmd] = Cmd.GET_IQ


@dataclass(frozen=True, slots=True)
class BusVoltageCurrent:
    """Cmd 0x17, drive -> host: f32 bus voltage [V] @0, f32 bus current [A] @4. DLC 8."""

    voltage_v: float
    current_a: float
    CMD: ClassVar[Cmd] = Cmd.GET_BUS_VOLTAGE_CURRENT


@dataclass(frozen=True, slots=True)
class ClearErrors:
    """Cmd 0x18, host -> drive: u8 identify (0.6). DLC 1; DLC 0 (0.5 form) decodes as 0."""

    identify: int = 0
    CMD: ClassVar[Cmd] = Cmd.CLEAR_ERRORS


@dataclass(frozen=True, slots=True)
class Torques:
    """Cmd 0x1C (0.6), drive -> host: f32 torque_target [Nm] @0, f32 torque_estimate [Nm] @4.

    DLC 8.
    """

    target_nm: float
    estimate_nm: float
    CMD: ClassVar[Cmd] = Cmd.GET_TORQUES


@dataclass(frozen=True, slots=True)
class Sync:
    """Our lockstep SIL SYNC frame (not ODrive's): ID 0x080, u32 seq little-endian, DLC 4.

    Each SYNC advances the simulated drives by one control period.
    """

    seq: int


@dataclass(frozen=True, slots=True)
class Request:
    """A request for a ``Get_*`` message: RTR frame, or empty data frame (0.5.5+)."""

    node_id: int
    cmd: Cmd


CanMessage: TypeAlias = (
    Heartbeat
    | Estop
    | GetError
    | SetAxisState
    | EncoderEstimates
    | SetControllerMode
    | SetInputVel
    | SetInputTorque
    | Iq
    | BusVoltageCurrent
    | ClearErrors
    | Torques
    | Sync
)
"""Any decoded payload dataclass of this module (not :class:`Request`)."""

REQUESTABLE: Final[frozenset[Cmd]] = frozenset(
    {
        Cmd.HEARTBEAT,  # our SIL answers it; the HAL asks only in lockstep (no real drive)
        Cmd.GET_ERROR,
        Cmd.GET_ENCODER_ESTIMATES,
        Cmd.GET_IQ,
        Cmd.GET_BUS_VOLTAGE_CURRENT,
        Cmd.GET_TORQUES,
    }
)
"""Commands a host may request with an RTR / empty frame."""

# --------------------------------------------------------------------------- structs

_U32: Final = struct.Struct("<I")
_U8: Final = struct.Struct("<B")
_F32: Final = struct.Struct("<f")
_U32U32: Final = struct.Struct("<II")
_F32F32: Final = struct.Struct("<ff")
_HEARTBEAT: Final = struct.Struct("<IBBBB")
_EMPTY: Final = b""
_isfinite = math.isfinite


def _finite(*values: float) -> None:
    for v in values:
        if not _isfinite(v):
            raise FrameError("non_finite", f"float field is {v!r}")


# --------------------------------------------------------------------------- encode


def _enc_heartbeat(m: Heartbeat) -> bytes:
    return _HEARTBEAT.pack(
        m.axis_error, m.axis_state, m.procedure_result, 1 if m.trajectory_done else 0, 0
    )


def _enc_estop(m: Estop) -> bytes:
    return _EMPTY


def _enc_get_error(m: GetError) -> bytes:
    return _U32U32.pack(m.active_errors, m.disarm_reason)


def _enc_set_axis_state(m: SetAxisState) -> bytes:
    return _U32.pack(m.requested_state)


def _enc_encoder(m: EncoderEstimates) -> bytes:
    _finite(m.pos_turns, m.vel_turns_s)
    return _F32F32.pack(m.pos_turns, m.vel_turns_s)


def _enc_controller_mode(m: SetControllerMode) -> bytes:
    return _U32U32.pack(m.control_mode, m.input_mode)


def _enc_input_vel(m: SetInputVel) -> bytes:
    _finite(m.vel_turns_s, m.torque_ff_nm)
    return _F32F32.pack(m.vel_turns_s, m.torque_ff_nm)


def _enc_input_torque(m: SetInputTorque) -> bytes:
    _finite(m.torque_nm)
    return _F32.pack(m.torque_nm)


def _enc_iq(m: Iq) -> bytes:
    _finite(m.setpoint_a, m.measured_a)
    return _F32F32.pack(m.setpoint_a, m.measured_a)


def _enc_bus(m: BusVoltageCurrent) -> bytes:
    _finite(m.voltage_v, m.current_a)
    return _F32F32.pack(m.voltage_v, m.current_a)


def _enc_clear_errors(m: ClearErrors) -> bytes:
    return _U8.pack(m.identify)


def _enc_torques(m: Torques) -> bytes:
    _finite(m.target_nm, m.estimate_nm)
    return _F32F32.pack(m.target_nm, m.estimate_nm)


_ENCODERS: Final[dict[type, Callable[[Any], bytes]]] = {
    Heartbeat: _enc_heartbeat,
    Estop: _enc_estop,
    GetError: _enc_get_error,
    SetAxisState: _enc_set_axis_state,
    EncoderEstimates: _enc_encoder,
    SetControllerMode: _enc_controller_mode,
    SetInputVel: _enc_input_vel,
    SetInputTorque: _enc_input_torque,
    Iq: _enc_iq,
    BusVoltageCurrent: _enc_bus,
    ClearErrors: _enc_clear_errors,
    Torques: _enc_torques,
}


def encode_sync(seq: int) -> tuple[int, bytes]:
    """Encode our SYNC frame: returns ``(SYNC_ID, 4 bytes u32 seq little-endian)``.

    ``seq`` must be 0..2**32-1 (callers wrap it), else :class:`FrameError` ``"range"``.
    """
    try:
        return SYNC_ID, _U32.pack(seq)
    except struct.error as exc:
        raise FrameError("range", f"sync seq {seq!r}: {exc}") from None


def decode_sync(data: bytes | bytearray | memoryview) -> Sync:
    """Decode the payload of a SYNC frame (exactly 4 bytes) to :class:`Sync`."""
    if len(data) != 4:
        raise FrameError("dlc", f"Sync needs DLC 4, got {len(data)}")
    return Sync(_U32.unpack_from(data)[0])


def encode(node_id: int, msg: CanMessage) -> tuple[int, bytes]:
    """Encode ``msg`` for axis ``node_id``; returns ``(arbitration_id, data)``.

    ``data`` has the message's natural length (see the module docstring). For :class:`Sync`
    ``node_id`` is ignored and the ID is :data:`SYNC_ID`. Raises :class:`FrameError` with
    reason ``"node"``, ``"range"``, ``"non_finite"`` or ``"type"``.
    """
    enc = _ENCODERS.get(type(msg))
    if enc is None:
        if type(msg) is Sync:
            return encode_sync(msg.seq)
        raise FrameError("type", f"cannot encode {type(msg).__name__}")
    if not 0 <= node_id <= MAX_NODE_ID:
        raise FrameError("node", f"node_id {node_id!r} not in 0..{MAX_NODE_ID}")
    try:
        data = enc(msg)
    except (struct.error, OverflowError) as exc:
        raise FrameError("range", f"{type(msg).__name__}: {exc}") from None
    except TypeError as exc:
        raise FrameError("type", f"{type(msg).__name__}: {exc}") from None
    return (node_id << 5) | msg.CMD, data


def encode_request(node_id: int, cmd: Cmd) -> tuple[int, bytes]:
    """Build a request for a ``Get_*`` message: returns ``(arbitration_id, b"")``.

    Send it as an RTR frame (or, for firmware >= 0.5.5, as an empty data frame). ``cmd``
    must be in :data:`REQUESTABLE`, else :class:`FrameError` ``"rtr"``.
    """
    if cmd not in REQUESTABLE:
        raise FrameError("rtr", f"{cmd!r} is not a Get_* message")
    return arbitration_id(node_id, cmd), _EMPTY


# --------------------------------------------------------------------------- decode

_Buf: TypeAlias = bytes | bytearray | memoryview


def _dec_heartbeat(d: _Buf) -> Heartbeat:
    err, state, result, flags, b7 = _HEARTBEAT.unpack_from(d)
    return Heartbeat(err, state, result, bool((flags & 0x01) or (b7 & 0x80)))


def _dec_estop(d: _Buf) -> Estop:
    return _ESTOP


def _dec_get_error(d: _Buf) -> GetError:
    a, b = _U32U32.unpack_from(d)
    return GetError(a, b)


def _dec_set_axis_state(d: _Buf) -> SetAxisState:
    return SetAxisState(_U32.unpack_from(d)[0])


def _dec_f32f32(d: _Buf) -> tuple[float, float]:
    a, b = _F32F32.unpack_from(d)
    if not (_isfinite(a) and _isfinite(b)):
        raise FrameError("non_finite", f"float fields ({a!r}, {b!r})")
    return a, b


def _dec_encoder(d: _Buf) -> EncoderEstimates:
    return EncoderEstimates(*_dec_f32f32(d))


def _dec_controller_mode(d: _Buf) -> SetControllerMode:
    a, b = _U32U32.unpack_from(d)
    return SetControllerMode(a, b)


def _dec_input_vel(d: _Buf) -> SetInputVel:
    return SetInputVel(*_dec_f32f32(d))


def _dec_input_torque(d: _Buf) -> SetInputTorque:
    t = _F32.unpack_from(d)[0]
    if not _isfinite(t):
        raise FrameError("non_finite", f"torque {t!r}")
    return SetInputTorque(t)


def _dec_iq(d: _Buf) -> Iq:
    return Iq(*_dec_f32f32(d))


def _dec_bus(d: _Buf) -> BusVoltageCurrent:
    return BusVoltageCurrent(*_dec_f32f32(d))


def _dec_clear_errors(d: _Buf) -> ClearErrors:
    return _CLEAR_ERRORS_0 if len(d) == 0 else ClearErrors(d[0])


def _dec_torques(d: _Buf) -> Torques:
    return Torques(*_dec_f32f32(d))


_ESTOP: Final = Estop()
_CLEAR_ERRORS_0: Final = ClearErrors(0)

# cmd id -> (accepted DLCs, decoder)
_DECODERS: Final[dict[int, tuple[frozenset[int], Callable[[_Buf], CanMessage]]]] = {
    Cmd.HEARTBEAT: (frozenset({8}), _dec_heartbeat),
    Cmd.ESTOP: (frozenset({0, 8}), _dec_estop),
    Cmd.GET_ERROR: (frozenset({8}), _dec_get_error),
    Cmd.SET_AXIS_STATE: (frozenset({4, 8}), _dec_set_axis_state),
    Cmd.GET_ENCODER_ESTIMATES: (frozenset({8}), _dec_encoder),
    Cmd.SET_CONTROLLER_MODE: (frozenset({8}), _dec_controller_mode),
    Cmd.SET_INPUT_VEL: (frozenset({8}), _dec_input_vel),
    Cmd.SET_INPUT_TORQUE: (frozenset({4, 8}), _dec_input_torque),
    Cmd.GET_IQ: (frozenset({8}), _dec_iq),
    Cmd.GET_BUS_VOLTAGE_CURRENT: (frozenset({8}), _dec_bus),
    Cmd.CLEAR_ERRORS: (frozenset({0, 1, 8}), _dec_clear_errors),
    Cmd.GET_TORQUES: (frozenset({8}), _dec_torques),
}
_CMD_BY_ID: Final[dict[int, Cmd]] = {int(c): c for c in Cmd}
_REQUESTABLE_IDS: Final[frozenset[int]] = frozenset(int(c) for c in REQUESTABLE)


def decode(
    arbitration_id: int, data: bytes | bytearray | memoryview, is_remote: bool = False
) -> tuple[int, CanMessage | Request]:
    """Decode one received frame; returns ``(node_id, message)``.

    ``message`` is a payload dataclass, or a :class:`Request` for an RTR frame / empty data
    frame on a ``Get_*`` ID (a ``Get_*`` ID with a full payload decodes as the reply).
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
    cmd = arbitration_id & 0x1F
    node_id = arbitration_id >> 5
    spec = _DECODERS.get(cmd)
    if spec is None:
        raise FrameError("unknown_id", f"cmd id 0x{cmd:02X} (node {node_id})")
    n = len(data)
    if is_remote or (n == 0 and cmd in _REQUESTABLE_IDS):
        if cmd not in _REQUESTABLE_IDS:
            raise FrameError("rtr", f"cmd id 0x{cmd:02X} cannot be requested")
        return node_id, Request(node_id, _CMD_BY_ID[cmd])
    dlcs, dec = spec
    if n not in dlcs:
        raise FrameError("dlc", f"cmd id 0x{cmd:02X} with DLC {n}, want one of {sorted(dlcs)}")
    return node_id, dec(data)
