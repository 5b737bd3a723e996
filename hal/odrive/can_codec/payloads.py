"""Payload codecs: how the fields of one CAN Simple message become its data bytes and back.

A :class:`Payload` packs a message's fields into the bytes of its frame and unpacks them
again; the layout table (:mod:`hal.odrive.can_codec.layouts`) gives each command id of each
firmware line one. Most messages are plain: their fields in declaration order as one
little-endian ``struct`` format (:class:`StructPayload`). The few whose bytes are not that
have their own class: the heartbeat of each line (:class:`HeartbeatV06Payload`,
:class:`HeartbeatV05Payload`), Set_Input_Pos' fixed-point feed-forwards
(:class:`SetInputPosPayload`), Address' 48-bit serial number (:class:`AddressPayload`), the
messages whose data the firmware ignores (:class:`NoPayload`) and the ones this codec does
not model (:class:`OpaquePayload`).

Packing checks floats (NaN/inf: :class:`~hal.odrive.codec_errors.FrameError`
``"non_finite"``); ``struct`` range errors are turned into ``"range"`` by the caller.
Unpacking gets data of a length the table admits and refuses non-finite floats.
"""

from __future__ import annotations

import math
import struct
from dataclasses import fields
from typing import Any, Final

from hal.odrive.can_codec.messages import Address, CanMessage, Heartbeat, Opaque, SetInputPos
from hal.odrive.codec_errors import FrameError

__all__ = ["AddressPayload", "HeartbeatV05Payload", "HeartbeatV06Payload", "NoPayload",
           "OpaquePayload", "Payload", "SetInputPosPayload", "StructPayload"]

_EMPTY: Final = b""
_isfinite = math.isfinite


def _check_finite(values: tuple[Any, ...]) -> None:
    for v in values:
        if not _isfinite(v):
            raise FrameError("non_finite", f"float field is {v!r}")


class Payload:
    """The data bytes of one message class on one line: :meth:`pack` and :meth:`unpack`."""

    __slots__ = ("cls", "size")

    def __init__(self, cls: type, size: int) -> None:
        #: The message class.
        self.cls = cls
        #: The natural payload length, bytes (what :meth:`pack` returns unpadded).
        self.size = size

    def pack(self, msg: Any) -> bytes:
        """The data bytes of ``msg`` (an instance of :attr:`cls`)."""
        raise NotImplementedError

    def unpack(self, cmd: int, data: bytes) -> CanMessage:
        """The message of command id ``cmd`` whose data bytes are ``data``."""
        raise NotImplementedError


class StructPayload(Payload):
    """The message's fields in declaration order as the ``struct`` format ``fmt``.

    ``pad8``: pack to 8 bytes (0.5 replies, as that firmware sends them). ``short_form``:
    the message a frame shorter than the format decodes as (the DLC-0 form of Reboot and
    Clear_Errors: action / identify 0), for the lengths the layout table admits.
    """

    __slots__ = ("struct", "pad8", "short_form", "_names", "_float_idx")

    def __init__(self, cls: type, fmt: str, *, pad8: bool = False,
                 short_form: Any = None) -> None:
        self.struct = struct.Struct(fmt)
        super().__init__(cls, self.struct.size)
        self.pad8 = pad8
        self.short_form = short_form
        self._names = tuple(f.name for f in fields(cls))
        codes = fmt.lstrip("<")
        self._float_idx = tuple(i for i, code in enumerate(codes) if code == "f")

    def pack(self, msg: Any) -> bytes:
        values = tuple(getattr(msg, name) for name in self._names)
        for i in self._float_idx:
            if not _isfinite(values[i]):
                raise FrameError("non_finite", f"float field is {values[i]!r}")
        data = self.struct.pack(*values)
        return data.ljust(8, b"\0") if self.pad8 else data

    def unpack(self, cmd: int, data: bytes) -> CanMessage:
        if len(data) < self.size:
            return self.short_form  # type: ignore[no-any-return]
        return self.unpack_fields(data)

    def unpack_fields(self, data: bytes) -> CanMessage:
        """The message of a frame at least :attr:`size` bytes long."""
        values = self.struct.unpack_from(data)
        for i in self._float_idx:
            if not _isfinite(values[i]):
                raise FrameError("non_finite", f"float fields {values!r}")
        return self.cls(*values)  # type: ignore[no-any-return]


class HeartbeatV06Payload(StructPayload):
    """0.6 Heartbeat: u32 axis_error, u8 axis_state, u8 procedure_result, trajectory_done
    in byte 6 bit 0, byte 7 zero."""

    __slots__ = ()

    def __init__(self) -> None:
        super().__init__(Heartbeat, "<IBBBB")

    def pack(self, msg: Any) -> bytes:
        return self.struct.pack(msg.axis_error, msg.axis_state, msg.procedure_result,
                                1 if msg.trajectory_done else 0, 0)

    def unpack_fields(self, data: bytes) -> CanMessage:
        err, state, b5, b6, _ = self.struct.unpack_from(data)
        return Heartbeat(err, state, b5, bool(b6 & 0x01))


class HeartbeatV05Payload(StructPayload):
    """0.5 Heartbeat: u32 axis_error, u8 axis_state, the motor / encoder / controller error
    flags in bit 0 of bytes 5 / 6 / 7, trajectory_done in byte 7 bit 7 (no
    procedure_result: it decodes as 0)."""

    __slots__ = ()

    def __init__(self) -> None:
        super().__init__(Heartbeat, "<IBBBB")

    def pack(self, msg: Any) -> bytes:
        b7 = (0x80 if msg.trajectory_done else 0) | (1 if msg.controller_error_flag else 0)
        return self.struct.pack(msg.axis_error, msg.axis_state,
                                1 if msg.motor_error_flag else 0,
                                1 if msg.encoder_error_flag else 0, b7)

    def unpack_fields(self, data: bytes) -> CanMessage:
        err, state, b5, b6, b7 = self.struct.unpack_from(data)
        return Heartbeat(err, state, 0, bool(b7 & 0x80), bool(b5 & 1), bool(b6 & 1),
                         bool(b7 & 1))


class SetInputPosPayload(StructPayload):
    """Set_Input_Pos: f32 position, then the feed-forwards as i16 in steps of 0.001
    (rounded to the nearest step on packing)."""

    __slots__ = ()

    def __init__(self) -> None:
        super().__init__(SetInputPos, "<fhh")

    def pack(self, msg: Any) -> bytes:
        _check_finite((msg.pos_turns, msg.vel_ff_turns_s, msg.torque_ff_nm))
        return self.struct.pack(msg.pos_turns, round(msg.vel_ff_turns_s * 1000.0),
                                round(msg.torque_ff_nm * 1000.0))

    def unpack_fields(self, data: bytes) -> CanMessage:
        pos, vff, tff = self.struct.unpack_from(data)
        if not _isfinite(pos):
            raise FrameError("non_finite", f"position {pos!r}")
        return SetInputPos(pos, vff * 0.001, tff * 0.001)


class AddressPayload(StructPayload):
    """0.6 Address: u8 node_id, u48 serial number, packed with a zero byte 7."""

    __slots__ = ()

    def __init__(self) -> None:
        super().__init__(Address, "<B6s")

    def pack(self, msg: Any) -> bytes:
        if not 0 <= msg.serial_number < 1 << 48:
            raise FrameError("range", f"serial number {msg.serial_number!r} is not 48-bit")
        return self.struct.pack(msg.node_id, msg.serial_number.to_bytes(6, "little")) + b"\0"

    def unpack_fields(self, data: bytes) -> CanMessage:
        node, serial = self.struct.unpack_from(data)
        return Address(node, int.from_bytes(serial, "little"))


class NoPayload(Payload):
    """A message without data, or whose data the firmware ignores: packs to nothing and
    decodes, whatever its data, as the message with its default fields.

    ``what`` (e.g. ``"0.5 Reboot"``) names the message where it has fields on another line:
    packing refuses a value other than the default, since this line has no byte for it.
    """

    __slots__ = ("instance", "what")

    def __init__(self, cls: type, what: str = "") -> None:
        super().__init__(cls, 0)
        self.instance = cls()
        self.what = what

    def pack(self, msg: Any) -> bytes:
        for f in fields(self.cls):
            value = getattr(msg, f.name)
            if value != getattr(self.instance, f.name):
                raise FrameError("range", f"{self.what} has no {f.name} byte (got {value!r})")
        return _EMPTY

    def unpack(self, cmd: int, data: bytes) -> CanMessage:
        return self.instance  # type: ignore[no-any-return]


class OpaquePayload(Payload):
    """A valid message whose payload is not modelled: :class:`Opaque` with the data as is."""

    __slots__ = ()

    def __init__(self) -> None:
        super().__init__(Opaque, 0)

    def pack(self, msg: Any) -> bytes:
        return bytes(msg.data)

    def unpack(self, cmd: int, data: bytes) -> CanMessage:
        return Opaque(cmd, bytes(data))
